"""One forward pass for every agent's move: score the five move words after a per-agent answer prefix.

The paper's joint reply costs a forward pass per agent (each agent's line follows the previous ones). Here
every agent's answer is scored at once instead: the prompts of all agents share a prefix (with the paper's
joint prompt, all of it), whose key/value cache is kept between calls; each agent then has a short branch
(the rest of its prompt and its answer prefix, e.g. ``Agent 3:``), and all branches go through the decoder
in one pass, side by side, under a tree-shaped attention mask: a branch token sees the shared prefix and
the earlier tokens of its own branch, never another branch. The logits after a branch's last token give
the log-probabilities of the five move words (`` up``, `` down``, `` left``, `` right``, `` stay``), so
each agent gets its best move and its 5-way distribution.

With hidden states, each branch also feeds its five move words as leaves (each sees its branch and
itself), so the hidden state of the chosen move's token comes from the same pass; an agent's feature is
the mean over its answer prefix tokens and that move token, as the joint reply's line features are.

Branches are fed in chunks of at most ``max_pass_tokens`` tokens (one pass each) so that the mask stays
small with long per-agent prompts; with the joint prompt every step is a single pass.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from .base import BackendError, BackendTimeout, Reply

MOVE_WORDS = ("up", "down", "left", "right", "stay")   # the scored words; NOT core.grid.ACTIONS order

MAX_PASS_TOKENS = 1024


@dataclass
class MoveScores:
    """The five move words scored for each agent (rows in the order of the conversations)."""

    logprobs: np.ndarray                 # (agents, 5): log P(word | prompt, answer prefix), full vocabulary
    moves: list[int]                     # argmax per agent, an index into MOVE_WORDS (not an action index)
    hidden: Optional[np.ndarray] = None  # (agents, width): mean over answer prefix + chosen move token
    latency_s: float = 0.0
    prompt_tokens: int = 0               # tokens of the longest conversation + answer prefix
    meta: dict = field(default_factory=dict)

    @property
    def probs(self) -> np.ndarray:
        """The 5-way distribution: the move words' probabilities renormalised over the five."""
        z = self.logprobs - self.logprobs.max(axis=1, keepdims=True)
        e = np.exp(z)
        return (e / e.sum(axis=1, keepdims=True)).astype(np.float32)


    def to_reply(self, answer_prefixes: Sequence[str], model: str, **meta) -> Reply:
        """The scores as a reply: one line ``<answer prefix> <best word>`` per agent, each line one row of
        ``hidden`` and one span; the log-probabilities and 5-way distributions in ``meta``."""
        lines = [f"{a} {MOVE_WORDS[m]}" for a, m in zip(answer_prefixes, self.moves)]
        spans, at = [], 0
        for line in lines:
            spans.append((at, at + len(line)))
            at += len(line) + 1
        return Reply(text="\n".join(lines), latency_s=self.latency_s, prompt_tokens=self.prompt_tokens,
                     completion_tokens=0, model=model, hidden=self.hidden, token_spans=spans,
                     meta=dict(self.meta, **meta, move_logprobs=self.logprobs.round(4).tolist(),
                               move_probs=self.probs.round(4).tolist()))


def common_prefix(seqs: Sequence[Sequence[int]]) -> int:
    """Length of the longest prefix shared by every sequence."""
    if not seqs:
        return 0
    first, n = seqs[0], min(len(s) for s in seqs)
    k = 0
    while k < n and all(s[k] == first[k] for s in seqs):
        k += 1
    return k


def tree_mask(prefix: int, branch_lens: Sequence[int], leaves: int):
    """Boolean attention mask (1, 1, L, prefix + L) for branches (each followed by ``leaves`` leaf tokens).

    Token layout of the pass: branch 0, its leaves, branch 1, its leaves, ... A branch token sees the prefix
    and its own branch up to itself; a leaf sees the prefix, its whole branch and itself.
    """
    import torch

    total = sum(b + leaves for b in branch_lens)
    mask = torch.zeros((1, 1, total, prefix + total), dtype=torch.bool)
    mask[..., :prefix] = True
    at = 0
    for b in branch_lens:
        rows = torch.arange(b)
        causal = rows[:, None] >= rows[None, :]
        mask[0, 0, at:at + b, prefix + at:prefix + at + b] = causal
        for j in range(leaves):
            r = at + b + j
            mask[0, 0, r, prefix + at:prefix + at + b] = True
            mask[0, 0, r, prefix + r] = True
        at += b + leaves
    return mask


