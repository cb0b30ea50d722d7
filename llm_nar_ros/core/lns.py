"""Large neighbourhood search over a MAPF plan (MAPF-LNS2, Li et al. AAAI 2022): lower the sum of costs.

Take a valid plan, pick a few agents (a neighbourhood), drop their paths, replan them one after the other
around everyone else's paths (prioritised planning, in a random order), and keep the new paths only if their
sum of costs is lower. Each agent is replanned by SIPP (``safe_interval_astar``: A* over a cell's free time
intervals, so waiting costs no expansions; LaCAM3's refiner does the same), or by space-time A*
(``space_time_astar``, ``replanner="astar"``: the same costs, many more expansions on a crowded plan). Any
valid plan stays valid, so it is an anytime refinement for the plans of a complete search such as LaCAM*
(LaCAM3 refines the same way).

Three neighbourhoods, chosen adaptively (ALNS: each one's weight follows the cost it recently saved per agent):
``random`` agents; ``agent``-based (the agent furthest behind its shortest path, not picked lately, and the
agents standing on a shortest path of it); ``map``-based (the agents through an intersection and the cells
around it). The search is bounded by the cost to beat: an agent's search drops every node whose cost, plus the
shortest paths of the agents still to replan, cannot improve on the old paths, so a round that cannot pay
fails in a few expansions instead of exhausting its budget.

Paths are lists of cell ids (``GridMap.index``), each ending where the agent then rests on its goal for good
(``plan.check_plan``'s convention). ``refine`` runs the compiled core (``_lns_native``, C++ through pybind11,
built by setup.py) when it is built, else this module's Python; both draw from the same SplitMix64 stream and
break every tie the same way, so for a round count they return the same plan (test/core/test_lns.py).
"""

from __future__ import annotations

import bisect
import heapq
import time
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from .grid import GridMap

from .native import NATIVE as _lns_native   # None when not built: the Python below plans the same, more slowly
from .native import wanted

NEIGHBOURHOODS = ("random", "agent", "map")
REACTION = 0.01          # ALNS: how fast a neighbourhood's weight follows its recent savings (MAPF-LNS2's 0.01)
MIN_WEIGHT = 1e-6        # a weight never reaches 0, so every enabled neighbourhood stays possible
EXPANSION_BUDGET = 200_000
FOREVER = 1 << 40        # the end of a safe interval that never closes (_lns_search.hpp: kForever)
REPLANNERS = ("sipp", "astar")
_MASK = (1 << 64) - 1


@dataclass
class LNSStats:
    rounds: int = 0
    improved: int = 0
    failed: int = 0             # rounds where some agent had no path within the bound, horizon or budget
    soc_before: int = 0
    soc_after: int = 0
    native: bool = False        # whether the compiled core ran
    history: list = field(default_factory=list)   # (seconds since start, sum of costs) at each improvement
    chosen: dict = field(default_factory=dict)    # neighbourhood -> rounds it was chosen
    gains: dict = field(default_factory=dict)     # neighbourhood -> rounds it improved the plan


class SplitMix64:
    """The random stream both cores share (Steele et al. 2014): ``below(n)`` is ``next() % n``."""

    def __init__(self, seed: int):
        self.state = seed & _MASK

    def next(self) -> int:
        self.state = (self.state + 0x9E3779B97F4A7C15) & _MASK
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
        return z ^ (z >> 31)

    def below(self, n: int) -> int:
        return self.next() % n

    def uniform(self) -> float:
        return (self.next() >> 11) * (1.0 / 9007199254740992.0)


