"""One reply of the embedded backend (``embedded.py``, whose docstring describes the decoding): prefill, then
forward passes of the pending token and guessed tokens, verified greedily; the reply format's line helpers.
"""

from __future__ import annotations

import re
import time
from typing import Any, Optional

import numpy as np

from .base import BackendError, BackendTimeout, Reply

_MAX_DRAFT = 16      # tokens guessed per forward pass
_LOOKUP_NGRAM = 3    # context lookup: match the last 3 tokens

_MOVE_LINE_RE = re.compile(r"(?m)^Agent (\d+): (?:up|down|left|right|stay)$")
_LAST_MOVE_RE = re.compile(r"(?:^|\n)Agent (\d+): (?:up|down|left|right|stay)\Z")
_ANY_AGENT_LINE_RE = re.compile(r"(?m)^[ \t*#>-]*Agent[ \t]*(\d+)(?!\d)[^\n]*")


def agent_line_end(text: str, n: int, need_newline: bool = True) -> Optional[int]:
    """End of the first complete line for agent ``n`` (``Agent n`` ... ':'), or None.

    With ``need_newline`` the line only counts once a newline follows it (the model may still be writing it).
    """
    for m in _ANY_AGENT_LINE_RE.finditer(text):
        if int(m.group(1)) == n and ":" in m.group(0) and (not need_newline or m.end() < len(text)):
            return m.end()
    return None


def answered_agents(text: str) -> set[int]:
    return {int(m.group(1)) for m in _ANY_AGENT_LINE_RE.finditer(text) if ":" in m.group(0)}


