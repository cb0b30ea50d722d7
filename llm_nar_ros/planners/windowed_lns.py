"""Windowed PIBT + LNS for lifelong MAPF (WPPL-style: Jiang et al., winner of the League of Robot Runners 2023).

Every step, plan a window of ``window`` steps for the whole fleet, then execute its first step:

1. A feasible start: the previous step's windowed plan shifted by one (its last configuration held one step
   more: still collision-free), or a fresh PIBT rollout of ``window`` steps from the current cells to the
   current goals (priorities kept across steps and goal changes, as ``lifelong.PibtLifelong`` does),
   whichever costs less.
2. Large neighbourhood search (MAPF-LNS, as ``core.lns`` does for one-shot plans) until ``budget_s`` or
   ``max_iterations``: pick a few agents (around a delayed agent's shortest path, or the agents nearest a
   random one), drop their windowed paths, replan them one by one with space-time A* over the window around
   everyone else's (vertex and swap conflicts; following is allowed, as in the environment), and keep the new
   paths when the group's summed cost is lower.

Why: PIBT decides one step greedily, so robots meet head-on in corridors and shuffle; a windowed plan that
is repaired by LNS sees ``window`` steps ahead. The cost of a path is its arrival time at the goal within
the window, else ``window`` plus the true distance from its last cell (what is left after the window), so
the objective is a lower bound on each robot's time to its current errand. A robot's next errand is not
known, so after arriving it is free (cost 0) and only has to keep out of the others' way.

Paths are lists of cell ids (``GridMap.index``), ``window + 1`` long (t = 0 is the current cell). The answer
always passes ``core.env.resolve_joint_action`` unchanged (``stats()["reverted"]`` counts any that did not).
Deterministic for a seed when ``budget_s`` is None (then ``max_iterations`` alone bounds the search).
"""

from __future__ import annotations

import heapq
import random
import time
from typing import Optional, Sequence

import numpy as np

from ..core.distance_cache import DistanceCache
from ..core.env import resolve_joint_action
from ..core.errors import ConfigError
from ..core.grid import Cell, GridMap, action_between


