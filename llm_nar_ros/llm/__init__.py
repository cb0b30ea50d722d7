"""The LLM for MAPF: scene prompts, reply parsing, the session with its reset mechanism, backends.

``prompts`` writes the paper's step-by-step scene description, ``parse`` turns a reply into one action per
agent (anything unusable becomes "stay" and is counted), ``session`` runs the conversation with the reset
mechanism, ``backends`` talk to a model: ``embedded`` (in-process SmolLM2 by default) or ``http`` (any
OpenAI-compatible chat-completions server). No module here imports rclpy.
"""
