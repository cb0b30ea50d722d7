"""Large neighbourhood search over a MAPF plan (MAPF-LNS, Li et al. IJCAI 2021): lower the sum of costs.

Take a valid plan, pick a few agents (a neighbourhood), drop their paths, replan them one after the other with
space-time A* around everyone else's paths (prioritised planning, in a random order), and keep the new paths
only if their sum of costs is lower. Each round is cheap and any valid plan stays valid, so it is an anytime
refinement for the plans of a complete search such as LaCAM* (LaCAM3 refines the same way).

Paths are lists of cell ids (``GridMap.index``), each ending where the agent then rests on its goal for good
(``plan.check_plan``'s convention). Neighbourhoods: random agents, or one agent far behind its shortest path
with the agents that share cells with that path (agent-based, as in the paper), chosen alternately; a round
whose replanning fails halves the neighbourhood (down to 4 robots).
"""

from __future__ import annotations

import heapq
import random
import time
from dataclasses import dataclass, field
from typing import Optional, Sequence

from .grid import GridMap


@dataclass
class LNSStats:
    rounds: int = 0
    improved: int = 0
    failed: int = 0             # rounds whose replanning found no path within the horizon
    soc_before: int = 0
    soc_after: int = 0
    history: list = field(default_factory=list)   # (seconds since start, sum of costs) at each improvement


class _Reservations:
    """Where every planned agent is at each time step: vertex and move tables, and goal rests."""

    def __init__(self, n_cells: int):
        self.N = n_cells
        self.at: dict[int, int] = {}             # t * N + v -> agent
        self.moves: dict[tuple[int, int, int], int] = {}   # (t, u, v): agent moving u -> v arriving at t
        self.rest: dict[int, tuple[int, int]] = {}   # goal cell -> (time from which the agent rests, agent)

    def add(self, agent: int, path: Sequence[int]) -> None:
        N = self.N
        for t, v in enumerate(path):
            self.at[t * N + v] = agent
            if t and path[t - 1] != v:
                self.moves[(t, path[t - 1], v)] = agent
        self.rest[path[-1]] = (len(path) - 1, agent)

    def remove(self, agent: int, path: Sequence[int]) -> None:
        N = self.N
        for t, v in enumerate(path):
            if self.at.get(t * N + v) == agent:
                del self.at[t * N + v]
            if t and path[t - 1] != v and self.moves.get((t, path[t - 1], v)) == agent:
                del self.moves[(t, path[t - 1], v)]
        if self.rest.get(path[-1], (0, -1))[1] == agent:
            del self.rest[path[-1]]

    def free(self, u: int, v: int, t: int) -> bool:
        """Whether an agent may move u -> v arriving at t (v empty at t, no swap, v not someone's rest)."""
        if t * self.N + v in self.at:
            return False
        r = self.rest.get(v)
        if r is not None and r[0] <= t:
            return False
        return u == v or (t, v, u) not in self.moves

    def last_visit(self, v: int, horizon: int) -> int:
        """The last time step at which another agent stands on v (-1 if none up to the horizon)."""
        N = self.N
        for t in range(horizon, -1, -1):
            if t * N + v in self.at:
                return t
        return -1


def space_time_astar(adj: Sequence[Sequence[int]], dist: Sequence[int], start: int, goal: int,
                     res: _Reservations, horizon: int, budget: int = 200_000,
                     deadline: float = float("inf")) -> Optional[list[int]]:
    """Shortest path from start (t = 0) to resting on goal for good, around ``res``; None past the horizon,
    the expansion budget or the deadline (time.perf_counter(), checked every 1,024 expansions)."""
    if not res.free(start, start, 0):
        return None
    after = res.last_visit(goal, horizon) + 1     # rest on goal only once nobody else comes there any more
    N = res.N
    # Ties on f go to the deeper node (nearer the goal): entries are (f, -t, v).
    open_ = [(dist[start], 0, start)]
    parent: dict[int, int] = {start: -1}          # t * N + v -> previous key
    expanded = 0
    while open_:
        f, neg_t, v = heapq.heappop(open_)
        t = -neg_t
        if v == goal and t >= after:
            path, key = [], t * N + v
            while key != -1:
                path.append(key % N)
                key = parent[key]
            return path[::-1]
        expanded += 1
        if expanded > budget or ((expanded & 1023) == 0 and time.perf_counter() > deadline):
            return None
        if t >= horizon:
            continue
        key = t * N + v
        for u in (v, *adj[v]):
            nkey = (t + 1) * N + u
            if nkey in parent or not res.free(v, u, t + 1):
                continue
            parent[nkey] = key
            heapq.heappush(open_, (t + 1 + dist[u], -(t + 1), u))
    return None