class Decode:
    """One reply: prefill, then passes of (pending token + guessed tokens) with greedy verification.

    ``be`` is the ``EmbeddedBackend`` asking (lock held): its settings, tokenizer and LM head; the tokens go
    through its prefix cache (``be.prefix``, ``prefix_cache.PrefixCache``)."""

    def __init__(self, be, msgs: list[dict], max_tokens: int, n: Optional[int]):
        self.be, self.n, self.torch = be, n, be._torch
        self.cache = be.prefix
        self.t0 = time.perf_counter()
        self.deadline = self.t0 + be.timeout_s if be.timeout_s is not None else None
        self.constrained = be.constrained_moves and n is not None
        self.ids = be._prompt_ids(msgs)
        if len(self.ids) >= be._ctx:
            raise BackendError(f"{be.model_name}: the prompt has {len(self.ids)} tokens; "
                               f"the model's context is {be._ctx}")
        self.limit = max(1, min(max_tokens, be.max_new_tokens, be._ctx - len(self.ids)))
        self.gen: list[int] = []          # reply tokens
        self.hidden: list[Any] = []       # hidden state of gen[k], once gen[k] has been fed
        self.text = ""
        self.finish = ""
        self.passes = self.drafted = self.accepted = 0
        self.lookup_cap = _MAX_DRAFT      # halved after a wholly wrong guess, doubled after a right one
        # Constrained: the reply is a fixed sequence of scaffold tokens and move slots (None).
        self.plan: Optional[list[Optional[int]]] = None
        if self.constrained:
            plan: list[Optional[int]] = []
            for i in range(1, n + 1):
                plan += be._encode(("Agent" if i == 1 else "\nAgent") + f" {i}:") + [None]
            self.plan = plan
            self.limit = max(self.limit, len(plan))

    # -- the next token at a position, given the logits there (None: the position is forced)
    def expected(self, pos: int, logits_row) -> int:
        if self.plan is not None:
            forced = self.plan[pos]
            if forced is not None:
                return forced
            return self.be._move_ids[int(self.torch.argmax(logits_row))]   # logits of the move words only
        return int(self.torch.argmax(logits_row))

    def logits(self, h):
        """Logits for hidden rows ``h``: the whole vocabulary, or (constrained) the five move words only."""
        be = self.be
        if self.plan is not None:
            out = h @ be._head.weight.index_select(0, be._move_index).T
            if getattr(be._head, "bias", None) is not None:
                out = out + be._head.bias.index_select(0, be._move_index)
            return out.float()
        return be._head(h).float()

    def add(self, tok: int) -> bool:
        """Append one reply token; True when the reply is complete."""
        self.gen.append(tok)
        if tok in self.be._eos:
            self.finish = "stop"
            return True
        if self.plan is not None:
            if len(self.gen) >= len(self.plan):
                self.finish = "agents"
                return True
            return False
        self.text = self.be._decode(self.gen)
        if self.n is not None and agent_line_end(self.text, self.n) is not None:
            self.finish = "agents"
            return True
        if len(self.gen) >= self.limit:
            self.finish = "length"
            return True
        return False

    # -- guesses
    def guess(self, context: list[int], start: int, room: int) -> list[int]:
        """Tokens likely to follow ``context`` (whose reply part begins at gen position ``start``)."""
        be = self.be
        if room <= 0 or not (be.draft or self.plan is not None):
            return []
        out: list[int] = []
        if self.plan is not None:
            pos = start
            while len(out) < room and pos < len(self.plan):
                tok = self.plan[pos]
                if tok is None:   # a move slot: guess it from the context, if it can be
                    if not be.draft:
                        break
                    tok = self.lookup(context + out, 1)
                    tok = tok[0] if tok and tok[0] in be._move_ids else None
                    if tok is None:
                        break
                out.append(tok)
                pos += 1
            return out
        if self.n is not None:   # the reply format: the next agent's "Agent k:"
            text = self.text
            m = _LAST_MOVE_RE.search(text)
            if m:
                if int(m.group(1)) < self.n:
                    out = be._encode(f"\nAgent {int(m.group(1)) + 1}:")
            else:
                done = [int(x.group(1)) for x in _MOVE_LINE_RE.finditer(text)]
                k = done[-1] + 1 if done else 1
                target, line = f"Agent {k}:", text.rsplit("\n", 1)[-1]
                if k <= self.n and len(line) < len(target) and target.startswith(line):
                    out = be._encode(target[len(line):])   # a new line, or one that began "Agent k"
        out = out[:room]
        if len(out) < room:
            out += self.lookup(context + out, min(room - len(out), self.lookup_cap))
        return out

    @staticmethod
    def lookup(seq: list[int], k: int) -> list[int]:
        """The ``k`` tokens after the latest earlier occurrence of ``seq``'s last tokens (prompt lookup)."""
        g = _LOOKUP_NGRAM
        if len(seq) <= g or k <= 0:
            return []
        arr = np.asarray(seq, dtype=np.int64)
        tail = arr[-g:]
        windows = np.lib.stride_tricks.sliding_window_view(arr[:-1], g)
        hits = np.flatnonzero((windows == tail).all(axis=1))
        if hits.size == 0:
            return []
        i = int(hits[-1]) + g
        return arr[i:i + k].tolist()

    # -- one pass: feed (pending +) draft, verify the draft, pick the next token
    def step(self, pending: Optional[int], feed_prefix: list[int]) -> tuple[Optional[int], bool]:
        start = len(self.gen)              # gen position of the first guessed token
        room = min(_MAX_DRAFT, self.limit - start)
        context = self.cache.ids + feed_prefix
        draft = self.guess(context, start, room)
        feed = feed_prefix + draft
        h = self.cache.forward(feed)
        self.passes += 1
        if pending is not None:
            self.hidden.append(h[len(feed_prefix) - 1])
        k = len(draft)
        rows = h[len(h) - k - 1:]          # rows[j] predicts gen position start + j
        need_logits = [j for j in range(k + 1) if self.plan is None or
                       (start + j < len(self.plan) and self.plan[start + j] is None)]
        logits = {}
        if need_logits:
            lg = self.logits(rows[need_logits])
            logits = {j: lg[r] for r, j in enumerate(need_logits)}
        self.drafted += k
        for j, d in enumerate(draft):
            want = self.expected(start + j, logits.get(j))
            if want != d:
                self.lookup_cap = max(2, self.lookup_cap // 2) if j == 0 else self.lookup_cap
                self.cache.crop(len(self.cache.ids) - (k - j))   # drop the rest of the draft from the cache
                return want, self.add(want)
            self.accepted += 1
            self.hidden.append(rows[j + 1])
            if self.add(d):
                self.cache.crop(len(self.cache.ids) - (k - j - 1))
                return None, True
        if k:
            self.lookup_cap = min(_MAX_DRAFT, 2 * self.lookup_cap)
        if self.plan is not None and start + k >= len(self.plan):
            return None, True
        tok = self.expected(start + k, logits.get(k))
        return tok, self.add(tok)

    def run(self) -> Reply:
        be, torch = self.be, self.torch
        torch.set_num_threads(be.threads)
        torch.manual_seed(be.seed)
        ids = self.ids
        common = self.cache.reuse(ids, len(ids) - 1)   # at least the last prompt token is fed
        with torch.inference_mode():
            t_pre = time.perf_counter()
            pending, done = self.step(None, ids[common:])
            prefill_s = time.perf_counter() - t_pre
            while not done:
                if self.deadline is not None and time.perf_counter() > self.deadline:
                    self.finish = "timeout"
                    break
                pending, done = self.step(pending, [pending])
            if (be.hidden_states and self.finish != "timeout" and len(self.hidden) < len(self.gen)
                    and self.gen[-1] not in be._eos):
                h = self.cache.forward([self.gen[-1]])     # the last reply token's own state
                self.passes += 1
                self.hidden.append(h[-1])
        return self.reply(common, prefill_s)

    def reply(self, common: int, prefill_s: float) -> Reply:
        be = self.be
        full = be._decode(self.gen)
        cut = len(full)
        if self.n is not None:
            end = agent_line_end(full, self.n, need_newline=False)
            if end is not None:
                cut = end
        text = full[:cut]
        spans, rows = self.spans(text)
        hidden = None
        if be.hidden_states:
            hidden = np.zeros((len(spans), be.width), dtype=np.float32)
            for k, row in enumerate(rows):
                if row < len(self.hidden):
                    hidden[k] = self.hidden[row].float().numpy()
        latency = time.perf_counter() - self.t0
        meta = {"cached_tokens": common, "prefill_tokens": len(self.ids) - common, "prefill_s": prefill_s,
                "decode_s": latency - prefill_s, "forward_passes": self.passes, "drafted_tokens": self.drafted,
                "accepted_draft_tokens": self.accepted, "finish_reason": self.finish,
                "constrained": self.plan is not None, "threads": be.threads, "dtype": be.dtype}
        reply = Reply(text=text, latency_s=latency, prompt_tokens=len(self.ids), completion_tokens=len(self.gen),
                      model=be.model_name, hidden=hidden, token_spans=spans, meta=meta)
        if self.finish == "timeout":
            detail = f"{len(answered_agents(text))} of {self.n} agents answered, " if self.n is not None else ""
            exc = BackendTimeout(f"{be.model_name}: no complete reply within {be.timeout_s:g} s "
                                 f"({detail}{len(self.gen)} tokens in {latency:.2f} s)")
            exc.partial = reply
            raise exc
        return reply

    def spans(self, text: str) -> tuple[list[tuple[int, int]], list[int]]:
        """[start, end) of each reply token within ``text``, and the token's index in ``gen``."""
        spans, rows, prev = [], [], 0
        for k, t in enumerate(self.gen):
            if prev >= len(text):
                break
            if t in self.be._special:
                continue
            piece = self.be._decode(self.gen[:k + 1])
            end, top = prev, min(len(piece), len(text))
            while end < top and piece[end] == text[end]:
                end += 1
            spans.append((prev, end))
            rows.append(k)
            prev = end
        return spans, rows
