"""Speed-ups for transformers' Llama-style decoders, used by the embedded backend (``embedded.py``).

- ``register_attention``: an SDPA attention function that keeps grouped-query attention grouped on the
  multi-token passes over a cache (no per-head copy of the keys and values);
- ``growing_cache``: a ``DynamicCache`` whose layers grow in place instead of concatenating on every pass.

Both import transformers lazily: importing this module costs nothing.
"""

from __future__ import annotations

ATTN_NAME = "llm_nar_gqa_sdpa"   # the name the attention function is registered under


def register_attention() -> bool:
    """Register SDPA that keeps grouped-query attention grouped for multi-token passes over a cache.

    transformers' SDPA copies every key/value head ``num_key_value_groups`` times (``repeat_kv``) whenever
    a mask is needed, i.e. on every multi-token pass after a cache; regrouping the queries per key/value
    head instead gives the same result without the copy.
    """
    try:
        import torch
        from transformers import AttentionInterface, AttentionMaskInterface
        from transformers.integrations.sdpa_attention import sdpa_attention_forward
        from transformers.masking_utils import sdpa_mask
    except ImportError:
        return False

    last: dict = {"src": None, "key": None, "mask": None}

    def gqa_sdpa(module, query, key, value, attention_mask, dropout=0.0, scaling=None, is_causal=None, **kwargs):
        groups = getattr(module, "num_key_value_groups", 1)
        b, hq, q_len, d = query.shape
        if (groups == 1 or q_len == 1 or attention_mask is None or attention_mask.dtype != torch.bool
                or attention_mask.shape[1] != 1 or kwargs.get("position_bias") is not None
                or kwargs.get("softcap") is not None or dropout):
            return sdpa_attention_forward(module, query, key, value, attention_mask, dropout=dropout,
                                          scaling=scaling, is_causal=is_causal, **kwargs)
        hkv = key.shape[1]
        q = query.reshape(b, hkv, groups * q_len, d)          # query head h uses key/value head h // groups
        # Rows g * q_len + i use mask row i. Every layer gets the same boolean mask object: build its additive
        # float form once per pass (SDPA would convert the boolean mask in every layer).
        if last["src"] is not attention_mask or last["key"] != (groups, query.dtype):
            expanded = attention_mask.repeat(1, 1, groups, 1)
            additive = torch.zeros(expanded.shape, dtype=query.dtype)
            additive.masked_fill_(~expanded, float("-inf"))
            last.update(src=attention_mask, key=(groups, query.dtype), mask=additive)
        out = torch.nn.functional.scaled_dot_product_attention(q, key, value, attn_mask=last["mask"], scale=scaling)
        return out.reshape(b, hq, q_len, value.shape[-1]).transpose(1, 2).contiguous(), None

    AttentionInterface.register(ATTN_NAME, gqa_sdpa)
    AttentionMaskInterface.register(ATTN_NAME, sdpa_mask)
    return True


def growing_cache(config):
    """A DynamicCache whose layers grow in place (amortised doubling) instead of concatenating per pass."""
    from transformers import DynamicCache
    from transformers.cache_utils import DynamicLayer

    cache = DynamicCache(config=config)
    if not cache.layers or any(type(layer) is not DynamicLayer for layer in cache.layers):
        return cache

    class GrowingLayer(DynamicLayer):
        def lazy_initialization(self, key_states, value_states):
            super().lazy_initialization(key_states, value_states)
            self._kbuf = self._vbuf = None
            self._len = 0

        def update(self, key_states, value_states, *args, **kwargs):
            import torch
            if not self.is_initialized:
                self.lazy_initialization(key_states, value_states)
            n = key_states.shape[-2]
            need = self._len + n
            if self._kbuf is None or need > self._kbuf.shape[-2]:
                cap = max(need, 2 * (self._kbuf.shape[-2] if self._kbuf is not None else 0), 512)
                kb = key_states.new_empty(*key_states.shape[:-2], cap, key_states.shape[-1])
                vb = value_states.new_empty(*value_states.shape[:-2], cap, value_states.shape[-1])
                if self._len:
                    kb[..., :self._len, :] = self._kbuf[..., :self._len, :]
                    vb[..., :self._len, :] = self._vbuf[..., :self._len, :]
                self._kbuf, self._vbuf = kb, vb
            with torch.no_grad():
                self._kbuf[..., self._len:need, :] = key_states
                self._vbuf[..., self._len:need, :] = value_states
            self._len = need
            self.keys, self.values = self._kbuf[..., :need, :], self._vbuf[..., :need, :]
            return self.keys, self.values

        def crop(self, tokens_to_remove: int) -> None:
            if not self.is_initialized or tokens_to_remove == 0:
                return
            keep = tokens_to_remove if tokens_to_remove > 0 else self._len - abs(tokens_to_remove)
            self._len = max(0, min(self._len, keep))
            self.keys, self.values = self._kbuf[..., :self._len, :], self._vbuf[..., :self._len, :]

    cache.layers = [GrowingLayer() for _ in cache.layers]
    return cache