def refine(grid: GridMap, goals: Sequence[int], dists: Sequence[Sequence[int]], paths: list[list[int]],
           deadline: float, rng: random.Random, neighbourhood: int = 8, max_rounds: int = 0
           ) -> tuple[list[list[int]], LNSStats]:
    """Rounds of LNS until ``deadline`` (time.perf_counter()) or ``max_rounds`` (0: no limit; a round count
    makes the outcome independent of the machine's speed); returns the best plan and what happened."""
    n = len(paths)
    paths = [list(p) for p in paths]
    adj = grid.adjacency()
    res = _Reservations(grid.width * grid.height)
    for i, p in enumerate(paths):
        res.add(i, p)
    soc = sum(len(p) - 1 for p in paths)
    stats = LNSStats(soc_before=soc, soc_after=soc)
    t0 = time.perf_counter()
    k = min(neighbourhood, n)
    bound = sum(dists[i][p[0]] for i, p in enumerate(paths))   # no plan costs less: stop there
    while (time.perf_counter() < deadline and n > 1 and soc > bound
           and not (max_rounds and stats.rounds >= max_rounds)):
        stats.rounds += 1
        group = _agent_based(paths, goals, dists, res, adj, k, rng) if stats.rounds % 2 else rng.sample(range(n), k)
        old = {i: paths[i] for i in group}
        for i in group:
            res.remove(i, paths[i])
        horizon = max(len(p) for p in paths) + 2 * grid.width + 2 * grid.height
        order = list(group)
        rng.shuffle(order)
        new: dict[int, list[int]] = {}
        for i in order:
            p = space_time_astar(adj, dists[i], paths[i][0], goals[i], res, horizon, deadline=deadline)
            if p is None:
                break
            new[i] = p
            res.add(i, p)
        if len(new) == len(group) and sum(len(p) for p in new.values()) < sum(len(p) for p in old.values()):
            for i, p in new.items():
                paths[i] = p
            soc = sum(len(p) - 1 for p in paths)
            stats.improved += 1
            stats.history.append((round(time.perf_counter() - t0, 3), soc))
            continue
        if len(new) < len(group):
            stats.failed += 1
            # Prioritised planning fails more often the more robots it replans at once (mazes: dead ends);
            # halve the neighbourhood after a failure instead of failing at that size all budget long.
            k = max(min(4, n), k // 2)
        for i, p in new.items():
            res.remove(i, p)
        for i in group:
            res.add(i, old[i])
    stats.soc_after = soc
    return paths, stats


def _agent_based(paths, goals, dists, res: _Reservations, adj, k: int, rng: random.Random) -> list[int]:
    """The agent with the most delay over its shortest path (ties at random) and the agents standing on a
    shortest path of it, at the times it would pass there, then random agents up to k."""
    n = len(paths)
    delays = [len(p) - 1 - dists[i][p[0]] for i, p in enumerate(paths)]
    top = max(delays)
    if top <= 0:
        return rng.sample(range(n), k)
    worst = rng.choice([i for i in range(n) if delays[i] == top])
    group, seen = [worst], {worst}
    d, N = dists[worst], res.N
    v, t = paths[worst][0], 0
    while len(group) < k:
        for dt in (0, 1):
            a = res.at.get((t + dt) * N + v)
            if a is not None and a not in seen:
                seen.add(a)
                group.append(a)
        if d[v] == 0:
            r = res.rest.get(v)           # someone resting on its goal across the path's end
            if r is not None and r[1] not in seen and len(group) < k:
                seen.add(r[1])
                group.append(r[1])
            break
        v = rng.choice([u for u in adj[v] if d[u] == d[v] - 1])
        t += 1
    group = group[:k]
    rest = [a for a in range(n) if a not in seen]
    group += rng.sample(rest, max(0, min(k - len(group), len(rest))))
    return group