def score_moves(be, prompts: Sequence[tuple[list[int], list[int]]],
                max_pass_tokens: int = MAX_PASS_TOKENS) -> MoveScores:
    """Score the move words after each (prompt ids, answer prefix ids) pair: a templated conversation
    (generation prompt included) and the agent's answer prefix, e.g. the tokens of ``Agent 3:``.

    ``be`` is an EmbeddedBackend (lock held by the caller); its prefix cache (``be.prefix``) is reused and left
    holding the shared prefix. Raises BackendTimeout when ``be.timeout_s`` passes before the last pass is done.
    """
    torch = be._torch
    t0 = time.perf_counter()
    deadline = t0 + be.timeout_s if be.timeout_s is not None else None
    if not prompts:
        raise BackendError("no agents to score")
    if any(not answer for _, answer in prompts):
        raise BackendError("every agent needs a non-empty answer prefix")
    id_lists = [list(p) + list(a) for p, a in prompts]
    answer_lens = [len(a) for _, a in prompts]
    longest = max(len(ids) for ids in id_lists)
    if longest >= be._ctx:
        raise BackendError(f"{be.model_name}: a prompt has {longest} tokens; the model's context is {be._ctx}")
    # Every branch keeps its whole answer prefix (the agent's own line: its logits give the move, its
    # hidden states the agent's feature), even where the answers begin alike ("Agent").
    shared = min(common_prefix(id_lists), min(len(p) for p, _ in prompts))
    ids0 = id_lists[0]
    cache = be.prefix
    cached = cache.reuse(ids0, shared)
    leaves = list(be._move_ids) if be.hidden_states else []
    n, width = len(id_lists), be.width
    logprobs = np.zeros((n, 5), np.float32)
    hidden = np.zeros((n, width), np.float32) if be.hidden_states else None
    branch_sums = [None] * n
    passes, fed = 0, 0
    torch.set_num_threads(be.threads)
    with torch.inference_mode():
        if cached < shared:
            cache.forward(ids0[cached:shared])
            passes += 1
            fed += shared - cached
        prefill_s = time.perf_counter() - t0
        prefix = shared
        branches = [ids[prefix:] for ids in id_lists]
        i = 0
        while i < n:
            # A chunk of whole branches, at most max_pass_tokens tokens (at least one branch).
            j, size = i, 0
            while j < n and (j == i or size + len(branches[j]) + len(leaves) <= max_pass_tokens):
                size += len(branches[j]) + len(leaves)
                j += 1
            chunk = branches[i:j]
            feed, pos = [], []
            for b in chunk:
                feed += b + leaves
                pos += list(range(prefix, prefix + len(b))) + [prefix + len(b)] * len(leaves)
            mask = tree_mask(prefix, [len(b) for b in chunk], len(leaves))
            h = cache.forward(feed, position_ids=torch.tensor([pos], dtype=torch.long), attention_mask=mask)
            cache.crop(prefix)              # the branches are not a prefix of anything that follows
            passes += 1
            fed += len(feed)
            at = 0
            lasts = []
            for k, b in enumerate(chunk):
                lasts.append(at + len(b) - 1)
                if hidden is not None:
                    branch_sums[i + k] = (h[at + len(b) - answer_lens[i + k]:at + len(b)], at + len(b))
                at += len(b) + len(leaves)
            full = be._head(h[lasts]).float().log_softmax(-1)              # (chunk, vocab)
            logprobs[i:j] = full[:, be._move_index].numpy()
            if hidden is not None:
                best = logprobs[i:j].argmax(1)
                for k in range(j - i):
                    tail, leaf0 = branch_sums[i + k]
                    rows = torch.cat([tail, h[leaf0 + int(best[k])][None]], 0)
                    hidden[i + k] = rows.float().mean(0).numpy()
            i = j
            if deadline is not None and time.perf_counter() > deadline and i < n:
                raise BackendTimeout(f"{be.model_name}: scoring did not finish within {be.timeout_s:g} s "
                                     f"({i} of {n} agents scored)")
    latency = time.perf_counter() - t0
    if deadline is not None and latency > be.timeout_s:
        raise BackendTimeout(f"{be.model_name}: scoring took {latency:.2f} s, over {be.timeout_s:g} s")
    moves = [int(k) for k in logprobs.argmax(1)]
    meta = {"cached_tokens": cached, "prefill_tokens": shared - cached, "prefill_s": prefill_s,
            "decode_s": latency - prefill_s, "shared_tokens": shared, "fed_tokens": fed, "forward_passes": passes,
            "branch_tokens": sum(len(b) for b in branches), "decoding": "scored", "threads": be.threads,
            "dtype": be.dtype}
    return MoveScores(logprobs=logprobs, moves=moves, hidden=hidden, latency_s=latency, prompt_tokens=longest,
                      meta=meta)

