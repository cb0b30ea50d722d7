"""LLM backends behind one interface (``base.LlmBackend``): ``embedded`` and ``http``."""
