"""The interface every LLM backend implements, and its errors.

A backend answers one chat: ``chat(messages, max_tokens=..., stop_after_agents=...) -> Reply``, where
``messages`` are OpenAI-style ``{"role": "system" | "user" | "assistant", "content": str}`` dicts. With
``stop_after_agents = n`` the backend may stop generating once the reply holds a line for agent n (small
models do not stop by themselves). Failures raise ``BackendError`` (a timeout: ``BackendTimeout``); callers
fall back to "stay" for every agent and say so.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Protocol, Sequence

import numpy as np

from ...core.errors import LlmNarError


class BackendError(LlmNarError):
    """The backend could not produce a reply (server down, bad response, model failed to load...)."""


class BackendTimeout(BackendError):
    """No complete reply within the backend's time budget."""


@dataclass
class Reply:
    text: str                                  # the reply as the model wrote it (after the stop cut)
    latency_s: float                           # wall time of the call
    prompt_tokens: int = 0
    completion_tokens: int = 0
    model: str = ""
    # Where the backend exposes them: the last layer's hidden states of the reply tokens, (tokens, width),
    # and each token's [start, end) character span in ``text`` (to pool the tokens of one agent's line).
    hidden: Optional[np.ndarray] = None
    token_spans: Optional[list[tuple[int, int]]] = None
    meta: dict = field(default_factory=dict)   # backend specifics (cache hits, retries, finish reason)


class LlmBackend(Protocol):
    name: str

    def chat(self, messages: Sequence[dict], *, max_tokens: int = 256,
             stop_after_agents: Optional[int] = None) -> Reply: ...

    def close(self) -> None: ...
