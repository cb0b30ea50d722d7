"""LLM backends behind one interface (``base.LlmBackend``): ``embedded`` (default) and ``http``.

``backend_options(name, ...)`` checks a front end's settings and gives ``(name, options)``;
``make_backend(name, **options)`` builds one by name, importing only what that backend needs (the embedded
one pulls in transformers; the HTTP one only httpx).
"""

from __future__ import annotations

# The names of the backends, decodings and dtypes live with the checks of the settings (options.py).
from .options import BACKENDS, DECODINGS, DTYPES, BackendOptionError, backend_options

__all__ = ["BACKENDS", "DECODINGS", "DTYPES", "BackendOptionError", "backend_options", "make_backend"]


def make_backend(name: str, **options):
    """``embedded``: EmbeddedBackend(model_path=None, cache_dir=None, threads=1, seed=0, ...), with
    ``adapt_timeout=True`` its ``timeout_s`` stretched to this CPU's speed (``speed.adapt_timeout``);
    ``http``: HttpBackend(base_url, model, api_key_env="OPENAI_API_KEY", timeout_s=30.0, ...)."""
    if name == "embedded":
        from .embedded import EmbeddedBackend

        adapt = options.pop("adapt_timeout", False)
        backend = EmbeddedBackend(**options)
        if adapt and backend.timeout_s is not None:
            from .speed import adapt_timeout

            adapt_timeout(backend)
        return backend
    if name == "http":
        from .http import HttpBackend

        return HttpBackend(**options)
    raise ValueError(f"unknown LLM backend {name!r} (known: {', '.join(BACKENDS)})")
