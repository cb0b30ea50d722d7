"""The LLM-NAR fusion network (torch, no I/O): LLM tokens attend to the GNN-NAR's features, gated.

Shapes (B states, N agents, W = Theta width, D = the NAR's feature width, d = ``d_model``):

    Theta (B, N, W) --linear--> T (B, N, d)
    N_l times:  T = T + SelfAttention(LN(T))                       over agents, no causal mask
                T = T + tanh(a) * CrossAttention(LN(T), X_L)        queries from T; keys, values from X_L
                T = T + tanh(b) * FFN(LN(T))
    LN(T) --linear--> logits (B, N, 5)

The gates ``a`` and ``b`` (one scalar each per layer, as in Flamingo) start at zero, so the untrained model
depends on the LLM tokens alone and X_L is let in as training opens the gates.

Which X_L row is whose: Theta holds no agent identity (a one-hot move is the same for every agent), so the
cross-attention of agent i would see a bag of features. Two things tie it to its own robot: agent i
attends only to the agents of the NAR's communication graph around it (``cross_mask``, itself included),
and a learned per-head bias on the diagonal (starting in favour of its own row) lets each head weigh its
own features against its neighbours'. Agent order still means
nothing: permuting the agents permutes the output.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Optional

import torch
import torch.nn as nn
import torch.nn.functional as F

from ..core.errors import ConfigError

NUM_ACTIONS = 5


@dataclass(frozen=True)
class FusionConfig:
    """Everything that shapes the weights; saved inside every checkpoint."""

    theta_kind: str = "onehot"      # what Theta holds (llm.theta kinds): onehot, dist, hidden, both, all
    theta_dim: int = 6              # W
    nar_dim: int = 128              # D: the GNN-NAR's feature_dim
    d_model: int = 128
    heads: int = 4
    layers: int = 3                 # N_l (the paper: 3)
    ff_mult: int = 4
    dropout: float = 0.0

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "FusionConfig":
        return cls(**dict(d))


class _Attention(nn.Module):
    """Multi-head attention with a boolean allow-mask and an optional learned bias on the diagonal."""

    def __init__(self, d: int, d_kv: int, heads: int, self_bias: bool):
        super().__init__()
        if d % heads:
            raise ConfigError(f"d_model {d} is not a multiple of heads {heads}")
        self.h, self.dk = heads, d // heads
        self.q = nn.Linear(d, d)
        self.kv = nn.Linear(d_kv, 2 * d)
        self.out = nn.Linear(d, d)
        # starts at 3: an agent reads mostly its own row (e^3 = 20x the weight of a neighbour's) and learns
        # from there how much of its neighbours' it wants
        self.self_bias = nn.Parameter(torch.full((heads,), 3.0)) if self_bias else None

    def forward(self, x: torch.Tensor, kv: torch.Tensor, allow: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape                                                   # x (B, N, d), kv (B, M, d_kv)
        m = kv.shape[1]
        q = self.q(x).view(b, n, self.h, self.dk).transpose(1, 2)           # (B, H, N, dk)
        k, v = self.kv(kv).view(b, m, 2, self.h, self.dk).permute(2, 0, 3, 1, 4)  # each (B, H, M, dk)
        logits = q @ k.transpose(-1, -2) / self.dk ** 0.5                   # (B, H, N, M)
        if self.self_bias is not None:
            eye = torch.eye(n, m, dtype=logits.dtype, device=logits.device)
            logits = logits + self.self_bias.view(1, -1, 1, 1) * eye
        logits = logits.masked_fill(~allow[:, None], float("-inf"))
        # a row with nothing allowed (a padding agent) would be all -inf: give it zeros, not NaN
        att = torch.softmax(logits, dim=-1).nan_to_num(0.0)
        y = (att @ v).transpose(1, 2).reshape(b, n, d)                     # (B, N, d)
        return self.out(y)


class FusionLayer(nn.Module):
    def __init__(self, cfg: FusionConfig):
        super().__init__()
        d = cfg.d_model
        self.ln_self, self.ln_cross, self.ln_ff = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.self_attn = _Attention(d, d, cfg.heads, self_bias=False)
        self.cross_attn = _Attention(d, cfg.nar_dim, cfg.heads, self_bias=True)
        self.ff = nn.Sequential(nn.Linear(d, cfg.ff_mult * d), nn.GELU(), nn.Linear(cfg.ff_mult * d, d))
        self.gate_attn = nn.Parameter(torch.zeros(()))   # tanh(0) = 0: closed at the start
        self.gate_ff = nn.Parameter(torch.zeros(()))
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, t, x_l, self_allow, cross_allow):
        h = self.ln_self(t)
        t = t + self.drop(self.self_attn(h, h, self_allow))
        t = t + torch.tanh(self.gate_attn) * self.drop(self.cross_attn(self.ln_cross(t), x_l, cross_allow))
        t = t + torch.tanh(self.gate_ff) * self.drop(self.ff(self.ln_ff(t)))
        return t


class FusionNet(nn.Module):
    def __init__(self, cfg: FusionConfig):
        super().__init__()
        self.cfg = cfg
        self.embed = nn.Linear(cfg.theta_dim, cfg.d_model)
        self.layers = nn.ModuleList(FusionLayer(cfg) for _ in range(cfg.layers))
        self.ln_out = nn.LayerNorm(cfg.d_model)
        self.head = nn.Linear(cfg.d_model, NUM_ACTIONS)

    def forward(self, theta: torch.Tensor, x_l: torch.Tensor, agent_mask: Optional[torch.Tensor] = None,
                cross_mask: Optional[torch.Tensor] = None) -> torch.Tensor:
        """Logits (B, N, 5) from Theta (B, N, W) and X_L (B, N, D).

        ``agent_mask`` (B, N) bool: real agents (False = padding); ``cross_mask`` (B, N, N) bool: agent i may
        attend to agent j's X_L (default: everyone; the planner passes the communication graph). Padding
        agents are never attended to.
        """
        b, n, w = theta.shape
        if w != self.cfg.theta_dim:
            raise ValueError(f"Theta is {w} wide, the fusion expects {self.cfg.theta_dim} ({self.cfg.theta_kind})")
        if x_l.shape[:2] != (b, n) or x_l.shape[2] != self.cfg.nar_dim:
            raise ValueError(f"X_L has shape {tuple(x_l.shape)}, expected ({b}, {n}, {self.cfg.nar_dim})")
        if agent_mask is None:
            agent_mask = torch.ones(b, n, dtype=torch.bool, device=theta.device)
        self_allow = agent_mask[:, None, :] & agent_mask[:, :, None]        # (B, N, N)
        cross_allow = self_allow if cross_mask is None else (cross_mask.bool() & self_allow)
        t = self.embed(theta)
        for layer in self.layers:
            t = layer(t, x_l, self_allow, cross_allow)
        return self.head(self.ln_out(t))

    def gates(self) -> list[tuple[float, float]]:
        """tanh of each layer's (cross-attention, feed-forward) gate: 0 = closed."""
        return [(float(torch.tanh(layer.gate_attn.detach())), float(torch.tanh(layer.gate_ff.detach())))
                for layer in self.layers]

    def close_gates(self) -> None:
        """Shut every cross-attention gate (an ablation: the LLM tokens alone)."""
        with torch.no_grad():
            for layer in self.layers:
                layer.gate_attn.zero_()


def cross_entropy(logits: torch.Tensor, labels: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean cross-entropy over the real agents: logits (B, N, 5), labels (B, N) long, mask (B, N) bool."""
    return F.cross_entropy(logits[mask], labels[mask])
