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

Layout: this module has the options, the result and the high-level search; ``cbs_low_level.py`` the
constraints, the space-time A* and the MDDs; ``cbs_conflicts.py`` conflict detection, classification and
splitting (target and rectangle reasoning); ``cbs_heuristics.py`` the conflict choice and the CG / WDG bounds
(its pairwise searches through ``CBS._solve_pair``); ``cbs_node.py`` the search tree's node. None of them
imports this module.
"""

from __future__ import annotations

import heapq
import itertools
import time
from dataclasses import asdict, dataclass, field
from typing import Optional

from .cbs_conflicts import EDGE, TARGET, VERTEX, ConflictReasoning
from .cbs_heuristics import Heuristics
from .cbs_low_level import Constraints, LowLevel, mdd_untouched
from .cbs_node import CBSNode
from .grid import Cell, GridMap
from .instance import MAPFInstance

# CBS is assembled from one mixin per concern (see Layout above); the conflict kinds stay importable here.
__all__ = ["CBS", "CBSOptions", "CBSResult", "solve_cbs", "VERTEX", "EDGE", "TARGET"]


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


class CBS(LowLevel, ConflictReasoning, Heuristics):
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

    # -- high level -------------------------------------------------------------------------------------
    def _replan(self, node: CBSNode, extra: tuple[tuple, ...]) -> Optional[CBSNode]:
        """Child of ``node`` with ``extra`` constraints, agent(s) replanned; None if infeasible.

        The parent's paths satisfy the parent's constraints, so only the new items need checking; an
        agent whose path survives them keeps it, and keeps its MDD unless an item cuts into it.
        """
        paths = list(node.paths)
        new_items: dict[int, list[tuple]] = {}
        for agent, item in extra:
            new_items.setdefault(agent, []).append(item)
        probe = CBSNode.__new__(CBSNode)  # constraint chain of the child, before its paths exist
        probe.constraints, probe.parent = extra, node
        mdds = dict(node.mdds)
        changed = []
        for a in sorted(new_items):
            items = new_items[a]
            if all(self._path_allows(paths[a], self.goals[a], it) for it in items):
                mdd = mdds.get(a)
                if mdd is not None and not all(mdd_untouched(mdd, it) for it in items):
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
        child = CBSNode(paths, conflicts, node, extra, mdds)
        # A pair whose MDDs both survived keeps its costs and gained constraints only: the parent's
        # joint extra cost is still a lower bound, so reuse it instead of solving the pair again.
        pm = node.mdds
        child.deltas = {pair: d for pair, d in node.deltas.items()
                        if mdds.get(pair[0]) is pm.get(pair[0]) is not None
                        and mdds.get(pair[1]) is pm.get(pair[1]) is not None}
        return child

    @staticmethod
    def _push(open_: list, f: int, node: CBSNode) -> None:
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
            p = self._low_level(a, Constraints(self.N, self.goals[a], self.root_items[a]), cat)
            if p is None:
                return self._result("infeasible", None, t0, 0, 1)
            paths[a] = p
        root = CBSNode(paths, self._all_conflicts(paths), None, (), {})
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

    def _solve_pair(self, i: int, j: int, items_i: list[tuple], items_j: list[tuple]) -> CBSResult:
        """Agents i and j alone under the given constraints: a small CBS of two in the rest of this search's
        budget, at most ``wdg_node_limit`` nodes (the WDG heuristic's pairwise search, ``cbs_heuristics.py``).
        The two share this solver's grid tables and distance cache."""
        sub = CBS.__new__(CBS)
        sub.instance, sub.grid, sub.N, sub.succ, sub._dist = None, self.grid, self.N, self.succ, self._dist
        sub.starts, sub.goals = [self.starts[i], self.starts[j]], [self.goals[i], self.goals[j]]
        sub.root_items = [tuple(items_i), tuple(items_j)]
        sub._wdg_memo, sub._dependency_memo = {}, {}
        sub.low_level_calls = sub.low_level_expansions = 0
        sub.options = CBSOptions(time_limit_s=max(0.0, self._deadline - time.perf_counter()),
                                 node_limit=self.options.wdg_node_limit,
                                 wdg_heuristic=False, conflict_avoidance=False)
        return sub.solve()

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


def solve_cbs(instance: MAPFInstance, options: CBSOptions | None = None, **overrides) -> CBSResult:
    """Solve ``instance`` optimally (sum of arrival steps); ``overrides`` set ``CBSOptions`` fields."""
    opts = options or CBSOptions()
    if overrides:
        opts = CBSOptions(**{**asdict(opts), **overrides})
    return CBS(instance, opts).solve()
