"""A learning-free baseline: PIBT with preferences from true distances only (no network).

The same shield as the NAR's ``shielded`` acting (``nar.acting.PibtShield`` with the parked-agent
tie-break and the detour mode), fed with -distance-to-goal instead of the network's scores, so an
evaluation shows what the GNN-NAR adds over the search around it.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from ..core.env import resolve_joint_action
from ..core.grid import ACTION_DELTAS, Cell
from ..core.instance import MAPFInstance
from ..nar.acting import PibtShield, initial_priorities
from ..nar.features import GoalDistances, check_positions


class PibtPlanner:
    name = "pibt"

    def __init__(self, seed: int = 0):
        self.seed = seed
        self.instance: Optional[MAPFInstance] = None

    def reset(self, instance: MAPFInstance) -> None:
        self.instance = instance
        self.dist = GoalDistances(instance.grid, instance.goals)
        d = [self.dist.at(i, s) for i, s in enumerate(instance.starts)]
        self.shield = PibtShield(instance.grid, instance.goals, initial_priorities(d),
                                 rng=np.random.default_rng(self.seed), distances=self.dist, escape=True)

    def act(self, positions: Sequence[Cell], step: int) -> list[int]:
        if self.instance is None:
            raise RuntimeError("act() before reset()")
        positions = [tuple(map(int, p)) for p in positions]
        check_positions(self.instance.grid, positions)
        prefs = np.full((len(positions), 5), -1e9)
        for i, (x, y) in enumerate(positions):
            for a, (dx, dy) in enumerate(ACTION_DELTAS):
                c = (x + dx, y + dy)
                if self.instance.grid.is_free(c):
                    prefs[i, a] = -self.dist.at(i, c) - (0.5 if a == 0 else 0.0)  # ties: moving beats waiting
        _, executed, _, _ = resolve_joint_action(self.instance.grid, positions, self.shield(positions, prefs))
        return executed
