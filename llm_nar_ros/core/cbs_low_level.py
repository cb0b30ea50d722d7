"""CBS's low level (``cbs.py`` has the high-level search): one agent's constraints as a reservation table,
the space-time A* that plans the agent under them, and the MDD of all its optimal paths.

A constraint item is a tuple: ``("v", cell, t)`` keep off cell at step t, ``("e", u, v, t)`` do not move u -> v
arriving at t, ``("pos", cell, t)`` be on cell at t, ``("range", cell, t)`` keep off cell from t on,
``("finish_after", t)`` park on the goal only after t, ``("arrive_by", t)`` be parked by t. Cells are
flat indices ``y * width + x``.
"""

from __future__ import annotations

import heapq
import itertools
from typing import Optional, Sequence


class Constraints:
    """One agent's constraints as a reservation table keyed by integer space-time ids."""

    __slots__ = ("vertex", "edge", "ranges", "goal_min", "max_arrival", "horizon", "forced", "landmarks")

    def __init__(self, n_cells: int, goal: int, items: Sequence[tuple]):
        self.vertex: set[int] = set()      # t * N + v
        self.edge: set[int] = set()        # (t * N + u) * N + v : move u -> v arriving at t
        self.ranges: dict[int, int] = {}   # v -> first step from which v is forbidden for ever
        self.goal_min = 0                  # the agent may only finish (park) at a step >= goal_min
        self.max_arrival: Optional[int] = None
        self.forced: dict[int, int] = {}   # t -> the cell the agent must occupy at step t (positive)
        horizon = 0
        N = n_cells
        for item in items:
            kind = item[0]
            if kind == "v":
                _, v, t = item
                self.vertex.add(t * N + v)
                if v == goal:
                    self.goal_min = max(self.goal_min, t + 1)
                horizon = max(horizon, t)
            elif kind == "e":
                _, u, v, t = item
                self.edge.add((t * N + u) * N + v)
                horizon = max(horizon, t)
            elif kind == "range":
                _, v, t = item
                self.ranges[v] = min(self.ranges.get(v, t), t)
                horizon = max(horizon, t)
            elif kind == "pos":
                _, v, t = item
                self.forced[t] = v
                if v != goal:
                    self.goal_min = max(self.goal_min, t + 1)
                horizon = max(horizon, t)
            elif kind == "finish_after":
                _, t = item
                self.goal_min = max(self.goal_min, t + 1)
                horizon = max(horizon, t)
            elif kind == "arrive_by":
                _, t = item
                self.max_arrival = t if self.max_arrival is None else min(self.max_arrival, t)
            else:  # pragma: no cover - internal
                raise ValueError(f"unknown constraint {item!r}")
        self.horizon = horizon
        self.landmarks = sorted(self.forced.items())  # [(t, v)], for reachability pruning

    def allows(self, N: int, u: int, v: int, t: int) -> bool:
        """May the agent move u -> v (u == v: wait) and be at v at step t?"""
        if t * N + v in self.vertex or (t * N + u) * N + v in self.edge:
            return False
        f = self.forced.get(t)
        if f is not None and f != v:
            return False
        start = self.ranges.get(v)
        return start is None or t < start


