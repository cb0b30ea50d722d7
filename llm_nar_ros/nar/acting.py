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
  other round a block, each pushing the other off its goal). When the whole fleet comes back to a joint
  state it already stood in during the episode, every agent away from its goal gets seeded Gumbel noise
  on its scores that step, scaled by how often that state came back (``livelock_noise``; 0 turns it off),
  so the cycle breaks, while episodes that never repeat a state keep the network's exact ranking.
"""

from __future__ import annotations

import collections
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


def initial_priorities(distances: Sequence[int]) -> list[float]:
    """PIBT's start priorities, all below 1: farther agents first, ties broken by index (lower first)."""
    n = len(distances)
    scale = max(max(distances, default=0), 1) + 1
    return [0.5 * d / scale + 0.4 * (n - i) / (n + 1) / scale for i, d in enumerate(distances)]


class PibtShield:
    """PIBT over per-agent action preferences; keeps its priorities across the steps of one episode."""

    def __init__(self, grid: GridMap, goals: Sequence[Cell], initial: Sequence[float],
                 rng: np.random.Generator | None = None, livelock_noise: float = 0.0, distances=None,
                 escape: bool = False):
        self.grid = grid
        self.goals = [tuple(g) for g in goals]
        # Distinct fractional parts break ties the same way every run.
        self.priority = [float(p) for p in initial]
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.livelock_noise = livelock_noise
        self.distances = distances  # GoalDistances: enables the parked-agent tie-break
        self.demoted = 0  # moves demoted by that tie-break, for reports
        self.escape = escape          # detour mode for agents caught in a repeated joint state
        self.escaping: set[int] = set()
        self.escapes = 0              # agents sent into detour mode, for reports
        self.seen: dict[tuple[Cell, ...], int] = {}  # joint states of this episode and how often seen
        self.perturbed = 0  # agent-steps whose scores got livelock noise, for reports

    def _livelock_scale(self, positions: Sequence[Cell], count: int) -> np.ndarray:
        """Per agent, the noise scale: 0 unless the whole fleet stands where it stood before in this episode
        (``count`` earlier visits: the policy is going round in a cycle); then every agent away from its goal
        gets noise growing with how often that joint state came back."""
        scale = np.zeros(len(positions))
        if count:
            away = np.array([p != g for p, g in zip(positions, self.goals)])
            scale[away] = self.livelock_noise * min(count, 3)
        return scale

    def _spare_parked(self, positions: Sequence[Cell], prefs: np.ndarray) -> np.ndarray:
        """A decentralised network cannot see other agents' goals, so it happily routes through a cell where
        an agent has parked on its goal and pushes it off (the pushed agent then often pushes back: a
        livelock). When another move is just as short (true distance to the goal) and does not push a parked
        agent, rank that one first."""
        prefs = prefs.copy()
        parked = {p for p, g in zip(positions, self.goals) if p == g}
        if not parked:
            return prefs
        for i, (x, y) in enumerate(positions):
            cand = []
            for a, (dx, dy) in enumerate(ACTION_DELTAS):
                v = (x + dx, y + dy)
                if a and self.grid.is_free(v):
                    cand.append((a, self.distances.at(i, v), v in parked and v != positions[i]))
            free_best = {}
            for a, d, pushes in cand:
                if not pushes and d >= 0:
                    free_best[d] = max(free_best.get(d, -np.inf), prefs[i, a])
            for a, d, pushes in cand:
                if not pushes or d < 0:
                    continue
                alt = max((v for dd, v in free_best.items() if dd <= d), default=None)
                if alt is not None and prefs[i, a] > alt:
                    prefs[i, a] = alt - 1e-3  # just below the equally short alternative
                    self.demoted += 1
        return prefs

    def _detour_prefs(self, i: int, positions: Sequence[Cell], parked: set) -> np.ndarray:
        """Scores from the true distance to agent i's goal on the map with parked agents' cells blocked."""
        goal = self.goals[i]
        blocked = parked - {positions[i], goal}
        adj = self.grid.neighbour_table
        x, y = positions[i]
        # Breadth first from the goal, until the cells agent i can step to are reached: a cell's distance is
        # final when it is first reached (a whole-map search per escaping agent per step was most of a 150-robot
        # window's time: bench/window_latency.py).
        wanted = {v for dx, dy in ACTION_DELTAS if (v := (x + dx, y + dy)) in adj and v not in blocked}
        left = len(wanted - {goal})
        dist = {goal: 0}
        queue = collections.deque([goal])
        while queue and left:
            u = queue.popleft()
            d = dist[u] + 1
            for v in adj[u]:
                if v not in dist and v not in blocked:
                    dist[v] = d
                    queue.append(v)
                    left -= v in wanted
        out = np.full(5, -1e6)
        for a, (dx, dy) in enumerate(ACTION_DELTAS):
            v = (positions[i][0] + dx, positions[i][1] + dy)
            if v in dist:
                out[a] = -dist[v] - (0.5 if a == 0 else 0.0)  # on a tie, moving beats waiting
        return out

    def _apply_escape(self, positions: Sequence[Cell], prefs: np.ndarray, repeated: bool) -> np.ndarray:
        """Agents away from their goal when the fleet repeats a joint state leave the network's ranking for a
        detour round the parked agents, and keep it until they reach their goal (one step of detour alone
        would be undone by the network the next step)."""
        self.escaping = {i for i in self.escaping if positions[i] != self.goals[i]}
        if repeated:
            new = {i for i, (p, g) in enumerate(zip(positions, self.goals)) if p != g} - self.escaping
            self.escapes += len(new)
            self.escaping |= new
        if not self.escaping:
            return prefs
        prefs = prefs.copy()
        parked = {p for p, g in zip(positions, self.goals) if p == g}
        for i in self.escaping:
            prefs[i] = self._detour_prefs(i, positions, parked) + 1e-3 * prefs[i]
        return prefs

    def update_priorities(self, positions: Sequence[Cell]) -> None:
        for i, (p, g) in enumerate(zip(positions, self.goals)):
            frac = self.priority[i] - int(self.priority[i])
            self.priority[i] = frac if tuple(p) == g else self.priority[i] + 1.0

    def __call__(self, positions: Sequence[Cell], prefs: np.ndarray) -> list[int]:
        """Joint action (action indices); ``prefs`` (agents, 5) higher is better."""
        positions = [tuple(p) for p in positions]
        self.update_priorities(positions)
        n = len(positions)
        if self.distances is not None:
            prefs = self._spare_parked(positions, prefs)
        key = tuple(positions)
        earlier = self.seen.get(key, 0)  # visits of this joint state before this step
        self.seen[key] = earlier + 1
        if self.escape:
            prefs = self._apply_escape(positions, prefs, earlier > 0)
        if self.livelock_noise > 0:
            scale = self._livelock_scale(positions, earlier)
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
