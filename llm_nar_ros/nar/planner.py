"""The GNN-NAR as a planner: features of the state -> network -> acting (greedy, sampled or shielded)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
import torch

from ..core.errors import ConfigError
from ..core.grid import Cell
from ..core.instance import MAPFInstance
from .acting import ACTING_MODES, PibtShield, choose_actions, initial_priorities
from .checkpoint import DEFAULT_CHECKPOINT, load_checkpoint
from .features import GoalDistances, state_features


class NarPlanner:
    """Decentralised GNN-NAR policy. After ``act``: ``last_features`` (X_L, agents x feature_dim),
    ``last_logits``, ``last_proposal`` (before the conflict rules) and ``last_inference_s``."""

    name = "nar"

    def __init__(self, checkpoint: str | Path = DEFAULT_CHECKPOINT, acting: str = "shielded", seed: int = 0,
                 temperature: float = 1.0, threads: int = 1, model=None, livelock_noise: float = 0.0,
                 spare_parked: bool = True, escape: bool = True):
        if acting not in ACTING_MODES:
            raise ConfigError(f"acting: unknown mode {acting!r} (known: {', '.join(ACTING_MODES)})")
        if threads > 0:
            torch.set_num_threads(threads)  # one small forward pass: threads cost more than they give
        if model is None:
            model, self.meta = load_checkpoint(checkpoint)
        else:
            self.meta = {}
        self.model = model.eval()
        self.spec = model.cfg.features
        self.acting, self.seed, self.temperature = acting, seed, temperature
        self.livelock_noise = livelock_noise  # shielded acting: noise when the fleet goes in circles
        self.spare_parked = spare_parked      # shielded acting: do not push parked agents needlessly
        self.escape = escape                  # shielded acting: detours out of a repeated joint state
        self.instance: Optional[MAPFInstance] = None
        self.last_features: Optional[np.ndarray] = None
        self.last_logits: Optional[np.ndarray] = None
        self.last_proposal: Optional[list[int]] = None
        self.last_adjacency: Optional[np.ndarray] = None
        self.last_inference_s = 0.0

    def reset(self, instance: MAPFInstance) -> None:
        self.instance = instance
        self.dist = GoalDistances(instance.grid, instance.goals) \
            if self.spec.cost_to_go or self.spare_parked else None
        self.rng = np.random.default_rng(self.seed)
        d = [self.dist.at(i, s) if self.dist else abs(s[0] - g[0]) + abs(s[1] - g[1])
             for i, (s, g) in enumerate(zip(instance.starts, instance.goals))]
        self.shield = PibtShield(instance.grid, instance.goals, initial_priorities(d),
                                 rng=np.random.default_rng(self.seed), livelock_noise=self.livelock_noise,
                                 distances=self.dist if self.spare_parked else None, escape=self.escape)

    def infer(self, positions: Sequence[Cell]) -> tuple[np.ndarray, np.ndarray]:
        """(logits (agents, 5), X_L (agents, feature_dim)) for a state; a bad cell raises MapError."""
        if self.instance is None:
            raise RuntimeError("infer() before reset()")
        fov, adj = state_features(self.instance.grid, positions, self.instance.goals, self.spec, self.dist)
        self.last_adjacency = adj   # the communication graph of this state (the fusion's attention mask)
        with torch.inference_mode():
            logits, x_l = self.model(torch.from_numpy(fov)[None], torch.from_numpy(adj)[None])
        return logits[0].numpy(), x_l[0].numpy()

    def act(self, positions: Sequence[Cell], step: int) -> list[int]:
        if self.instance is None:
            raise RuntimeError("act() before reset()")
        positions = [tuple(map(int, p)) for p in positions]
        t0 = time.perf_counter()  # infer() validates the positions (state_features), once
        logits, x_l = self.infer(positions)
        proposed, executed = choose_actions(self.acting, self.instance.grid, positions, logits, self.rng,
                                            self.temperature, self.shield)
        self.last_inference_s = time.perf_counter() - t0
        self.last_features, self.last_logits, self.last_proposal = x_l, logits, proposed
        return executed