class _Reservations:
    """Where every planned agent is at each time step (``t * N + v -> agent``), who rests on which goal, and per
    cell the sorted times someone stands there, from which its safe intervals follow (cached until they change)."""

    def __init__(self, n_cells: int):
        self.N = n_cells
        self.at: dict[int, int] = {}
        self.rest: dict[int, tuple[int, int]] = {}   # goal cell -> (time from which the agent rests, agent)
        self.occupied: dict[int, list[int]] = {}     # cell -> sorted times someone stands there
        self._intervals: dict[int, list[tuple[int, int]]] = {}   # cell -> its safe intervals, while valid

    def add(self, agent: int, path: Sequence[int]) -> None:
        N = self.N
        for t, v in enumerate(path):
            self.at[t * N + v] = agent
            bisect.insort(self.occupied.setdefault(v, []), t)
            self._intervals.pop(v, None)
        self.rest[path[-1]] = (len(path) - 1, agent)
        self._intervals.pop(path[-1], None)

    def remove(self, agent: int, path: Sequence[int]) -> None:
        N = self.N
        for t, v in enumerate(path):
            if self.at.get(t * N + v) == agent:
                del self.at[t * N + v]
                times = self.occupied[v]
                del times[bisect.bisect_left(times, t)]
                self._intervals.pop(v, None)
        if self.rest.get(path[-1], (0, -1))[1] == agent:
            del self.rest[path[-1]]
        self._intervals.pop(path[-1], None)

    def intervals(self, v: int) -> list[tuple[int, int]]:
        """The maximal runs ``(first, last)`` of time steps in which v is free, in time order; the last ends at
        ``FOREVER`` unless someone rests on v (then v is never free from that agent's rest on)."""
        out = self._intervals.get(v)
        if out is not None:
            return out
        r = self.rest.get(v)
        cap = r[0] - 1 if r is not None else FOREVER
        out, first = [], 0
        for t in self.occupied.get(v, ()):
            if t > first and first <= cap:
                out.append((first, min(t - 1, cap)))
            first = t + 1
        if first <= cap:
            out.append((first, cap))
        self._intervals[v] = out
        return out

    def free(self, u: int, v: int, t: int) -> bool:
        """Whether an agent may move u -> v arriving at t (v empty at t, no swap, v not someone's rest)."""
        N = self.N
        if t * N + v in self.at:
            return False
        r = self.rest.get(v)
        if r is not None and r[0] <= t:
            return False
        if u == v:
            return True
        a = self.at.get(t * N + u)      # someone arriving on u at t from v: a swap
        return a is None or self.at.get((t - 1) * N + v) != a

    def last_visit(self, v: int, horizon: int) -> int:
        """The last time step at which another agent stands on v (-1 if none up to the horizon)."""
        N = self.N
        for t in range(horizon, -1, -1):
            if t * N + v in self.at:
                return t
        return -1

    def agents_at(self, v: int, rows: int) -> list[int]:
        """The agents on v at some time step below ``rows``, by first visit, then the one resting there."""
        N, out = self.N, []
        for t in range(rows):
            a = self.at.get(t * N + v)
            if a is not None and a not in out:
                out.append(a)
        r = self.rest.get(v)
        if r is not None and r[1] not in out:
            out.append(r[1])
        return out


def space_time_astar(adj: Sequence[Sequence[int]], dist: Sequence[int], start: int, goal: int,
                     res: _Reservations, horizon: int, budget: int = EXPANSION_BUDGET,
                     deadline: float = float("inf"), bound: int = 1 << 60) -> Optional[list[int]]:
    """Shortest path from start (t = 0) to resting on goal for good, around ``res``, costing at most ``bound``;
    None past the bound, the horizon, the expansion budget or the deadline (time.perf_counter(), checked
    every 1,024 expansions)."""
    if not res.free(start, start, 0):
        return None
    after = res.last_visit(goal, horizon) + 1     # rest on goal only once nobody else comes there any more
    if max(after, dist[start]) > bound:
        return None
    horizon = min(horizon, bound)
    N = res.N
    # f = t + h with h = max(distance, time left until the goal is free for good); ties on f go to the deeper
    # node (nearer the goal), then to the lower cell id: entries are (f, -t, v), each (t, v) pushed once.
    open_ = [(max(dist[start], after), 0, start)]
    parent: dict[int, int] = {start: -1}          # t * N + v -> previous key
    expanded = 0
    while open_:
        _, neg_t, v = heapq.heappop(open_)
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
            f = max(t + 1 + dist[u], after)
            if f > bound:
                continue
            nkey = (t + 1) * N + u
            if nkey in parent or not res.free(v, u, t + 1):
                continue
            parent[nkey] = key
            heapq.heappush(open_, (f, -(t + 1), u))
    return None


