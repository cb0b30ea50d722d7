"""From the network's action scores to one executable joint action.

Three ways, all ending in the environment's rules (``core.env.resolve_joint_action``) so nothing else is
ever executed:

- ``greedy``: every agent takes its most likely action; conflicts then revert movers to "stay".
- ``sample``: every agent samples from softmax(logits / temperature) with a seeded generator.
- ``shielded``: collision shielding with PIBT (Okumura et al. 2019, as CS-PIBT in Veerapaneni et al. 2024):
  agents in priority order take their most likely action whose cell is still free, pushing an agent that
  stands there to move first (priority inheritance) and falling back to their next choice otherwise. The
  network ranks the moves; PIBT only keeps them conflict-free. Priorities grow each step an agent is away
  from its goal, so nobody is starved. PIBT with fixed preferences can livelock (two agents chasing each
  other round a block, each pushing the other off its goal): an agent that enters a cell it had already
  entered before in the episode, away from its goal, gets seeded Gumbel noise on its scores, scaled by how
  often it has come back (``livelock_noise``; 0, the default, turns it off: see bench/results/nar-ablation.md), so the cycle breaks while agents that make
  progress keep the network's exact ranking.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..core.env import resolve_joint_action
from ..core.grid import ACTION_DELTAS, Cell, GridMap

ACTING_MODES = ("greedy", "sample", "shielded")


def softmax(logits: np.ndarray, temperature: float = 1.0) -> np.ndarray:
    z = logits / max(temperature, 1e-6)
    z = z - z.max(-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(-1, keepdims=True)


class PibtShield:
    """PIBT over per-agent action preferences; keeps its priorities across the steps of one episode."""

    def __init__(self, grid: GridMap, goals: Sequence[Cell], initial: Sequence[float],
                 rng: np.random.Generator | None = None, livelock_noise: float = 0.0):
        self.grid = grid
        self.goals = [tuple(g) for g in goals]
        # Distinct fractional parts break ties the same way every run.
        self.priority = [float(p) for p in initial]
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.livelock_noise = livelock_noise
        self.previous: list[Cell] | None = None
        self.entries: list[dict[Cell, int]] = [dict() for _ in goals]
        self.perturbed = 0  # agent-steps whose scores got livelock noise, for reports

    def _livelock_scale(self, positions: Sequence[Cell]) -> np.ndarray:
        """Per agent, the noise scale: 0 unless it has re-entered its current cell away from its goal."""
        scale = np.zeros(len(positions))
        for i, p in enumerate(positions):
            if self.previous is None or self.previous[i] != p:
                self.entries[i][p] = self.entries[i].get(p, 0) + 1
            count = self.entries[i].get(p, 1)
            if count >= 2 and p != self.goals[i]:
                scale[i] = self.livelock_noise * min(count - 1, 3)
        self.previous = list(positions)
        return scale

    def update_priorities(self, positions: Sequence[Cell]) -> None:
        for i, (p, g) in enumerate(zip(positions, self.goals)):
            frac = self.priority[i] - int(self.priority[i])
            self.priority[i] = frac if tuple(p) == g else self.priority[i] + 1.0

    def __call__(self, positions: Sequence[Cell], prefs: np.ndarray) -> list[int]:
        """Joint action (action indices); ``prefs`` (agents, 5) higher is better."""
        positions = [tuple(p) for p in positions]
        self.update_priorities(positions)
        n = len(positions)
        if self.livelock_noise > 0:
            scale = self._livelock_scale(positions)
            if scale.any():
                self.perturbed += int((scale > 0).sum())
                prefs = prefs + scale[:, None] * self.rng.gumbel(size=prefs.shape)
        occupant = {p: i for i, p in enumerate(positions)}
        reserved: dict[Cell, int] = {}
        target: list[Cell | None] = [None] * n
        order_of = [np.argsort(-prefs[i], kind="stable") for i in range(n)]

        def pibt(i: int, parent: int | None) -> bool:
            here = positions[i]
            for a in order_of[i]:
                dx, dy = ACTION_DELTAS[a]
                v = (here[0] + dx, here[1] + dy)
                if not self.grid.is_free(v) or v in reserved:
                    continue
                if parent is not None and v == positions[parent]:
                    continue  # would swap with the agent pushing us
                reserved[v] = i
                target[i] = v
                k = occupant.get(v)
                if k is not None and k != i and target[k] is None and not pibt(k, i):
                    continue  # k could not make room: try our next choice (k now stays on v)
                return True
            reserved[here] = i  # nothing worked: stay (the caller pushed us, so it will try elsewhere)
            target[i] = here
            return False

        for i in sorted(range(n), key=lambda j: -self.priority[j]):
            if target[i] is None:
                pibt(i, None)
        actions = []
        for i in range(n):
            t = target[i]
            d = (t[0] - positions[i][0], t[1] - positions[i][1])
            actions.append(ACTION_DELTAS.index(d))
        return actions


def choose_actions(mode: str, grid: GridMap, positions: Sequence[Cell], logits: np.ndarray,
                   rng: np.random.Generator | None = None, temperature: float = 1.0,
                   shield: PibtShield | None = None) -> tuple[list[int], list[int]]:
    """(proposed actions, executed actions after the environment's rules)."""
    if mode == "greedy":
        proposed = [int(a) for a in logits.argmax(-1)]
    elif mode == "sample":
        if rng is None:
            raise ValueError("sampled acting needs a seeded generator")
        p = softmax(logits, temperature)
        proposed = [int(rng.choice(5, p=row)) for row in p]
    elif mode == "shielded":
        if shield is None:
            raise ValueError("shielded acting needs a PibtShield for the episode")
        proposed = shield(positions, logits)
    else:
        raise ValueError(f"unknown acting mode {mode!r} (known: {', '.join(ACTING_MODES)})")
    _, executed, _, _ = resolve_joint_action(grid, positions, proposed)
    return proposed, executed
