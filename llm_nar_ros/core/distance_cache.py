"""True shortest-path distances to many goal cells, kept in an LRU cache.

Lifelong planning asks for a new goal's distance map every time a robot finishes an errand: at 1,000 robots
on LoRR's 140 x 500 warehouse that is several maps a step (one breadth-first search of 38,643 free cells takes
about 13 ms here; scipy's compiled Dijkstra is no faster on these graphs, 23 ms on a free 140 x 500 grid like
``GridMap.distance_list``), so maps of goals that come back (a warehouse's delivery cells) are kept, up to
``max_bytes``.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
from .grid import Cell, GridMap


class DistanceCache:
    """``distances(goal)``: a flat int32 array over cell ids (``y * width + x``), -1 where unreachable."""

    def __init__(self, grid: GridMap, max_bytes: int = 512 << 20):
        self.grid = grid
        n = grid.width * grid.height
        self.capacity = max(1, max_bytes // (4 * n))
        self.maps: OrderedDict[int, np.ndarray] = OrderedDict()
        self.computed = 0   # maps computed (cache misses), for reports

    def __getstate__(self) -> dict:
        # A snapshot keeps the map and the settings, not the maps (hundreds of MB at fleet size): they come back
        # on demand.
        return {**self.__dict__, "maps": OrderedDict()}

    def distances(self, goal: Cell) -> np.ndarray:
        key = self.grid.index(goal)
        found = self.maps.get(key)
        if found is not None:
            self.maps.move_to_end(key)
            return found
        out = np.asarray(self.grid.distance_list(goal), dtype=np.int32)
        out.setflags(write=False)
        self.maps[key] = out
        self.computed += 1
        if len(self.maps) > self.capacity:
            self.maps.popitem(last=False)
        return out

    def distance(self, a: Cell, b: Cell) -> int:
        """Shortest-path length from ``a`` to ``b`` (-1: unreachable)."""
        return int(self.distances(b)[self.grid.index(a)])


class GoalDistanceView:
    """The per-agent view ``nar.features.GoalDistances`` gives (``goals``, ``at``, ``maps``, ``padded``) over
    goals that change while the fleet runs: ``set_goals`` swaps in the cached map of each new goal."""

    def __init__(self, cache: DistanceCache, goals: list[Cell]):
        self.cache, self.grid = cache, cache.grid
        self.goals: list[Cell] = []
        self._flat: list[np.ndarray] = []
        self._stack: np.ndarray | None = None
        self._padded: dict[int, np.ndarray] = {}
        self.set_goals(goals)

    def set_goals(self, goals) -> list[int]:
        """Point each agent at its goal's map; returns the agents whose goal changed."""
        goals = [tuple(map(int, g)) for g in goals]
        changed = [i for i, g in enumerate(goals) if i >= len(self.goals) or self.goals[i] != g]
        if len(goals) != len(self.goals):
            self._flat = [self.cache.distances(g) for g in goals]
            changed = list(range(len(goals)))
        else:
            for i in changed:
                self._flat[i] = self.cache.distances(goals[i])
        self.goals = goals
        if changed:
            self._stack, self._padded = None, {}
        return changed

    def __getstate__(self) -> dict:
        return {"cache": self.cache, "grid": self.grid, "goals": self.goals}

    def __setstate__(self, state: dict) -> None:
        self.cache, self.grid, self.goals = state["cache"], state["grid"], []
        self._stack, self._padded, self._flat = None, {}, []
        self.set_goals(state["goals"])

    def at(self, agent: int, cell: Cell) -> int:
        return int(self._flat[agent][cell[1] * self.grid.width + cell[0]])

    @property
    def maps(self) -> np.ndarray:
        if self._stack is None:
            h, w = self.grid.height, self.grid.width
            self._stack = np.stack([f.reshape(h, w) for f in self._flat]) if self._flat else \
                np.zeros((0, h, w), np.int32)
        return self._stack

    def padded(self, r: int) -> np.ndarray:
        if r not in self._padded:
            n, h, w = self.maps.shape
            out = np.full((n, h + 2 * r, w + 2 * r), -1, dtype=np.int32)
            out[:, r:r + h, r:r + w] = self.maps
            self._padded[r] = out
        return self._padded[r]
