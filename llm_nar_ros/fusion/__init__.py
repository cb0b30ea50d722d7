"""LLM-NAR fusion: the gated cross-attention network, its checkpoints, training data and training."""