def _interval_end(span: tuple[int, int]) -> int:
    return span[1]


def safe_interval_astar(adj: Sequence[Sequence[int]], dist: Sequence[int], start: int, goal: int,
                        res: _Reservations, horizon: int, budget: int = EXPANSION_BUDGET,
                        deadline: float = float("inf"), bound: int = 1 << 60) -> Optional[list[int]]:
    """``space_time_astar``'s path cost by SIPP (Phillips & Likhachev 2011): A* over (cell, safe interval) with the
    earliest arrival in each, so that waiting costs no expansions; the goal is reached in its last, open interval
    (which opens after the last visit, as ``after`` does). Ties: (f, distance, arrival, cell, interval)."""
    if not res.free(start, start, 0):
        return None
    after = res.last_visit(goal, horizon) + 1
    if max(after, dist[start]) > bound:
        return None
    horizon = min(horizon, bound)
    arrival: dict[tuple[int, int], int] = {(start, 0): 0}    # free at 0, so its first interval holds 0
    parent: dict[tuple[int, int], Optional[tuple[int, int]]] = {(start, 0): None}
    # Ordered by f = max(arrival + distance, after) as space_time_astar, ties to the node nearer the goal, then to
    # the earlier arrival: many nodes tie at ``after`` (a goal visited late), and this runs straight for the goal
    # where "deeper first" (space_time_astar's tie) would try the latest arrivals first. f depends on the arrival,
    # not on the node alone, so a node may be expanded before its earliest arrival is known: one reached earlier
    # later is opened again (A* with an admissible heuristic and re-opening: the first goal expanded is cheapest).
    open_ = [(max(dist[start], after), dist[start], 0, start, 0)]
    expanded = 0
    while open_:
        _, _, t, v, k = heapq.heappop(open_)
        if arrival[(v, k)] != t:
            continue                                  # a stale entry: reached earlier since
        last = res.intervals(v)[k][1]
        if v == goal and last == FOREVER:
            path = [v] * (t + 1)
            node = (v, k)
            while parent[node] is not None:
                p = parent[node]
                for s in range(arrival[p], arrival[node]):
                    path[s] = p[0]                    # waiting in p's interval
                node = p
            return path
        expanded += 1
        if expanded > budget or ((expanded & 1023) == 0 and time.perf_counter() > deadline):
            return None
        latest = FOREVER if last == FOREVER else last + 1     # the last arrival that leaves v in time
        for u in adj[v]:
            spans = res.intervals(u)
            # from the first interval still open at t + 1 (the earlier ones all close before it)
            for kk in range(bisect.bisect_left(spans, t + 1, key=_interval_end), len(spans)):
                first = spans[kk][0]
                when = max(t + 1, first)
                if when > latest or when > horizon:
                    break
                f = max(when + dist[u], after)
                if f > bound:
                    break                             # later intervals only arrive later
                if not res.free(v, u, when):
                    continue                          # a swap: only where v is taken at ``when``
                if when >= arrival.get((u, kk), FOREVER):
                    continue
                arrival[(u, kk)] = when
                parent[(u, kk)] = (v, k)
                heapq.heappush(open_, (f, dist[u], when, u, kk))
    return None


def _sample(rng: SplitMix64, pool: list[int], k: int) -> list[int]:
    """k of ``pool`` by a partial Fisher-Yates shuffle (``pool`` is reordered)."""
    k = min(k, len(pool))
    for j in range(k):
        r = j + rng.below(len(pool) - j)
        pool[j], pool[r] = pool[r], pool[j]
    return pool[:k]


def _fill(group: list[int], n: int, k: int, rng: SplitMix64) -> list[int]:
    """``group`` (cut to k) and random other agents up to k."""
    group = group[:k]
    taken = set(group)
    return group + _sample(rng, [a for a in range(n) if a not in taken], k - len(group))


