"""The embedded backend's prefix cache: the key/value cache of the previous call, with the token ids it holds
(``embedded.py``'s docstring says how a new prompt reuses it).

The backend owns one and hands it to what feeds the model: a reply's decoding loop (``embedded_decode.py``)
and the scored passes (``scoring.py``). So neither reaches into the backend's state, and the decoding loop
needs nothing of ``embedded.py`` (which imports it).
"""

from __future__ import annotations

from typing import Any, Sequence

from .transformers_speedups import growing_cache


class PrefixCache:
    """A decoder stack's key/value cache and the ids of the tokens it holds, in order."""

    def __init__(self, base, config, cache_kw: str, torch):
        self._base, self._config, self._cache_kw, self._torch = base, config, cache_kw, torch
        self.kv: Any = None        # None: empty (the next forward pass starts a new one)
        self.ids: list[int] = []

    def clear(self) -> None:
        self.kv, self.ids = None, []

    def reuse(self, ids: Sequence[int], limit: int) -> int:
        """Keep the longest common prefix of the cached tokens and ``ids``, at most ``limit`` tokens long: crop
        the cache to it, or empty the cache when they share nothing. The number of tokens kept."""
        common = 0
        if self.kv is not None:
            top = min(len(self.ids), limit)
            while common < top and self.ids[common] == ids[common]:
                common += 1
            if common == 0:
                self.clear()
            else:
                self.crop(common)
        return common

    def forward(self, ids: list[int], **inputs):
        """Feed ``ids`` after the cached tokens; their last-layer hidden states (len(ids), width). ``inputs``
        go to the decoder stack as well (the scored passes' position ids and attention mask)."""
        torch = self._torch
        if self.kv is None:
            self.kv = growing_cache(self._config)
            self.ids = []
        out = self._base(input_ids=torch.tensor([ids], dtype=torch.long), use_cache=True, **inputs,
                         **{self._cache_kw: self.kv})
        cache = getattr(out, "cache", None)
        self.kv = cache if cache is not None else out.past_key_values
        self.ids.extend(ids)
        return out.last_hidden_state[0]

    def crop(self, n: int) -> None:
        """Keep the first ``n`` cached tokens."""
        remove = len(self.ids) - n
        if remove > 0:
            self.kv.crop(-remove)
            del self.ids[n:]
