"""The GNN-NAR network (torch, no I/O): field of view -> CNN -> graph filters over the agent graph -> actions.

Shapes (B states, N agents each, C channels, F = fov):

    fov (B, N, C, F, F) --CNN--> (B, N, cnn_out) --graph filter layers--> X_L (B, N, feature_dim)
    X_L --MLP--> logits (B, N, 5)

A graph filter layer (Li et al. 2020, "Graph neural networks for decentralized multi-robot path
planning"): ``H' = relu(sum_k S^k H W_k)`` for k = 0..K, with S the row-normalised adjacency (a mean over
neighbours, so the scale does not depend on how many robots are near and a model trained on 16 agents
runs on 128). Information travels K hops per layer, only along edges within the communication radius.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .settings import NarConfig

NUM_ACTIONS = 5


class FovEncoder(nn.Module):
    """3x3 convolutions, one 2x2 max-pool after the first two, then a linear layer."""

    def __init__(self, cfg: NarConfig):
        super().__init__()
        layers, c_in, size = [], cfg.features.channels, cfg.features.fov
        for i, c_out in enumerate(cfg.cnn_channels):
            layers += [nn.Conv2d(c_in, c_out, 3, padding=1), nn.ReLU()]
            if i == 1:
                layers.append(nn.MaxPool2d(2))
                size //= 2
            c_in = c_out
        self.conv = nn.Sequential(*layers)
        self.proj = nn.Linear(c_in * size * size, cfg.cnn_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (M, C, F, F) -> (M, cnn_out)
        return F.relu(self.proj(self.conv(x).flatten(1)))


class GraphFilter(nn.Module):
    """One graph filter layer: relu(sum_{k=0..K} S^k H W_k)."""

    def __init__(self, d_in: int, d_out: int, hops: int):
        super().__init__()
        self.taps = nn.ModuleList(nn.Linear(d_in, d_out, bias=(k == 0)) for k in range(hops + 1))

    def forward(self, h: torch.Tensor, s: torch.Tensor) -> torch.Tensor:  # h (B,N,D), s (B,N,N)
        out = self.taps[0](h)
        z = h
        for tap in self.taps[1:]:
            z = torch.bmm(s, z)  # one more hop
            out = out + tap(z)
        return F.relu(out)


def normalise_adjacency(adj: torch.Tensor) -> torch.Tensor:
    """Row-normalised S = D^-1 A; isolated agents get an all-zero row."""
    deg = adj.sum(-1, keepdim=True)
    return adj / deg.clamp(min=1.0)


class GnnNar(nn.Module):
    def __init__(self, cfg: NarConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = FovEncoder(cfg)
        dims = [cfg.cnn_out] + [cfg.feature_dim] * cfg.graph_layers
        self.graph = nn.ModuleList(GraphFilter(a, b, cfg.hops) for a, b in zip(dims[:-1], dims[1:]))
        self.head = nn.Sequential(nn.Linear(cfg.feature_dim, cfg.mlp_hidden), nn.ReLU(),
                                  nn.Linear(cfg.mlp_hidden, NUM_ACTIONS))

    def features(self, fov: torch.Tensor, adj: torch.Tensor) -> torch.Tensor:
        """X_L (B, N, feature_dim) from fov (B, N, C, F, F) and adjacency (B, N, N)."""
        b, n = fov.shape[:2]
        h = self.encoder(fov.reshape(b * n, *fov.shape[2:])).reshape(b, n, -1)
        s = normalise_adjacency(adj)
        for layer in self.graph:
            h = layer(h, s)
        return h

    def forward(self, fov: torch.Tensor, adj: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(logits (B, N, 5), X_L (B, N, feature_dim))."""
        x_l = self.features(fov, adj)
        return self.head(x_l), x_l
