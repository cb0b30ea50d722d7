"""The MAPF environment with the paper's joint-step rules, episode end and metrics.

One joint step: a move off the map or into an obstacle becomes "stay" (counted as invalid); then vertex
conflicts (two agents in one cell) and swap conflicts (two agents exchanging cells) send the moving
agents involved back to "stay", repeated until no conflict is left (each counted as reverted). Agents may
leave their goal again. The episode ends when every agent stands on its goal or after ``t_max`` steps.
"""

from __future__ import annotations

import operator
from dataclasses import asdict, dataclass
from typing import Sequence

from .grid import ACTION_DELTAS, Cell, GridMap
from .instance import MAPFInstance


@dataclass(frozen=True)
class StepOutcome:
    positions: tuple[Cell, ...]
    executed: tuple[int, ...]  # the action each agent really executed (after the rules)
    invalid: tuple[int, ...]   # agents whose move left the map, hit an obstacle, or was not an action
    reverted: tuple[int, ...]  # agents sent back to stay by a vertex or swap conflict
    done: bool


def resolve_joint_action(grid: GridMap, positions: Sequence[Cell], actions: Sequence[int]
                         ) -> tuple[list[Cell], list[int], list[int], list[int]]:
    """Apply the step rules to one joint action. Returns (next positions, executed, invalid, reverted).

    Pure function shared by the environment, the planners' safety filter and the dispatcher's re-check.
    Anything that is not an integer action index in 0..4 counts as invalid and becomes stay, and so does a
    missing entry at the end; more entries than agents is a caller's error (ValueError).
    """
    n = len(positions)
    if len(actions) > n:
        raise ValueError(f"joint action has {len(actions)} entries for {n} agents")
    nxt: list[Cell] = list(positions)
    executed = [0] * n
    invalid: list[int] = []
    for i, (pos, act) in enumerate(zip(positions, actions)):
        try:
            act = operator.index(act)  # ints and numpy integers; floats, strings and None are invalid
        except TypeError:
            act = -1
        if isinstance(actions[i], bool) or not 0 <= act < len(ACTION_DELTAS):
            invalid.append(i)
            continue
        if act == 0:
            continue
        dx, dy = ACTION_DELTAS[act]
        cand = (pos[0] + dx, pos[1] + dy)
        if grid.is_free(cand):
            nxt[i] = cand
            executed[i] = act
        else:
            invalid.append(i)
    if len(actions) < n:
        invalid.extend(range(len(actions), n))
    reverted: set[int] = set()
    while True:
        revert: set[int] = set()
        occupants: dict[Cell, list[int]] = {}
        for i, c in enumerate(nxt):
            occupants.setdefault(c, []).append(i)
        for group in occupants.values():
            if len(group) > 1:
                revert.update(i for i in group if nxt[i] != positions[i])
        origin = {positions[i]: i for i in range(n) if nxt[i] != positions[i]}
        for i in range(n):
            j = origin.get(nxt[i])
            if j is not None and j != i and nxt[j] == positions[i]:
                revert.update((i, j))
        if not revert:
            break
        for i in revert:
            nxt[i] = positions[i]
            executed[i] = 0
        reverted |= revert
    return nxt, executed, sorted(invalid), sorted(reverted)


class MAPFEnv:
    """A step-by-step MAPF episode on one instance (small and explicit, in the spirit of pogema)."""

    def __init__(self, instance: MAPFInstance, t_max: int | None = None) -> None:
        self.instance = instance
        self.t_max = instance.t_max if t_max is None else int(t_max)
        self.reset()

    def reset(self) -> tuple[Cell, ...]:
        self.positions: tuple[Cell, ...] = self.instance.starts
        self.t = 0
        goals = self.instance.goals
        # arrival[i]: the step from which agent i has stood on its goal, None while it is elsewhere.
        self.arrival: list[int | None] = [0 if p == g else None for p, g in zip(self.positions, goals)]
        self.history: list[tuple[Cell, ...]] = [self.positions]
        self.invalid_moves = 0
        self.reverted_moves = 0
        return self.positions

    @property
    def done(self) -> bool:
        return self.all_at_goal or self.t >= self.t_max

    @property
    def all_at_goal(self) -> bool:
        return all(a is not None for a in self.arrival)

    def step(self, actions: Sequence[int]) -> StepOutcome:
        if self.done:
            raise RuntimeError("step() called on a finished episode; call reset()")
        nxt, executed, invalid, reverted = resolve_joint_action(self.instance.grid, self.positions, actions)
        self.positions = tuple(nxt)
        self.t += 1
        for i, (p, g) in enumerate(zip(self.positions, self.instance.goals)):
            if p != g:
                self.arrival[i] = None
            elif self.arrival[i] is None:
                self.arrival[i] = self.t
        self.history.append(self.positions)
        self.invalid_moves += len(invalid)
        self.reverted_moves += len(reverted)
        return StepOutcome(self.positions, tuple(executed), tuple(invalid), tuple(reverted), self.done)

    def metrics(self) -> "EpisodeMetrics":
        return episode_metrics(self.arrival, self.t, self.t_max, self.invalid_moves, self.reverted_moves)


@dataclass(frozen=True)
class EpisodeMetrics:
    """The paper's metrics of one episode, plus the usual MAPF ones.

    success_rate = agents on their goal at the end / agents; average_step = sum of arrival steps (t_max for
    an agent not on its goal) / (agents * t_max); csr = every agent on its goal.
    """

    agents: int
    success_rate: float
    average_step: float
    csr: bool
    soc: int
    makespan: int
    steps: int
    t_max: int
    invalid_moves: int
    reverted_moves: int

    def as_dict(self) -> dict:
        return asdict(self)


def episode_metrics(arrival: Sequence[int | None], steps: int, t_max: int, invalid_moves: int = 0,
                    reverted_moves: int = 0) -> EpisodeMetrics:
    n = len(arrival)
    costs = [t_max if a is None else a for a in arrival]
    succeeded = sum(a is not None for a in arrival)
    return EpisodeMetrics(agents=n, success_rate=succeeded / n, average_step=sum(costs) / (n * t_max),
                          csr=succeeded == n, soc=sum(costs), makespan=max(costs), steps=steps, t_max=t_max,
                          invalid_moves=invalid_moves, reverted_moves=reverted_moves)
