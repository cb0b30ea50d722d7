"""Where a lifelong fleet's tasks come from.

- ``TaskPool``: LoRR's rule. ``numTasksReveal`` x ``teamSize`` tasks of the file are revealed at a time, in
  file order; each finished task reveals the next. Idle robots take revealed tasks through an assignment
  (``core.assignment``). LoRR's task manager wraps round the file when it runs out (task id modulo the file's
  length), and so does this pool: the run ends after its steps, not with the file.
- ``RestartGoals``: POGEMA's ``on_target: restart``. Every robot always has one errand; when it is reached the
  robot gets a new random free cell of its own connected component, other than where it stands, from its
  own generator (seeded from the run's seed), so a run is reproducible robot by robot.

A task whose errand is refused (``core.tasks.check_task``) is dropped with its reason in ``refused``.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from .assignment import assign
from .distance_cache import DistanceCache
from .grid import Cell, GridMap
from .tasks import GoalRefused, Task, check_task


class TaskPool:
    """Tasks revealed a pool at a time; ``take(idle, step)`` hands tasks to idle robots."""

    def __init__(self, grid: GridMap, tasks: Sequence[Task], reveal: int, cache: DistanceCache,
                 assignment: str = "nearest", seed: int = 0):
        if not tasks:
            raise ValueError("a task pool needs at least one task")
        self.grid, self.file, self.reveal, self.cache = grid, list(tasks), max(1, int(reveal)), cache
        self.assignment = assignment
        self.rng = np.random.default_rng(seed)
        self.components = grid.components()
        self.next_index = 0          # the next task of the file to reveal (wraps round)
        self.next_id = 0             # task ids of this run: 0, 1, 2, ... (a wrapped task gets a new id)
        self.open: list[Task] = []   # revealed, not yet assigned, oldest first
        self.revealed: list[Task] = []
        self.refused: list[tuple[int, str]] = []   # (file index, reason)
        self.assigned_count = 0

    def _reveal(self, step: int, count: int) -> None:
        tries = 0
        while count > 0 and tries < len(self.file):
            src = self.file[self.next_index % len(self.file)]
            index = self.next_index % len(self.file)
            self.next_index += 1
            task = Task(self.next_id, src.errands, released=step)
            try:
                check_task(self.grid, task, self.components)
            except GoalRefused as exc:
                self.refused.append((index, exc.reason))
                tries += 1
                continue
            self.next_id += 1
            self.open.append(task)
            self.revealed.append(task)
            count -= 1

    def start(self, step: int = 0) -> None:
        self._reveal(step, self.reveal)

    def finished(self, task: Task, step: int) -> None:
        self._reveal(step, 1)

    def take(self, idle: Mapping[int, Cell], step: int) -> dict[int, Task]:
        if not idle or not self.open:
            return {}
        got = assign(self.assignment, self.cache, idle, self.open, self.rng)
        taken = {t.id for t in got.values()}
        self.open = [t for t in self.open if t.id not in taken]
        self.assigned_count += len(got)
        return got


class RestartGoals:
    """One random errand per robot at a time, a new one as soon as it is reached (POGEMA's restart)."""

    def __init__(self, grid: GridMap, num_robots: int, seed: int = 0):
        self.grid = grid
        label = grid.components()
        self.label = label
        self.cells_of: dict[int, list[Cell]] = {}
        for c in grid.free_cells():
            self.cells_of.setdefault(int(label[c[1], c[0]]), []).append(c)
        seeds = np.random.default_rng(seed).integers(np.iinfo(np.int32).max, size=num_robots)
        self.rngs = [np.random.default_rng(int(s)) for s in seeds]
        self.next_id = 0
        self.open: list[Task] = []
        self.revealed: list[Task] = []
        self.refused: list[tuple[int, str]] = []
        self.assigned_count = 0

    def start(self, step: int = 0) -> None:
        pass

    def finished(self, task: Task, step: int) -> None:
        pass

    def new_goal(self, robot: int, position: Cell) -> Cell:
        cells = self.cells_of[int(self.label[position[1], position[0]])]
        if len(cells) < 2:
            return position   # a robot alone in its pocket of the map: nothing else to reach
        while True:
            c = cells[int(self.rngs[robot].integers(len(cells)))]
            if c != position:
                return c

    def take(self, idle: Mapping[int, Cell], step: int) -> dict[int, Task]:
        out = {}
        for robot in sorted(idle):
            task = Task(self.next_id, (self.new_goal(robot, idle[robot]),), released=step)
            self.next_id += 1
            self.revealed.append(task)
            out[robot] = task
        self.assigned_count += len(out)
        return out