def _agent_based(paths, dists, res: _Reservations, adj, k: int, rng: SplitMix64, tabu: set) -> list[int]:
    """The agent with the most delay over its shortest path (among those not picked lately; ties at random) and
    the agents standing on a shortest path of it, at the times it would pass there, then random agents."""
    n = len(paths)
    delays = [len(p) - 1 - dists[i][p[0]] for i, p in enumerate(paths)]
    late = [i for i in range(n) if delays[i] > 0 and i not in tabu]
    if not late:
        tabu.clear()
        late = [i for i in range(n) if delays[i] > 0]
        if not late:
            return _sample(rng, list(range(n)), k)
    top = max(delays[i] for i in late)
    ties = [i for i in late if delays[i] == top]
    worst = ties[rng.below(len(ties))]
    tabu.add(worst)
    group, d, N = [worst], dists[worst], res.N
    v, t = paths[worst][0], 0
    while len(group) < k:
        for dt in (0, 1):
            a = res.at.get((t + dt) * N + v)
            if a is not None and a not in group:
                group.append(a)
        if d[v] == 0:
            r = res.rest.get(v)           # someone resting on its goal across the path's end
            if r is not None and r[1] not in group:
                group.append(r[1])
            break
        down = [u for u in adj[v] if d[u] == d[v] - 1]
        v = down[rng.below(len(down))]
        t += 1
    return _fill(group, n, k, rng)


def _map_based(n: int, res: _Reservations, adj, crossings: list[int], rows: int, k: int,
               rng: SplitMix64) -> list[int]:
    """The agents through a random intersection, then through the cells around it (breadth first)."""
    s = crossings[rng.below(len(crossings))]
    group: list[int] = []
    seen, queue, head = {s}, [s], 0
    while head < len(queue) and len(group) < k:
        v = queue[head]
        head += 1
        for a in res.agents_at(v, rows):
            if a not in group:
                group.append(a)
        for u in adj[v]:
            if u not in seen:
                seen.add(u)
                queue.append(u)
    return _fill(group, n, k, rng)


def _choose(weights: list[float], rng: SplitMix64) -> int:
    total = 0.0
    for w in weights:
        total += w
    r, acc = rng.uniform() * total, 0.0
    for h, w in enumerate(weights):
        acc += w
        if r < acc:
            return h
    return len(weights) - 1


def _refine_python(adj, goals: Sequence[int], dists, paths: list[list[int]], n_cells: int, width_height: int,
                   seed: int, k: int, max_rounds: int, deadline: float, enabled: Sequence[bool],
                   sipp: bool = True) -> dict:
    n = len(paths)
    replan = safe_interval_astar if sipp else space_time_astar
    rng = SplitMix64(seed)
    res = _Reservations(n_cells)
    for i, p in enumerate(paths):
        res.add(i, p)
    crossings = [v for v in range(n_cells) if len(adj[v]) >= 3] or [v for v in range(n_cells) if adj[v]]
    weights = [1.0 if on else 0.0 for on in enabled]
    soc = sum(len(p) - 1 for p in paths)
    bound = sum(dists[i][p[0]] for i, p in enumerate(paths))   # no plan costs less: stop there
    out = {"rounds": 0, "improved": 0, "failed": 0, "history": [], "chosen": [0, 0, 0], "gains": [0, 0, 0]}
    tabu: set = set()
    t0 = time.perf_counter()
    k = min(k, n)
    while soc > bound and n > 1 and not (max_rounds and out["rounds"] >= max_rounds) \
            and time.perf_counter() < deadline:
        out["rounds"] += 1
        h = _choose(weights, rng)
        out["chosen"][h] += 1
        rows = max(len(p) for p in paths)
        if h == 1:
            group = _agent_based(paths, dists, res, adj, k, rng, tabu)
        elif h == 2:
            group = _map_based(n, res, adj, crossings, rows, k, rng)
        else:
            group = _sample(rng, list(range(n)), k)
        order = _sample(rng, list(group), len(group))      # the replanning order, shuffled
        old = {i: paths[i] for i in order}
        old_cost = sum(len(p) - 1 for p in old.values())
        for i in order:
            res.remove(i, paths[i])
        horizon = rows + 2 * width_height
        lbs = [dists[i][paths[i][0]] for i in order]
        rest_lb, cost, new = sum(lbs), 0, {}
        for j, i in enumerate(order):
            rest_lb -= lbs[j]
            p = replan(adj, dists[i], paths[i][0], goals[i], res, horizon, deadline=deadline,
                       bound=old_cost - 1 - cost - rest_lb)
            if p is None:
                break
            new[i] = p
            res.add(i, p)
            cost += len(p) - 1
        gain = 0
        if len(new) == len(order):           # complete, and within the bound: cheaper by construction
            for i, p in new.items():
                paths[i] = p
            gain = old_cost - cost
            soc -= gain
            out["improved"] += 1
            out["gains"][h] += 1
            out["history"].append((round(time.perf_counter() - t0, 3), soc))
        else:
            out["failed"] += 1
            for i, p in new.items():
                res.remove(i, p)
            for i in order:
                res.add(i, old[i])
        weights[h] = max(MIN_WEIGHT, REACTION * gain / len(order) + (1 - REACTION) * weights[h])
    out["paths"] = paths
    return out


