"""Tasks of a lifelong fleet: one errand cell, or several visited in order (LoRR 2024+), and goal refusal.

A robot finishes an errand by standing on it; a task is finished with its last errand. A goal off the map,
on an obstacle, or in another connected component than the robot that would serve it is refused with the
reason (``goal_refusal``), never planned for.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import MapError
from .grid import Cell, GridMap


@dataclass(frozen=True)
class Task:
    """``errands`` in the order they must be visited; ``released`` is the step the task became known."""

    id: int
    errands: tuple[Cell, ...]
    released: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "errands", tuple(tuple(map(int, c)) for c in self.errands))
        if not self.errands:
            raise MapError(f"task {self.id}: no errand")


class GoalRefused(MapError):
    """A goal no robot may be sent to; ``reason`` says why (off the map, obstacle, unreachable); ``errand`` is
    the index of the errand at fault in its task, where there is one."""

    def __init__(self, message: str, reason: str, errand: int | None = None):
        super().__init__(message)
        self.reason = reason
        self.errand = errand


def goal_refusal(grid: GridMap, cell: Cell, start: Cell | None = None,
                 components: np.ndarray | None = None) -> str | None:
    """Why ``cell`` cannot be a goal (for a robot at ``start``, when given), or None when it can."""
    cell = tuple(map(int, cell))
    if not grid.in_bounds(cell):
        return f"{cell} is outside the {grid.width}x{grid.height} map"
    if not grid.is_free(cell):
        return f"{cell} is on an obstacle"
    if start is not None:
        label = components if components is not None else grid.components()
        if label[cell[1], cell[0]] != label[start[1], start[0]]:
            return f"{cell} is unreachable from {tuple(start)}"
    return None


def check_task(grid: GridMap, task: Task, components: np.ndarray | None = None, where: str = "") -> None:
    """Raise ``GoalRefused`` for a task with an errand that no robot could finish, or errands that cannot reach
    each other (the robot would be stuck between two of them)."""
    label = components if components is not None else grid.components()
    previous = None
    for k, cell in enumerate(task.errands):
        reason = goal_refusal(grid, cell, previous, label)
        if reason is not None:
            prefix = f"{where}: " if where else ""
            raise GoalRefused(f"{prefix}task {task.id}: errand {k}: {reason}", reason, k)
        previous = cell
