"""Optimal Conflict-Based Search (CBS) for 4-connected grids, the expert the learned planners imitate.

Cost model: an agent's cost is its arrival step, the step from which it stays on its goal; the plan
minimises the sum of costs. Conflicts are vertex (two agents in one cell), edge/swap (two agents exchange
cells) and target (an agent enters another's goal after that one has arrived and parked there).

Improvements over plain CBS (Sharon et al. 2015), each switchable in ``CBSOptions`` and measured in
``bench/cbs.py``:
- low level: space-time A* over a reservation table of the agent's constraints, with cached true-distance
  heuristics and a conflict-avoidance table as tie-breaker (fewest conflicts among the shortest paths);
- conflict prioritisation with MDDs, cardinal before semi-cardinal before non-cardinal (ICBS), and among
  equals the latest conflict first (measured: far fewer nodes than earliest-first on crowded maps);
- disjoint splitting: "a is at v at t" / "a is not", so the two subtrees share no solution (Li et al. 2019);
- bypass: adopt a child's path when it keeps the cost and lowers the conflict count (ICBS);
- target reasoning: a target conflict splits on the parked agent's arrival step (Li et al. 2021);
- rectangle reasoning with barrier constraints for agents that move Manhattan-optimally from their starts
  (Li et al. 2019): one split replaces the exponential number of vertex splits of a rectangle symmetry;
- the CG heuristic: a minimum vertex cover of the cardinal-conflict graph, evaluated lazily (CBSH), and
  the stronger WDG heuristic: for every conflicting pair, the exact extra cost of solving the two agents
  together (a memoised two-agent CBS under the node's constraints), combined by an edge-weighted minimum
  vertex cover (Li et al. 2019). WDG is off by default: on this machine its pairwise searches cost more
  time than the nodes they save (bench/results/cbs-wdg.md).
Tie-breaking is deterministic everywhere (no hashing of objects, counters break ties).
"""

from __future__ import annotations

import heapq
import itertools
import time
from dataclasses import asdict, dataclass, field
from typing import Optional, Sequence

from .grid import Cell, GridMap
from .instance import MAPFInstance


class _OutOfTime(Exception):
    """The search's time budget ran out; raised inside a node's work, caught by ``CBS.solve``."""


@dataclass(frozen=True)
class CBSOptions:
    time_limit_s: float = 10.0
    node_limit: int = 1_000_000           # high-level nodes generated
    conflict_avoidance: bool = True       # low level breaks ties by the conflict-avoidance table
    prioritize_conflicts: bool = True     # MDD-based cardinal / semi-cardinal classification
    bypass: bool = True
    target_reasoning: bool = True
    cg_heuristic: bool = True
    rectangle_reasoning: bool = True
    wdg_heuristic: bool = False           # weighted dependency graph: exact pairwise costs (CBSH2)
    wdg_node_limit: int = 64              # high-level nodes per pairwise sub-problem
    wdg_all_pairs: bool = False           # exact weights for every dependent pair, not only cardinal ones
    conflict_order: str = "latest"        # among equally cardinal conflicts: earliest, latest, busiest
    disjoint_splitting: bool = True       # positive/negative constraint pairs (Li et al. 2019)
    rectangle_candidates: int = 4         # non-cardinal vertex conflicts tried as rectangles per node


@dataclass
class CBSResult:
    """Outcome of one CBS call. ``status`` is ``solved``, ``time_limit``, ``node_limit`` or ``infeasible``."""

    solved: bool
    status: str
    paths: Optional[list[list[Cell]]]
    soc: Optional[int]
    makespan: Optional[int]
    runtime_s: float
    nodes_expanded: int
    nodes_generated: int
    low_level_calls: int
    low_level_expansions: int
    root_soc: Optional[int] = None
    stats: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return asdict(self)