class LowLevel:
    """The single-agent searches of ``CBS``, a mixin: they read the solver's grid tables (``N``, ``succ``,
    ``starts``, ``goals``, ``grid``, the distance cache ``_dist``) and count into ``low_level_calls`` and
    ``low_level_expansions``."""

    # -- distances ----------------------------------------------------------------------------------------
    def dist(self, goal: int) -> list[int]:
        """True distances to ``goal`` (a large number where unreachable), cached per goal."""
        d = self._dist.get(goal)
        if d is None:
            big = 10 * self.N
            d = [x if x >= 0 else big for x in self.grid.distance_list(self.grid.cell(goal))]
            self._dist[goal] = d
        return d

    # -- low level --------------------------------------------------------------------------------------
    def _build_cat(self, paths: Sequence[Optional[list[int]]], skip: int):
        """Conflict-avoidance table of every path but ``skip``: vertex counts, parked agents, moves."""
        N = self.N
        vert: dict[int, int] = {}
        parked: dict[int, int] = {}
        moves: set[int] = set()
        horizon = 0
        for j, p in enumerate(paths):
            if j == skip or p is None:
                continue
            last = len(p) - 1
            horizon = max(horizon, last)
            for t in range(last):
                k = t * N + p[t]
                vert[k] = vert.get(k, 0) + 1
                if t:
                    moves.add((t * N + p[t - 1]) * N + p[t])
            if last:
                moves.add((last * N + p[last - 1]) * N + p[last])
            parked[p[last]] = last
        return vert, parked, moves, horizon

    def _low_level(self, agent: int, cons: Constraints, cat, own: Optional[list[int]] = None
                   ) -> Optional[list[int]]:
        """Shortest path (then fewest CAT conflicts) for ``agent`` under ``cons``; None if there is none.

        Lexicographic A* on (arrival step, conflicts with the other agents' paths). ``cat`` may include
        the agent's own previous path ``own``, whose entries are then not counted.
        """
        self.low_level_calls += 1
        N = self.N
        start, goal = self.starts[agent], self.goals[agent]
        h = self.dist(goal)
        if h[start] >= 10 * N:
            return None
        succ = self.succ
        vcons, econs, ranges = cons.vertex, cons.edge, cons.ranges
        goal_min, max_arrival = cons.goal_min, cons.max_arrival
        forced, landmarks = cons.forced, cons.landmarks
        if forced.get(0, start) != start:
            return None
        if cat is not None:
            cat_v, cat_parked, cat_moves, cat_h = cat
        else:
            cat_v, cat_parked, cat_moves, cat_h = {}, {}, set(), 0
        use_cat = bool(cat_v or cat_parked)
        own_v: set[int] = set()
        own_moves: set[int] = set()
        if own is not None and use_cat:
            own_v = {t * N + own[t] for t in range(len(own) - 1)}
            own_moves = {(t * N + own[t - 1]) * N + own[t] for t in range(1, len(own))}
        # Beyond ``cap`` nothing depends on time any more: states (v, t >= cap) collapse onto (v, cap).
        cap = max(cons.horizon, cat_h, goal_min) + 1
        if max_arrival is not None and h[start] > max_arrival:
            return None
        counter = itertools.count()
        # Entries: (f, conflicts, -g, tie, state key, g, parent key)
        open_: list = [(h[start], 0, 0, next(counter), start, 0, -1)]
        closed: dict[int, int] = {}  # state key -> parent key
        expansions = 0
        push, pop = heapq.heappush, heapq.heappop
        while open_:
            f, c, neg_g, _, key, g, parent = pop(open_)
            if key in closed:
                continue
            closed[key] = parent
            expansions += 1
            v = key % N
            if v == goal and g >= goal_min and (max_arrival is None or g <= max_arrival):
                return self._extract(key, closed, expansions)
            nt = g + 1
            tk = nt if nt < cap else cap
            base = tk * N
            for w in succ[v]:
                nkey = base + w
                if nkey in closed:
                    continue
                if nt * N + w in vcons or (nt * N + v) * N + w in econs:
                    continue
                r = ranges.get(w)
                if r is not None and nt >= r:
                    continue
                if forced:
                    fv = forced.get(nt)
                    if fv is not None and fv != w:
                        continue
                    if not self._reaches_landmarks(w, nt, landmarks):
                        continue
                hw = h[w]
                if max_arrival is not None and nt + hw > max_arrival:
                    continue
                nc = c
                if use_cat:
                    k = nt * N + w
                    nc += cat_v.get(k, 0)
                    if k in own_v:
                        nc -= 1
                    if w != goal:  # nobody else parks on this agent's goal: that entry is its own
                        pt = cat_parked.get(w)
                        if pt is not None and nt >= pt:
                            nc += 1
                    if w != v:
                        mk = (k * N) + v
                        if mk in cat_moves and mk not in own_moves:
                            nc += 1
                push(open_, (nt + hw, nc, -nt, next(counter), nkey, nt, key))
        self.low_level_expansions += expansions
        return None

    def _reaches_landmarks(self, w: int, t: int, landmarks: list[tuple[int, int]]) -> bool:
        """Can an agent at cell w at step t still be on every later forced cell in time?"""
        for T, L in landmarks:
            if T >= t:
                return self.dist(L)[w] <= T - t
        return True

    def _extract(self, key: int, closed: dict[int, int], expansions: int) -> list[int]:
        self.low_level_expansions += expansions
        N = self.N
        path = []
        k = key
        while k >= 0:
            path.append(k % N)
            k = closed[k]
        path.reverse()
        return path

    # -- MDDs -------------------------------------------------------------------------------------------
    def _mdd(self, agent: int, cost: int, cons: Constraints) -> list[frozenset]:
        """Levels 0..cost of the multi-valued decision diagram of all optimal paths under ``cons``."""
        N = self.N
        h = self.dist(self.goals[agent])
        succ = self.succ
        vcons, econs, forced, ranges = cons.vertex, cons.edge, cons.forced, cons.ranges
        level = {self.starts[agent]}
        layers: list[dict[int, list[int]]] = []  # per step: cell -> allowed successors one step later
        for t in range(cost):
            nt = t + 1
            left = cost - nt
            fv = forced.get(nt)
            base = nt * N
            children: dict[int, list[int]] = {}
            nxt = set()
            for u in level:
                ok = []
                for w in succ[u]:
                    if h[w] > left or base + w in vcons or (base + u) * N + w in econs:
                        continue
                    if fv is not None and w != fv:
                        continue
                    r = ranges.get(w)
                    if r is not None and nt >= r:
                        continue
                    ok.append(w)
                children[u] = ok
                nxt.update(ok)
            layers.append(children)
            level = nxt
        kept = [frozenset()] * (cost + 1)
        kept[cost] = frozenset(level & {self.goals[agent]})
        for t in range(cost - 1, -1, -1):
            below = kept[t + 1]
            kept[t] = frozenset(u for u, ok in layers[t].items() if not below.isdisjoint(ok))
        return kept

    # -- constraint semantics ---------------------------------------------------------------------------
    @staticmethod
    def _path_allows(path: list[int], goal: int, item: tuple) -> bool:
        """Does a path (parked on its goal after its end) satisfy one constraint item?"""
        last = len(path) - 1
        kind = item[0]
        if kind == "v":
            _, v, t = item
            return (path[t] if t <= last else goal) != v
        if kind == "e":
            _, u, v, t = item
            return not (1 <= t <= last and path[t - 1] == u and path[t] == v)
        if kind == "pos":
            _, v, t = item
            return (path[t] if t <= last else goal) == v
        if kind == "range":
            _, v, t = item
            return goal != v and v not in path[t:]
        if kind == "arrive_by":
            return last <= item[1]
        if kind == "finish_after":
            return last > item[1]
        raise ValueError(f"unknown constraint {item!r}")  # pragma: no cover - internal


def mdd_untouched(mdd: list[frozenset], item: tuple) -> bool:
    """True when a new constraint item removes no node or edge of an MDD (so the MDD stays valid)."""
    kind = item[0]
    if kind == "v":
        _, v, t = item
        return t >= len(mdd) or v not in mdd[t]
    if kind == "e":
        _, u, v, t = item
        return t >= len(mdd) or u not in mdd[t - 1] or v not in mdd[t]
    return False
