"""Which idle robot takes which open task: pure, seeded, by true path distance to the task's first errand.

``assign_nearest``: oldest task first, each to the nearest idle robot that can reach it (ties broken by a
seeded random order of the robots). ``assign_batch``: all at once, the assignment that minimises the summed
distance (``scipy.optimize.linear_sum_assignment``), for when many robots are idle together.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from .distance_cache import DistanceCache
from .grid import Cell
from .tasks import Task

ASSIGNERS = ("nearest", "batch")


def _tie_order(robots: Sequence[int], rng: np.random.Generator) -> dict[int, float]:
    """A seeded tie-break key per robot in (0, 1): distinct, so no two robots ever tie."""
    perm = rng.permutation(len(robots))
    return {r: (int(k) + 1) / (len(robots) + 1) for r, k in zip(robots, perm)}


def assign_nearest(cache: DistanceCache, idle: Mapping[int, Cell], tasks: Sequence[Task],
                   rng: np.random.Generator) -> dict[int, Task]:
    """{robot: task}; tasks in the given order (oldest first), each to the nearest idle robot left."""
    free = dict(idle)
    tie = _tie_order(sorted(free), rng)
    width = cache.grid.width
    out: dict[int, Task] = {}
    for task in tasks:
        if not free:
            break
        dist = cache.distances(task.errands[0])
        best, best_key = None, None
        for robot, (x, y) in free.items():
            d = int(dist[y * width + x])
            if d < 0:
                continue
            key = d + tie[robot]
            if best_key is None or key < best_key:
                best, best_key = robot, key
        if best is not None:
            out[best] = task
            del free[best]
    return out


def assign_batch(cache: DistanceCache, idle: Mapping[int, Cell], tasks: Sequence[Task],
                 rng: np.random.Generator) -> dict[int, Task]:
    """{robot: task} minimising the summed distance over min(robots, tasks) pairs (the oldest tasks first when
    there are more tasks than robots, so no task waits for ever)."""
    from scipy.optimize import linear_sum_assignment

    robots = sorted(idle)
    if not robots or not tasks:
        return {}
    tasks = list(tasks)[:len(robots)]
    tie = _tie_order(robots, rng)
    width = cache.grid.width
    big = float(cache.grid.width * cache.grid.height * 4)
    cost = np.empty((len(robots), len(tasks)))
    for j, task in enumerate(tasks):
        dist = cache.distances(task.errands[0])
        for i, r in enumerate(robots):
            x, y = idle[r]
            d = int(dist[y * width + x])
            cost[i, j] = big if d < 0 else d + 1e-3 * tie[r]
    rows, cols = linear_sum_assignment(cost)
    return {robots[i]: tasks[j] for i, j in zip(rows, cols) if cost[i, j] < big}


def assign(name: str, cache: DistanceCache, idle: Mapping[int, Cell], tasks: Sequence[Task],
           rng: np.random.Generator) -> dict[int, Task]:
    if name == "nearest":
        return assign_nearest(cache, idle, tasks, rng)
    if name == "batch":
        return assign_batch(cache, idle, tasks, rng)
    raise ValueError(f"unknown assignment {name!r} (known: {', '.join(ASSIGNERS)})")