# Conflict kinds. A conflict is a tuple (kind, a, b, t, x, y):
#   VERTEX: a and b both at cell x at step t (neither parked on its goal yet);
#   EDGE:   a moves x->y arriving at t while b moves y->x;
#   TARGET: a is parked on its goal x (arrived at or before t) when b is at x at step t.
VERTEX, EDGE, TARGET = 0, 1, 2


class _Constraints:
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


class _Node:
    __slots__ = ("paths", "soc", "conflicts", "parent", "constraints", "mdds", "h", "order", "choice", "deltas",
                 "cat")

    def __init__(self, paths, conflicts, parent, constraints, mdds):
        self.paths: list[list[int]] = paths
        self.soc = sum(len(p) - 1 for p in paths)
        self.conflicts: list[tuple] = conflicts
        self.parent: Optional[_Node] = parent
        self.constraints: tuple = constraints  # ((agent, constraint), ...) added at this node
        self.mdds: dict[int, list] = mdds
        self.h: Optional[int] = None  # computed lazily on first expansion
        self.order = 0
        self.choice: Optional[tuple] = None  # (conflict to split on, its cardinality)
        self.deltas: dict[tuple[int, int], int] = {}  # WDG pair weights, valid lower bounds here
        self.cat = None  # conflict-avoidance table of these paths, built for the first child


