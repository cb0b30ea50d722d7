"""Theta: the LLM's per-agent token features for the fusion (paper Eq. for T^t; DESIGN.md section 4).

Kinds, selectable and combinable:

- ``onehot``: the parsed action as a one-hot over the five actions plus the validity flag (6 wide) —
  what the paper's released code feeds the fusion;
- ``dist``: the LLM's 5-way distribution over the moves (scored decoding and local prompts:
  ``Reply.meta["move_probs"]``) plus the validity flag (6 wide); without a distribution (other decodings,
  HTTP) the one-hot of the parsed action stands in for it;
- ``hidden``: the mean of the LLM's last-layer hidden states over the tokens of that agent's reply line
  (the backend's ``Reply.hidden`` and ``token_spans``; the model's width, 576 for SmolLM2-135M); zeros for an
  agent with no line, or when the backend exposes no hidden states (HTTP servers);
- ``both``: ``onehot`` then ``hidden``; ``all``: ``onehot``, ``dist`` and ``hidden`` side by side, so one
  collection serves every ablation (``fusion.data.slice_theta`` cuts the part a fusion reads).

``theta(kind, parse, reply, agents, hidden_width)`` returns ``(agents, width)`` float32; the width depends
only on the kind and the model, never on the reply, so a fusion model sees a fixed shape.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from ..core.errors import ConfigError
from .backends.base import Reply
from .parse import ParseResult

THETA_KINDS = ("onehot", "hidden", "both", "dist", "all")
ONEHOT_WIDTH = 6


def needs_hidden(kind: str) -> bool:
    """Whether the kind reads the LLM's hidden states (the backend must expose them)."""
    return kind in ("hidden", "both", "all")


def theta_width(kind: str, hidden_width: int = 0) -> int:
    if kind not in THETA_KINDS:
        raise ConfigError(f"theta: unknown kind {kind!r} (known: {', '.join(THETA_KINDS)})")
    return {"onehot": ONEHOT_WIDTH, "hidden": hidden_width, "both": ONEHOT_WIDTH + hidden_width,
            "dist": ONEHOT_WIDTH, "all": 2 * ONEHOT_WIDTH + hidden_width}[kind]


def onehot_theta(parse: ParseResult) -> np.ndarray:
    n = len(parse.actions)
    out = np.zeros((n, ONEHOT_WIDTH), np.float32)
    out[np.arange(n), parse.actions] = 1.0
    out[:, 5] = np.asarray(parse.valid, np.float32)
    return out


# move_probs are in the scored words' order (up, down, left, right, stay: backends.scoring.MOVE_WORDS); Theta
# holds them in the action order (core.grid.ACTIONS: stay, up, down, left, right), the one-hot's, so the
# one-hot that stands in for a missing distribution means the same thing to the fusion.
_WORD_OF_ACTION = [4, 0, 1, 2, 3]


def dist_theta(parse: ParseResult, reply: Optional[Reply]) -> np.ndarray:
    out = onehot_theta(parse)
    probs = (reply.meta.get("move_probs") if reply is not None else None) or None
    if probs is not None and len(probs) == len(parse.actions):
        out[:, :5] = np.asarray(probs, np.float32)[:, _WORD_OF_ACTION]
    return out


def hidden_theta(parse: ParseResult, reply: Optional[Reply], hidden_width: int) -> np.ndarray:
    n = len(parse.actions)
    out = np.zeros((n, hidden_width), np.float32)
    if reply is None or reply.hidden is None or not reply.token_spans or hidden_width == 0:
        return out
    if reply.hidden.shape[1] != hidden_width:
        raise ValueError(f"theta: the backend's hidden states are {reply.hidden.shape[1]} wide, expected "
                         f"{hidden_width}")
    starts = np.array([s for s, _ in reply.token_spans])
    ends = np.array([e for _, e in reply.token_spans])
    for i, span in enumerate(parse.spans or []):
        if span is None:
            continue
        a, b = span
        mask = (ends > a) & (starts < b)  # tokens overlapping the agent's line
        if mask.any():
            out[i] = reply.hidden[mask[:len(reply.hidden)]].mean(0)
    return out


def theta(kind: str, parse: ParseResult, reply: Optional[Reply], hidden_width: int = 0) -> np.ndarray:
    theta_width(kind, hidden_width)  # validates the kind
    if kind == "onehot":
        return onehot_theta(parse)
    if kind == "hidden":
        return hidden_theta(parse, reply, hidden_width)
    if kind == "dist":
        return dist_theta(parse, reply)
    parts = [onehot_theta(parse)] + ([dist_theta(parse, reply)] if kind == "all" else [])
    return np.concatenate(parts + [hidden_theta(parse, reply, hidden_width)], axis=1)
