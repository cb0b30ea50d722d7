"""The lifelong MAPF environment: the one-shot environment's step rules on goals that keep changing.

One step applies ``core.env.resolve_joint_action`` (an invalid move becomes stay; vertex and swap conflicts
send the movers back), then every robot standing on its current errand finishes it (LoRR's event
``[step, robot, task, errands done]``), a task with no errand left is finished and reported to its source,
and idle robots take new tasks. There is no end on all-at-goal: the caller runs it for as many steps as it
wants. A robot without a task is still an agent on the map; planners see its goal as None.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

from .distance_cache import DistanceCache
from .env import resolve_joint_action
from .grid import Cell, GridMap
from .tasks import Task


@dataclass
class LifelongStep:
    positions: tuple[Cell, ...]
    executed: tuple[int, ...]
    invalid: tuple[int, ...]
    reverted: tuple[int, ...]
    errands_done: list[tuple[int, int, int]]     # (robot, task id, errands of the task done so far)
    tasks_done: list[tuple[int, int]]            # (robot, task id)
    collisions: int                              # executed vertex + swap conflicts (0 unless a rule broke)


@dataclass
class LifelongCounters:
    steps: int = 0
    tasks_finished: int = 0
    errands_finished: int = 0
    idle_robot_steps: int = 0
    invalid: int = 0
    reverted: int = 0
    executed_collisions: int = 0
    events: list = field(default_factory=list)           # LoRR: [step, robot, task id, sequence id]
    latencies: list = field(default_factory=list)        # steps from a task's release to its end
    finished_per_step: list = field(default_factory=list)


def executed_conflicts(before: Sequence[Cell], after: Sequence[Cell]) -> int:
    """Vertex conflicts (robots sharing a cell) plus swaps (two robots exchanging cells) in one step."""
    count = len(after) - len(set(after))
    origin = {c: i for i, c in enumerate(before)}
    for i, c in enumerate(after):
        j = origin.get(c)
        if j is not None and j < i and after[j] == before[i] and c != before[i]:
            count += 1
    return count


class LifelongEnv:
    """``source`` is a ``core.task_source`` object (``start``, ``take``, ``finished``)."""

    def __init__(self, grid: GridMap, starts: Sequence[Cell], source, cache: Optional[DistanceCache] = None):
        self.grid = grid
        self.starts = tuple(tuple(map(int, s)) for s in starts)
        if len(set(self.starts)) != len(self.starts):
            raise ValueError("two robots share a start cell")
        self.source = source
        self.cache = cache or DistanceCache(grid)
        self.reset()

    def reset(self) -> None:
        self.positions: list[Cell] = list(self.starts)
        self.step_count = 0
        self.task: list[Optional[Task]] = [None] * len(self.starts)
        self.errand: list[int] = [0] * len(self.starts)   # index of each robot's current errand in its task
        self.counters = LifelongCounters()
        self.invalid_log: list[tuple[int, int]] = []   # (step, robot) of each move that became a wait
        self.source.start(0)
        self._assign()

    @property
    def num_robots(self) -> int:
        return len(self.starts)

    def goals(self) -> list[Optional[Cell]]:
        """Each robot's current errand cell, None for an idle robot."""
        return [t.errands[k] if t is not None else None for t, k in zip(self.task, self.errand)]

    def _assign(self) -> None:
        idle = {i: self.positions[i] for i, t in enumerate(self.task) if t is None}
        for robot, task in self.source.take(idle, self.step_count).items():
            self.task[robot], self.errand[robot] = task, 0

    def step(self, actions: Sequence[int]) -> LifelongStep:
        before = tuple(self.positions)
        nxt, executed, invalid, reverted = resolve_joint_action(self.grid, before, actions)
        collisions = executed_conflicts(before, nxt)
        self.positions = list(nxt)
        self.step_count += 1
        c = self.counters
        c.steps += 1
        c.invalid += len(invalid)
        self.invalid_log += [(self.step_count, i) for i in invalid]
        c.reverted += len(reverted)
        c.executed_collisions += collisions
        errands, finished = [], []
        for robot, task in enumerate(self.task):
            if task is None:
                c.idle_robot_steps += 1
                continue
            while self.errand[robot] < len(task.errands) and task.errands[self.errand[robot]] == nxt[robot]:
                self.errand[robot] += 1
                errands.append((robot, task.id, self.errand[robot]))
                c.events.append([self.step_count, robot, task.id, self.errand[robot]])
            if self.errand[robot] == len(task.errands):
                finished.append((robot, task.id))
                c.latencies.append(self.step_count - task.released)
                self.task[robot] = None
                self.source.finished(task, self.step_count)
        c.errands_finished += len(errands)
        c.tasks_finished += len(finished)
        c.finished_per_step.append(len(finished))
        self._assign()
        return LifelongStep(tuple(nxt), tuple(executed), tuple(invalid), tuple(reverted), errands, finished,
                            collisions)
