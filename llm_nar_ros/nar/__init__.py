"""GNN-NAR: the neural algorithmic reasoner of LLM-NAR, imitating the optimal CBS expert.

``features`` turns a MAPF state into the network's inputs (numpy), ``settings`` holds the configuration,
training options and shipped checkpoint (torch-free), ``model`` is the torch network (no I/O),
``checkpoint`` saves and strictly loads it with its configuration, ``data`` generates CBS expert data,
``train`` fits the network, ``acting`` turns its logits into an executable joint action.
"""