class PibtLnsLifelong:
    name = "pibt_lns"

    def __init__(self, window: int = 10, budget_s: Optional[float] = 0.15, max_iterations: int = 0,
                 neighbourhood: int = 8, seed: int = 0, astar_budget: int = 4000):
        if window < 1:
            raise ConfigError(f"window must be >= 1, got {window}")
        if neighbourhood < 1:
            raise ConfigError(f"neighbourhood must be >= 1, got {neighbourhood}")
        if budget_s is None and max_iterations <= 0:
            raise ConfigError("budget_s None needs max_iterations > 0 (else the search never ends)")
        self.window, self.budget_s, self.max_iterations = window, budget_s, max_iterations
        self.neighbourhood, self.seed, self.astar_budget = neighbourhood, seed, astar_budget

    # -- set-up ------------------------------------------------------------------------------------
    def reset(self, grid: GridMap, starts: Sequence[Cell]) -> None:
        self.grid = grid
        self.adj = grid.adjacency()
        self.N = grid.width * grid.height
        self.cache = DistanceCache(grid)
        self._lists: dict[int, list[int]] = {}      # goal id -> distances as a list (A* reads it per node)
        n = len(starts)
        self.priority = [0.4 * (n - i) / (n + 1) for i in range(n)]   # PIBT's tie-break fractions
        self.rng = random.Random(self.seed)
        self.plan: Optional[list[list[int]]] = None
        self.iterations = self.improved = self.failed = self.reverted = self.warm_used = 0
        self.steps = 0

    def _dist(self, goal: int) -> list[int]:
        d = self._lists.get(goal)
        if d is None:
            if len(self._lists) > 4096:
                self._lists.clear()
            a = self.cache.distances(self.grid.cell(goal))
            d = np.where(a < 0, self.N, a).tolist()    # unreachable: farther than anything reachable
            self._lists[goal] = d
        return d

    # -- costs -------------------------------------------------------------------------------------
    def _cost(self, path: list[int], goal: int, d: list[int]) -> int:
        for t, v in enumerate(path):
            if v == goal:
                return t
        return self.window + d[path[-1]]

    # -- PIBT rollout ------------------------------------------------------------------------------
    def _pibt_step(self, pos: list[int], goals: list[int], dists: list[list[int]], prio: list[float]
                   ) -> list[int]:
        """One PIBT step (Okumura et al.) from cells ``pos``; candidates by distance, moves before waiting on
        a tie, then action order (up, down, left, right)."""
        n, adj = len(pos), self.adj
        occupant = {v: i for i, v in enumerate(pos)}
        reserved: dict[int, int] = {}
        nxt = [-1] * n

        def push(i: int) -> bool:
            v, d = pos[i], dists[i]
            cands = sorted((*adj[v], v), key=lambda c: 2 * d[c] + (c == v))
            for c in cands:
                if c in reserved:
                    continue
                k = occupant.get(c)
                if k is not None and nxt[k] == v:        # k moves into my cell: a swap
                    continue
                reserved[c], nxt[i] = i, c
                if k is not None and k != i and nxt[k] == -1 and not push(k):
                    continue
                return True
            reserved[v], nxt[i] = i, v
            return False

        for i in sorted(range(n), key=lambda i: -prio[i]):
            if nxt[i] == -1:
                push(i)
        return nxt

    def _rollout(self, pos: list[int], goals: list[int], dists: list[list[int]]) -> list[list[int]]:
        prio = list(self.priority)
        paths = [[v] for v in pos]
        for _ in range(self.window):
            pos = self._pibt_step(pos, goals, dists, prio)
            for i, v in enumerate(pos):
                paths[i].append(v)
                prio[i] = prio[i] - int(prio[i]) if v == goals[i] else prio[i] + 1.0
        return paths

    # -- space-time A* over the window -------------------------------------------------------------
    def _astar(self, start: int, goal: int, d: list[int], occ: list[list[int]]) -> Optional[list[int]]:
        """Cheapest window path (cost as ``_cost``) around the agents in ``occ`` (occ[t][v]: agent or -1);
        None if the window start is taken or the expansion budget runs out."""
        W, adj = self.window, self.adj
        reached0 = start == goal
        f0 = 0 if reached0 else d[start]
        # entries: (f, -t, tie, v, reached, t); states keyed (t, v, reached)
        open_ = [(f0, 0, 0, start, reached0, 0)]
        parent: dict[tuple[int, int, bool], Optional[tuple[int, int, bool]]] = {(0, start, reached0): None}
        closed: set = set()
        tie = expanded = 0
        while open_:
            f, _, _, v, r, t = heapq.heappop(open_)
            key = (t, v, r)
            if key in closed:
                continue
            closed.add(key)
            if t == W:
                path = []
                while key is not None:
                    path.append(key[1])
                    key = parent[key]
                return path[::-1]
            expanded += 1
            if expanded > self.astar_budget:
                return None
            here, there = occ[t], occ[t + 1]
            for u in (*adj[v], v):
                if there[u] != -1:
                    continue
                if u != v:
                    k = here[u]
                    if k != -1 and there[v] == k:        # k comes u -> v while I go v -> u
                        continue
                nr = r or u == goal
                nkey = (t + 1, u, nr)
                if nkey in parent:
                    continue
                parent[nkey] = key
                nf = f if r else (t + 1 if nr else t + 1 + d[u])
                tie += 1
                heapq.heappush(open_, (nf, -(t + 1), tie, u, nr, t + 1))
        return None

    # -- neighbourhoods ----------------------------------------------------------------------------
    def _group(self, paths, goals, dists, costs, occ) -> list[int]:
        n, k, rng = len(paths), min(self.neighbourhood, len(paths)), self.rng
        delayed = [i for i in range(n) if costs[i] > dists[i][paths[i][0]]]
        if delayed and self.iterations % 2:
            # agent-based: a delayed agent and whoever stands on a shortest path of it, when it would pass
            a = rng.choice(delayed)
            group, seen = [a], {a}
            d, v = dists[a], paths[a][0]
            for t in range(self.window + 1):
                for dt in (0, 1):
                    if t + dt <= self.window:
                        b = occ[t + dt][v]
                        if b != -1 and b not in seen:
                            seen.add(b)
                            group.append(b)
                if d[v] == 0:
                    break
                v = rng.choice([u for u in self.adj[v] if d[u] == d[v] - 1] or [v])
            group = group[:k]
            if len(group) > 1:
                return group
        # map-based: the agents nearest a random agent's cell (delayed ones first when there are any)
        a = rng.choice(delayed) if delayed else rng.randrange(n)
        W = self.grid.width
        ax, ay = paths[a][0] % W, paths[a][0] // W
        near = sorted(range(n), key=lambda i: (abs(paths[i][0] % W - ax) + abs(paths[i][0] // W - ay), i))
        return near[:k]

    # -- one step ----------------------------------------------------------------------------------
    def act(self, positions: Sequence[Cell], goals: Sequence[Optional[Cell]], step: int) -> list[int]:
        t_start = time.perf_counter()
        cells = [tuple(map(int, p)) for p in positions]
        pos = [self.grid.index(c) for c in cells]
        gl = [p if g is None else self.grid.index(tuple(map(int, g))) for p, g in zip(pos, goals)]
        dists = [self._dist(g) for g in gl]
        n, W = len(pos), self.window
        for i in range(n):                      # PIBT's priorities: grow while away, drop back on a goal
            self.priority[i] = self.priority[i] - int(self.priority[i]) if pos[i] == gl[i] else self.priority[i] + 1
        paths = self._rollout(pos, gl, dists)
        costs = [self._cost(p, gl[i], dists[i]) for i, p in enumerate(paths)]
        if self.plan is not None and [p[1] for p in self.plan] == pos:
            warm = [p[1:] + [p[-1]] for p in self.plan]
            warm_costs = [self._cost(p, gl[i], dists[i]) for i, p in enumerate(warm)]
            if sum(warm_costs) < sum(costs):
                paths, costs = warm, warm_costs
                self.warm_used += 1
        occ = [[-1] * self.N for _ in range(W + 1)]
        for i, p in enumerate(paths):
            for t, v in enumerate(p):
                occ[t][v] = i
        deadline = None if self.budget_s is None else t_start + self.budget_s
        it = 0
        while n > 1 and not (self.max_iterations and it >= self.max_iterations):
            if deadline is not None and time.perf_counter() > deadline:
                break
            it += 1
            self.iterations += 1
            group = self._group(paths, gl, dists, costs, occ)
            old = {i: paths[i] for i in group}
            for i in group:
                for t, v in enumerate(paths[i]):
                    occ[t][v] = -1
            order = list(group)
            self.rng.shuffle(order)
            new: dict[int, list[int]] = {}
            for i in order:
                p = self._astar(pos[i], gl[i], dists[i], occ)
                if p is None:
                    break
                new[i] = p
                for t, v in enumerate(p):
                    occ[t][v] = i
            new_costs = {i: self._cost(p, gl[i], dists[i]) for i, p in new.items()}
            if len(new) == len(group) and sum(new_costs.values()) < sum(costs[i] for i in group):
                for i, p in new.items():
                    paths[i], costs[i] = p, new_costs[i]
                self.improved += 1
                continue
            if len(new) < len(group):
                self.failed += 1
            for p in new.values():
                for t, v in enumerate(p):
                    occ[t][v] = -1
            for i, p in old.items():
                for t, v in enumerate(p):
                    occ[t][v] = i
        self.plan = paths
        self.steps += 1
        actions = [action_between(c, self.grid.cell(p[1])) for c, p in zip(cells, paths)]
        _, executed, invalid, reverted = resolve_joint_action(self.grid, cells, actions)
        if invalid or reverted:                 # should not happen: the plan is collision-free
            self.reverted += len(set(invalid) | set(reverted))
            self.plan = None
        return executed

    def stats(self) -> dict:
        return {"distance_maps": self.cache.computed, "lns_iterations": self.iterations,
                "lns_improved": self.improved, "lns_failed": self.failed, "warm_starts": self.warm_used,
                "reverted": self.reverted, "steps": self.steps}