def refine(grid: GridMap, goals: Sequence[int], dists: Sequence[Sequence[int]], paths: list[list[int]],
           deadline: float, seed: int, neighbourhood: int = 8, max_rounds: int = 0,
           neighbourhoods: Sequence[str] = NEIGHBOURHOODS, native: Optional[bool] = None,
           replanner: str = "sipp") -> tuple[list[list[int]], LNSStats]:
    """Rounds of LNS until ``deadline`` (time.perf_counter()) or ``max_rounds`` (0: no limit; a round count
    makes the outcome independent of the machine's speed); returns the best plan and what happened.

    ``neighbourhoods``: which of ``NEIGHBOURHOODS`` may be chosen; ``native``: None runs the compiled core when
    it is built, True requires it, False runs the Python; ``replanner``: how a round replans each agent, "sipp"
    (``safe_interval_astar``) or "astar" (``space_time_astar``; the same costs, more expansions)."""
    if replanner not in REPLANNERS:
        raise ValueError(f"replanner must be one of {REPLANNERS}, got {replanner!r}")
    unknown = set(neighbourhoods) - set(NEIGHBOURHOODS)
    if unknown or not neighbourhoods:
        raise ValueError(f"neighbourhoods must be a non-empty subset of {NEIGHBOURHOODS}, got {neighbourhoods}")
    use_native = wanted(native)
    enabled = [h in neighbourhoods for h in NEIGHBOURHOODS]
    paths = [list(p) for p in paths]
    soc = sum(len(p) - 1 for p in paths)
    adj = grid.adjacency()
    n_cells = grid.width * grid.height
    if use_native:
        offsets, flat = grid.csr()
        table = np.asarray(dists, dtype=np.int32)
        out = _lns_native.refine(offsets, flat, np.asarray(goals, dtype=np.int32), table, paths,
                                 grid.width + grid.height, seed & _MASK, neighbourhood, max_rounds,
                                 max(0.0, deadline - time.perf_counter()), enabled, replanner == "sipp")
    else:
        out = _refine_python(adj, goals, dists, paths, n_cells, grid.width + grid.height, seed, neighbourhood,
                             max_rounds, deadline, enabled, replanner == "sipp")
    stats = LNSStats(rounds=out["rounds"], improved=out["improved"], failed=out["failed"], soc_before=soc,
                     soc_after=sum(len(p) - 1 for p in out["paths"]), native=use_native,
                     history=[tuple(h) for h in out["history"]],
                     chosen={name: c for name, c, on in zip(NEIGHBOURHOODS, out["chosen"], enabled) if on},
                     gains={name: c for name, c, on in zip(NEIGHBOURHOODS, out["gains"], enabled) if on})
    return out["paths"], stats