class CBS:
    """Optimal CBS solver for one instance. ``solve()`` may be called once per object."""

    def __init__(self, instance: MAPFInstance, options: CBSOptions | None = None):
        self.instance = instance
        self.options = options or CBSOptions()
        grid: GridMap = instance.grid
        self.grid = grid
        self.N = grid.width * grid.height
        # Successors of every cell in action order: stay, up, down, left, right.
        self.succ: list[tuple[int, ...]] = [((idx,) + nbrs) if nbrs or grid.blocked.flat[idx] == 0 else ()
                                            for idx, nbrs in enumerate(grid.adjacency())]
        self.starts = [grid.index(s) for s in instance.starts]
        self.goals = [grid.index(g) for g in instance.goals]
        self._dist: dict[int, list[int]] = {}
        self.root_items: list[tuple] = [() for _ in self.starts]  # constraints every node inherits
        self._wdg_memo: dict = {}
        self._dependency_memo: dict = {}
        self.low_level_calls = 0
        self.low_level_expansions = 0

    # -- heuristics -------------------------------------------------------------------------------------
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

    def _low_level(self, agent: int, cons: _Constraints, cat, own: Optional[list[int]] = None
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
    def _mdd(self, agent: int, cost: int, cons: _Constraints) -> list[frozenset]:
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

    # -- conflicts --------------------------------------------------------------------------------------
    @staticmethod
    def _pair_conflicts(i: int, j: int, pi: list[int], pj: list[int]) -> list[tuple]:
        li, lj = len(pi) - 1, len(pj) - 1
        out = []
        horizon = max(li, lj)
        prev_i, prev_j = pi[0], pj[0]
        for t in range(horizon + 1):
            vi = pi[t] if t <= li else pi[li]
            vj = pj[t] if t <= lj else pj[lj]
            if vi == vj:
                if t >= li:
                    out.append((TARGET, i, j, t, vi, -1))
                elif t >= lj:
                    out.append((TARGET, j, i, t, vi, -1))
                else:
                    out.append((VERTEX, i, j, t, vi, -1))
            elif t and vi == prev_j and vj == prev_i:
                out.append((EDGE, i, j, t, prev_i, vi))
            prev_i, prev_j = vi, vj
        return out

    def _conflicts_of(self, agent: int, paths: list[list[int]]) -> list[tuple]:
        out = []
        for j in range(len(paths)):
            if j != agent:
                a, b = (agent, j) if agent < j else (j, agent)
                out.extend(self._pair_conflicts(a, b, paths[a], paths[b]))
        return out

    def _all_conflicts(self, paths: list[list[int]]) -> list[tuple]:
        out = []
        for i in range(len(paths)):
            for j in range(i + 1, len(paths)):
                out.extend(self._pair_conflicts(i, j, paths[i], paths[j]))
        return out

    # -- constraint bookkeeping ---------------------------------------------------------------------------
    def _items_for(self, node: _Node, agent: int) -> list[tuple]:
        """Constraint items of one agent on the path from the root to ``node``."""
        items = list(self.root_items[agent])
        n = node
        while n is not None:
            for a, c in n.constraints:
                if a == agent:
                    items.append(c)
            n = n.parent
        return items

    def _constraints_for(self, node: _Node, agent: int) -> _Constraints:
        """The agent's reservation table at ``node``: its root constraints and every ancestor's."""
        return _Constraints(self.N, self.goals[agent], self._items_for(node, agent))

    def _node_mdd(self, node: _Node, agent: int) -> list[frozenset]:
        m = node.mdds.get(agent)
        if m is None:
            m = self._mdd(agent, len(node.paths[agent]) - 1, self._constraints_for(node, agent))
            node.mdds[agent] = m
        return m

    def _cardinality(self, node: _Node, conflict: tuple) -> int:
        """2 cardinal, 1 semi-cardinal, 0 non-cardinal."""
        kind, a, b, t, x, y = conflict
        score = 0
        for agent in (a, b):
            if kind == TARGET and agent == a:
                score += 1  # the parked agent must arrive later: its cost always grows
                continue
            mdd = self._node_mdd(node, agent)
            if kind == EDGE:
                u, v = (x, y) if agent == a else (y, x)
                single = t < len(mdd) and len(mdd[t - 1]) == 1 and len(mdd[t]) == 1 and u in mdd[t - 1]
            else:
                single = t < len(mdd) and len(mdd[t]) == 1
            score += single
        return score

    def _branches(self, conflict: tuple) -> list[tuple[tuple, ...]]:
        """Constraints of each child: a tuple of (agent, constraint) per child."""
        kind, a, b, t, x, y = conflict
        n = len(self.starts)
        if kind == VERTEX:
            if self.options.disjoint_splitting:
                # a is at x at t, or it is not: the positive child keeps every other agent off (x, t).
                others = tuple((q, ("v", x, t)) for q in range(n) if q != a)
                return [((a, ("v", x, t)),), ((a, ("pos", x, t)),) + others]
            return [((a, ("v", x, t)),), ((b, ("v", x, t)),)]
        if kind == EDGE:
            if self.options.disjoint_splitting:
                others = tuple(item for q in range(n) if q != a
                               for item in ((q, ("v", x, t - 1)), (q, ("v", y, t)), (q, ("e", y, x, t))))
                return [((a, ("e", x, y, t)),), ((a, ("pos", x, t - 1)), (a, ("pos", y, t))) + others]
            return [((a, ("e", x, y, t)),), ((b, ("e", y, x, t)),)]
        # TARGET: a is parked on its goal x, b enters x at t.
        if self.options.target_reasoning:
            # Either a finishes after t (it may still pass x at t), or it finishes by t and then nobody
            # else may enter x from t on: a complete split on a's arrival step.
            return [((a, ("finish_after", t)),), ((a, ("arrive_by", t)), (b, ("range", x, t)))]
        return [((a, ("v", x, t)),), ((b, ("v", x, t)),)]

    def _classify(self, node: _Node) -> tuple[tuple, int]:
        """Pick the conflict to split on; set ``node.h`` (CG heuristic) as a side effect."""
        opts = self.options
        if not opts.prioritize_conflicts:
            node.h = 0
            return min(node.conflicts, key=lambda c: (c[3], c[1], c[2], c[0])), 0
        best, best_key = None, None
        cardinal_pairs: set[tuple[int, int]] = set()
        order = opts.conflict_order
        load = [0] * len(self.starts)
        if order == "busiest":
            for c in node.conflicts:
                load[c[1]] += 1
                load[c[2]] += 1
        for c in node.conflicts:
            self._check_time()
            card = self._cardinality(node, c)
            if card == 2:
                cardinal_pairs.add((min(c[1], c[2]), max(c[1], c[2])))
            if order == "earliest":
                key = (-card, c[3], c[1], c[2], c[0])
            elif order == "latest":
                key = (-card, -c[3], c[1], c[2], c[0])
            else:  # "busiest": conflicts of the agents most involved first
                key = (-card, -(load[c[1]] + load[c[2]]), c[3], c[1], c[2], c[0])
            if best_key is None or key < best_key:
                best, best_key = c, key
        if opts.wdg_heuristic:
            pairs = sorted({(min(c[1], c[2]), max(c[1], c[2])) for c in node.conflicts})
            weights = {}
            for i, j in pairs:
                self._check_time()
                if (i, j) not in cardinal_pairs and not self._dependent(node, i, j):
                    continue  # some pair of their optimal paths is conflict-free: weight 0
                w = node.deltas.get((i, j))
                if w is None:
                    if (i, j) in cardinal_pairs or opts.wdg_all_pairs:
                        w = self._pair_delta(node, i, j, (i, j) in cardinal_pairs)
                    else:
                        w = 1  # dependent: the two cannot both keep their costs (the DG weight)
                    node.deltas[(i, j)] = w
                if w > 0:
                    weights[(i, j)] = w
            node.h = _weighted_vertex_cover(weights)
        elif opts.cg_heuristic and cardinal_pairs:
            # The CG heuristic is the minimum vertex cover of the cardinal conflict graph: all weights 1
            # (exact on small components, a matching bound on large ones, so a big fleet cannot stall it).
            node.h = _weighted_vertex_cover(dict.fromkeys(cardinal_pairs, 1))
        else:
            node.h = 0
        return best, -best_key[0]

    def _dependent(self, node: _Node, i: int, j: int) -> bool:
        """True when no pair of paths from the two agents' MDDs is conflict-free (joint MDD is empty)."""
        mi, mj = self._node_mdd(node, i), self._node_mdd(node, j)
        # MDDs are shared by the nodes that inherit them: memoise on their identity (the memo keeps
        # them alive, so an id cannot be reused while its entry exists).
        memo_key = (id(mi), id(mj))
        hit = self._dependency_memo.get(memo_key)
        if hit is not None:
            return hit[2]
        result = self._joint_mdd_empty(mi, mj)
        self._dependency_memo[memo_key] = (mi, mj, result)
        return result

    def _joint_mdd_empty(self, mi: list[frozenset], mj: list[frozenset]) -> bool:
        li, lj = len(mi) - 1, len(mj) - 1
        succ = self.succ
        level = {(u, w) for u in mi[0] for w in mj[0] if u != w}
        for t in range(1, max(li, lj) + 1):
            nxt = set()
            ni = mi[t] if t <= li else mi[li]
            nj = mj[t] if t <= lj else mj[lj]
            for u, w in level:
                su = [x for x in succ[u] if x in ni] if t <= li else [u]
                sw = [x for x in succ[w] if x in nj] if t <= lj else [w]
                for x in su:
                    for y in sw:
                        if x != y and not (x == w and y == u):
                            nxt.add((x, y))
            if not nxt:
                return True
            level = nxt
        return False

    def _pair_delta(self, node: _Node, i: int, j: int, cardinal: bool) -> int:
        """Extra cost of agents i and j solved jointly under the node's constraints (memoised)."""
        items_i, items_j = self._items_for(node, i), self._items_for(node, j)
        key = (i, j, frozenset(items_i), frozenset(items_j))
        cached = self._wdg_memo.get(key)
        if cached is not None:
            return cached
        sub = CBS.__new__(CBS)
        sub.instance, sub.grid, sub.N, sub.succ, sub._dist = None, self.grid, self.N, self.succ, self._dist
        sub.starts, sub.goals = [self.starts[i], self.starts[j]], [self.goals[i], self.goals[j]]
        sub.root_items = [tuple(items_i), tuple(items_j)]
        sub._wdg_memo, sub._dependency_memo = {}, {}
        sub.low_level_calls = sub.low_level_expansions = 0
        sub.options = CBSOptions(time_limit_s=max(0.0, self._deadline - time.perf_counter()),
                                 node_limit=self.options.wdg_node_limit,
                                 wdg_heuristic=False, conflict_avoidance=False)
        res = sub.solve()
        base = len(node.paths[i]) + len(node.paths[j]) - 2
        if res.solved:
            delta = res.soc - base
        else:
            # Budget exhausted (or no joint plan found): fall back to the admissible CG weight.
            delta = 1 if cardinal else 0
        self.low_level_calls += sub.low_level_calls
        self.low_level_expansions += sub.low_level_expansions
        self._wdg_memo[key] = delta
        return delta

    # -- rectangle reasoning ----------------------------------------------------------------------------
    def _rectangle_branches(self, node: _Node, conflict: tuple) -> Optional[list[tuple[tuple, ...]]]:
        """Barrier-constraint branches for a vertex conflict that is a rectangle conflict, else None.

        Both agents must be at the conflict cell v at t = |v - start|_1 on Manhattan-optimal paths, head
        into the same quadrant, enter the rectangle [R_s, R_g] from adjacent sides and have their goals
        on the far sides (so that each barrier raises that agent's cost: a cardinal rectangle).
        Then any pair of paths in which the vertical crosser is on its top barrier on time and the
        horizontal crosser on its right barrier on time collides, so one of the two barriers holds in
        every solution: the split is complete.
        """
        kind, a, b, t, v, _ = conflict
        if kind != VERTEX:
            return None
        W = self.grid.width
        vx, vy = v % W, v // W
        sa, sb = self.starts[a], self.starts[b]
        ga, gb = self.goals[a], self.goals[b]
        pts = [(p % W, p // W) for p in (sa, sb, ga, gb)]
        (sax, say), (sbx, sby), (gax, gay), (gbx, gby) = pts
        if abs(vx - sax) + abs(vy - say) != t or abs(vx - sbx) + abs(vy - sby) != t:
            return None
        if (len(node.paths[a]) - 1 != abs(gax - sax) + abs(gay - say)
                or len(node.paths[b]) - 1 != abs(gbx - sbx) + abs(gby - sby)):
            return None  # only agents on Manhattan-optimal paths form (cardinal) rectangles
        signs = []
        for da, db in ((gax - sax, gbx - sbx), (gay - say, gby - sby)):
            sa_, sb_ = (da > 0) - (da < 0), (db > 0) - (db < 0)
            if sa_ and sb_ and sa_ != sb_:
                return None
            sign = sa_ or sb_
            if not sign:
                return None
            signs.append(sign)
        fx, fy = signs
        # Flipped coordinates: both agents move towards +x and +y.
        Sa, Sb = (fx * sax, fy * say), (fx * sbx, fy * sby)
        Ga, Gb = (fx * gax, fy * gay), (fx * gbx, fy * gby)
        if Ga[0] < Sa[0] or Ga[1] < Sa[1] or Gb[0] < Sb[0] or Gb[1] < Sb[1]:
            return None
        Rs = (max(Sa[0], Sb[0]), max(Sa[1], Sb[1]))
        Rg = (min(Ga[0], Gb[0]), min(Ga[1], Gb[1]))
        V = (fx * vx, fy * vy)
        if not (Rs[0] < Rg[0] and Rs[1] < Rg[1] and Rs[0] <= V[0] <= Rg[0] and Rs[1] <= V[1] <= Rg[1]):
            return None
        if Sa[0] == Rs[0] and Sb[1] == Rs[1]:
            vert, horiz, Sv, Sh = a, b, Sa, Sb
        elif Sb[0] == Rs[0] and Sa[1] == Rs[1]:
            vert, horiz, Sv, Sh = b, a, Sb, Sa
        else:
            return None
        Gv, Gh = (Ga, Gb) if vert == a else (Gb, Ga)
        if Gv[0] != Rg[0] or Gh[1] != Rg[1]:
            return None  # a barrier could be bypassed outside the rectangle: not worth a split
        grid = self.grid

        def barrier(cells, S):
            out = []
            for X, Y in cells:
                x, y = fx * X, fy * Y
                if grid.is_free((x, y)):
                    out.append(("v", y * W + x, abs(X - S[0]) + abs(Y - S[1])))
            return out

        top = barrier([(X, Rg[1]) for X in range(Rs[0], Rg[0] + 1)], Sv)
        right = barrier([(Rg[0], Y) for Y in range(Rs[1], Rg[1] + 1)], Sh)
        return [tuple((vert, c) for c in top), tuple((horiz, c) for c in right)]

    def _try_rectangles(self, node: _Node) -> Optional[tuple[list[_Node], int]]:
        """Children of the best rectangle split among the first candidates: both costs up, else one."""
        tried = 0
        semi = None
        for c in sorted((c for c in node.conflicts if c[0] == VERTEX), key=lambda c: (c[3], c[1], c[2])):
            branches = self._rectangle_branches(node, c)
            if branches is None:
                continue
            tried += 1
            children = [self._replan(node, extra) for extra in branches]
            alive = [ch for ch in children if ch is not None]
            raised = sum(ch is None or ch.soc > node.soc for ch in children)
            if raised == 2:
                return alive, len(children)
            if raised == 1 and semi is None:
                semi = (alive, len(children))
            if tried >= self.options.rectangle_candidates:
                break
        return semi

    # -- high level -------------------------------------------------------------------------------------
    def _replan(self, node: _Node, extra: tuple[tuple, ...]) -> Optional[_Node]:
        """Child of ``node`` with ``extra`` constraints, agent(s) replanned; None if infeasible.

        The parent's paths satisfy the parent's constraints, so only the new items need checking; an
        agent whose path survives them keeps it, and keeps its MDD unless an item cuts into it.
        """
        paths = list(node.paths)
        new_items: dict[int, list[tuple]] = {}
        for agent, item in extra:
            new_items.setdefault(agent, []).append(item)
        probe = _Node.__new__(_Node)  # constraint chain of the child, before its paths exist
        probe.constraints, probe.parent = extra, node
        mdds = dict(node.mdds)
        changed = []
        for a in sorted(new_items):
            items = new_items[a]
            if all(self._path_allows(paths[a], self.goals[a], it) for it in items):
                mdd = mdds.get(a)
                if mdd is not None and not all(_mdd_untouched(mdd, it) for it in items):
                    del mdds[a]
                continue
            cat = None
            if self.options.conflict_avoidance:
                # One table of all the parent's paths serves every child (the agent's own path is
                # discounted); an agent replanned just before in this child is seen at its old path,
                # which only affects tie-breaking.
                if node.cat is None:
                    node.cat = self._build_cat(node.paths, -1)
                cat = node.cat
            new = self._low_level(a, self._constraints_for(probe, a), cat, own=node.paths[a])
            if new is None:
                return None
            paths[a] = new
            mdds.pop(a, None)
            changed.append(a)
        if changed:
            conflicts = [c for c in node.conflicts if c[1] not in changed and c[2] not in changed]
            seen = set()
            for a in changed:
                for c in self._conflicts_of(a, paths):
                    if c not in seen:
                        seen.add(c)
                        conflicts.append(c)
        else:
            conflicts = list(node.conflicts)
        child = _Node(paths, conflicts, node, extra, mdds)
        # A pair whose MDDs both survived keeps its costs and gained constraints only: the parent's
        # joint extra cost is still a lower bound, so reuse it instead of solving the pair again.
        pm = node.mdds
        child.deltas = {pair: d for pair, d in node.deltas.items()
                        if mdds.get(pair[0]) is pm.get(pair[0]) is not None
                        and mdds.get(pair[1]) is pm.get(pair[1]) is not None}
        return child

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

    @staticmethod
    def _push(open_: list, f: int, node: _Node) -> None:
        # Ties on f go to the node with fewer conflicts, then to the older node.
        heapq.heappush(open_, (f, len(node.conflicts), node.order, node))

    def solve(self) -> CBSResult:
        t0 = time.perf_counter()
        self._deadline = t0 + self.options.time_limit_s
        self._progress = (0, 1, None, 0, 0)   # expanded, generated, root_soc, bypasses, rectangles
        try:
            return self._search(t0)
        except _OutOfTime:
            # The budget ran out inside a node's work (the heuristic's pairwise searches, the root's paths
            # of a large fleet), not only between nodes: the limit holds however large the instance.
            expanded, generated, root_soc, bypasses, rectangles = self._progress
            return self._result("time_limit", None, t0, expanded, generated, root_soc, bypasses, rectangles)

    def _check_time(self) -> None:
        if time.perf_counter() > self._deadline:
            raise _OutOfTime

    def _search(self, t0: float) -> CBSResult:
        opts = self.options
        deadline = self._deadline
        n = len(self.starts)
        paths: list[Optional[list[int]]] = [None] * n
        for a in range(n):
            self._check_time()
            cat = self._build_cat(paths, a) if opts.conflict_avoidance else None
            p = self._low_level(a, _Constraints(self.N, self.goals[a], self.root_items[a]), cat)
            if p is None:
                return self._result("infeasible", None, t0, 0, 1)
            paths[a] = p
        root = _Node(paths, self._all_conflicts(paths), None, (), {})
        root_soc = root.soc
        order = itertools.count()
        root.order = next(order)
        open_: list = []
        self._push(open_, root.soc, root)
        generated, expanded = 1, 0
        bypasses = rectangles = 0
        while open_:
            self._progress = (expanded, generated, root_soc, bypasses, rectangles)
            if time.perf_counter() > deadline:
                return self._result("time_limit", None, t0, expanded, generated, root_soc, bypasses, rectangles)
            f, _, _, node = heapq.heappop(open_)
            if not node.conflicts:
                return self._result("solved", node.paths, t0, expanded, generated, root_soc, bypasses, rectangles)
            if generated >= opts.node_limit:
                return self._result("node_limit", None, t0, expanded, generated, root_soc, bypasses, rectangles)
            if node.choice is None:
                node.choice = self._classify(node)
                if node.soc + node.h > f:
                    # Lazy heuristic: the node is worse than it looked; put it back with its true bound.
                    self._push(open_, node.soc + node.h, node)
                    continue
            conflict, card = node.choice
            expanded += 1
            if opts.rectangle_reasoning and card < 2:
                found = self._try_rectangles(node)
                if found is not None and (card == 0 or len(found[0]) < 2 or
                                          all(ch.soc > node.soc for ch in found[0])):
                    children, tried = found
                    generated += tried
                    rectangles += 1
                    bound = node.soc + node.h
                    for child in children:
                        child.order = next(order)
                        self._push(open_, max(bound, child.soc), child)
                    continue
            while True:
                children = []
                adopted = None
                for extra in self._branches(conflict):
                    child = self._replan(node, extra)
                    generated += 1
                    if child is None:
                        continue
                    if (opts.bypass and card < 2 and child.soc == node.soc
                            and len(child.conflicts) < len(node.conflicts)):
                        adopted = child
                        break
                    children.append(child)
                if adopted is None:
                    break
                # Bypass: keep the node, take the child's paths (they satisfy the node's constraints too).
                bypasses += 1
                # An MDD depends on the constraints and the cost only, so the node's MDDs stay valid.
                node.paths, node.conflicts, node.cat = adopted.paths, adopted.conflicts, None
                node.soc = adopted.soc
                if not node.conflicts:
                    return self._result("solved", node.paths, t0, expanded, generated, root_soc, bypasses, rectangles)
                conflict, card = node.choice = self._classify(node)
            bound = node.soc + node.h  # path-max: a child's subtree is a subset of its parent's
            for child in children:
                child.order = next(order)
                self._push(open_, max(bound, child.soc), child)
        return self._result("infeasible", None, t0, expanded, generated, root_soc, bypasses, rectangles)

    def _result(self, status, paths, t0, expanded, generated, root_soc=None, bypasses=0, rectangles=0) -> CBSResult:
        cells = None
        soc = makespan = None
        if paths is not None:
            cell = self.grid.cell
            cells = [[cell(v) for v in p] for p in paths]
            soc = sum(len(p) - 1 for p in paths)
            makespan = max(len(p) - 1 for p in paths)
        return CBSResult(solved=status == "solved", status=status, paths=cells, soc=soc, makespan=makespan,
                         runtime_s=time.perf_counter() - t0, nodes_expanded=expanded,
                         nodes_generated=generated, low_level_calls=self.low_level_calls,
                         low_level_expansions=self.low_level_expansions, root_soc=root_soc,
                         stats={"bypasses": bypasses, "rectangles": rectangles})


def _mdd_untouched(mdd: list[frozenset], item: tuple) -> bool:
    """True when a new constraint item removes no node or edge of an MDD (so the MDD stays valid)."""
    kind = item[0]
    if kind == "v":
        _, v, t = item
        return t >= len(mdd) or v not in mdd[t]
    if kind == "e":
        _, u, v, t = item
        return t >= len(mdd) or u not in mdd[t - 1] or v not in mdd[t]
    return False


def _weighted_vertex_cover(weights: dict[tuple[int, int], int]) -> int:
    """Minimum sum of integer x_v >= 0 with x_i + x_j >= w_ij for every edge: exact on small components,
    a disjoint-edge (matching) lower bound on large ones, so the heuristic stays admissible."""
    if not weights:
        return 0
    adj: dict[int, set[int]] = {}
    for i, j in weights:
        adj.setdefault(i, set()).add(j)
        adj.setdefault(j, set()).add(i)
    seen: set[int] = set()
    total = 0
    for root in sorted(adj):
        if root in seen:
            continue
        comp, stack = [], [root]
        seen.add(root)
        while stack:
            u = stack.pop()
            comp.append(u)
            for w in adj[u]:
                if w not in seen:
                    seen.add(w)
                    stack.append(w)
        comp.sort()
        edges = {e: w for e, w in weights.items() if e[0] in adj and e[0] in comp}
        if len(comp) > 12:
            used: set[int] = set()
            for (i, j), w in sorted(edges.items(), key=lambda kv: -kv[1]):
                if i not in used and j not in used:
                    used.update((i, j))
                    total += w
            continue
        total += _exact_weighted_cover(comp, edges)
    return total


def _exact_weighted_cover(vertices: list[int], edges: dict[tuple[int, int], int]) -> int:
    cap = {v: max(w for e, w in edges.items() if v in e) for v in vertices}
    best = [sum(w for w in edges.values())]  # x_i = w for one endpoint of every edge is feasible
    values: dict[int, int] = {}

    def dfs(k: int, acc: int) -> None:
        if acc >= best[0]:
            return
        if k == len(vertices):
            best[0] = acc
            return
        v = vertices[k]
        need = 0  # the least x_v that satisfies every edge to an already assigned neighbour
        for (i, j), w in edges.items():
            if i == v and j in values:
                need = max(need, w - values[j])
            elif j == v and i in values:
                need = max(need, w - values[i])
        for x in range(need, cap[v] + 1):
            values[v] = x
            dfs(k + 1, acc + x)
        del values[v]

    dfs(0, 0)
    return best[0]


def solve_cbs(instance: MAPFInstance, options: CBSOptions | None = None, **overrides) -> CBSResult:
    """Solve ``instance`` optimally (sum of arrival steps); ``overrides`` set ``CBSOptions`` fields."""
    opts = options or CBSOptions()
    if overrides:
        opts = CBSOptions(**{**asdict(opts), **overrides})
    return CBS(instance, opts).solve()
