"""Space utilisation before the search ("scatter", as LaCAM3 uses it): paths that spread a dense fleet out.

LaCAM*'s PIBT sends every agent down its shortest path, so on a crowded map many meet in the same corridor and
the first plan is long. Here each agent first gets a path at most ``margin`` steps longer than its shortest,
chosen to cross the other agents' paths as seldom as possible: agents are planned one at a time in a random
order, each by a best-first search over cells (fewest collisions first, then the shortest; a cell is settled
once), against the current paths of all the others. Passes repeat while the collision count falls (at least
two). PIBT then prefers, from a cell on an agent's path, the next cell on it (core/lacam.py).

A collision is an event between two paths: both on one cell at one time, a swap along one edge, or one path
crossing the goal the other already rests on. ``collisions`` counts each once.

The compiled core (``_lns_native.scatter``, built by setup.py) runs the same passes when it is built; both draw
from the same SplitMix64 stream and break ties the same way, so they return the same paths (test/core).
"""

from __future__ import annotations

import heapq
import time
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from .grid import GridMap
from .lns import SplitMix64, _sample
from .native import NATIVE as _native
from .native import wanted

_MASK = (1 << 64) - 1
MARGIN = 10          # LaCAM3's default: a path may be up to 10 steps longer than the agent's shortest


@dataclass
class ScatterResult:
    paths: list = field(default_factory=list)     # per agent, cell ids from start to goal ([] where none)
    collisions: int = 0                           # in the paths returned
    passes: int = 0
    history: list = field(default_factory=list)   # collisions after each pass
    native: bool = False
    complete: bool = True                         # False: the deadline cut a pass short

    def next_cells(self) -> list[dict[int, int]]:
        """Per agent: cell -> the next cell on its path (PIBT's preferred move from there)."""
        return [dict(zip(p, p[1:])) for p in self.paths]


class _Table:
    """Who is where when (``cell -> [agents at t]`` per time step) and who rests on which goal from when."""

    def __init__(self, n_cells: int):
        self.at: list[list[list[int]]] = [[] for _ in range(n_cells)]
        self.ends: list[list[tuple[int, int]]] = [[] for _ in range(n_cells)]   # cell -> (arrival, agent)

    def _here(self, v: int, t: int) -> list[int]:
        row = self.at[v]
        return row[t] if t < len(row) else []

    def move_cost(self, v: int, u: int, t: int) -> int:
        """Collisions of a move v (at t) -> u (at t + 1) with the paths in the table."""
        cost = len(self._here(u, t + 1))
        before = self._here(u, t)
        if before:
            cost += sum(1 for j in self._here(v, t + 1) if j in before)
        return cost + sum(1 for arrival, _ in self.ends[u] if arrival < t + 1)

    def path_cost(self, path: Sequence[int]) -> int:
        """Collisions of ``path`` (not in the table) with the paths in the table, each event once."""
        cost = sum(self.move_cost(path[t - 1], path[t], t - 1) for t in range(1, len(path)))
        row = self.at[path[-1]]
        return cost + sum(len(row[t]) for t in range(len(path), len(row)))   # others crossing its goal later

    def add(self, agent: int, path: Sequence[int]) -> None:
        for t, v in enumerate(path):
            row = self.at[v]
            while len(row) <= t:
                row.append([])
            row[t].append(agent)
        self.ends[path[-1]].append((len(path) - 1, agent))

    def remove(self, agent: int, path: Sequence[int]) -> None:
        for t, v in enumerate(path):
            self.at[v][t].remove(agent)
        self.ends[path[-1]].remove((len(path) - 1, agent))


def _search(start: int, goal: int, dist: Sequence[int], bound: int, adj, table: _Table) -> list[int]:
    """The path of fewest collisions (then shortest) within ``bound`` steps; a cell is settled once."""
    heap = [(0, dist[start], start, 0, -1)]     # (collisions, f, cell, g, parent)
    parent: dict[int, int] = {}
    while heap:
        c, _, v, g, p = heapq.heappop(heap)
        if v in parent:
            continue
        parent[v] = p
        if v == goal:
            break
        for u in adj[v]:
            if u == start or u in parent or g + 1 + dist[u] > bound:
                continue
            heapq.heappush(heap, (c + table.move_cost(v, u, g), g + 1 + dist[u], u, g + 1, v))
    if goal not in parent:
        return []
    path = [goal]
    while parent[path[-1]] != -1:
        path.append(parent[path[-1]])
    return path[::-1]


def _scatter_python(adj, starts, goals, dists, n_cells: int, margin: int, seed: int, max_passes: int,
                    deadline: float) -> dict:
    n = len(starts)
    rng = SplitMix64(seed)
    table = _Table(n_cells)
    paths: list[list[int]] = [[] for _ in range(n)]
    total, passes, history, complete = 0, 0, [], True
    while True:
        before = total
        passes += 1
        order = _sample(rng, list(range(n)), n)
        for i in order:
            if time.perf_counter() > deadline:
                complete = False
                break
            if paths[i]:
                table.remove(i, paths[i])
                total -= table.path_cost(paths[i])
            d = dists[i]
            path = _search(starts[i], goals[i], d, d[starts[i]] + margin, adj, table)
            if path:
                total += table.path_cost(path)
                table.add(i, path)
            paths[i] = path
        history.append(total)
        if not complete or total == 0 or (max_passes and passes >= max_passes) or (passes >= 2 and total >= before):
            break
    return {"paths": paths, "collisions": total, "passes": passes, "history": history, "complete": complete}


def scatter(grid: GridMap, starts: Sequence[int], goals: Sequence[int], dists: Sequence[Sequence[int]],
            margin: int = MARGIN, seed: int = 0, max_passes: int = 0, deadline: float = float("inf"),
            native: Optional[bool] = None) -> ScatterResult:
    """Spread-out paths for agents at cell ids ``starts`` bound for ``goals`` (``dists[i]``: distances to
    agent i's goal, a large number where unreachable). ``max_passes`` (0: while the collisions fall) and
    ``deadline`` (time.perf_counter()) stop it early; ``native``: None runs the compiled core when built, True
    requires it, False runs the Python. A path is [] for an agent that cannot reach its goal."""
    if margin < 0:
        raise ValueError(f"margin must be >= 0, got {margin}")
    use_native = wanted(native)
    if use_native:
        offsets, flat = grid.csr()
        out = _native.scatter(offsets, flat, np.asarray(starts, dtype=np.int32), np.asarray(goals, dtype=np.int32),
                              np.asarray(dists, dtype=np.int32), margin, seed & _MASK, max_passes,
                              max(0.0, deadline - time.perf_counter()))
    else:
        out = _scatter_python(grid.adjacency(), list(starts), list(goals), dists, grid.width * grid.height, margin,
                              seed & _MASK, max_passes, deadline)
    return ScatterResult(paths=[list(p) for p in out["paths"]], collisions=out["collisions"], passes=out["passes"],
                         history=list(out["history"]), native=use_native, complete=out["complete"])
