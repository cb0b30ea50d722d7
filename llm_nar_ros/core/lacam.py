"""LaCAM*: a complete, anytime search over joint configurations (Okumura, AAAI 2023 and IJCAI 2023).

A configuration puts every agent on one cell. The high level is a depth-first search over configurations;
each high-level node keeps a queue of low-level *constraints* ("agent i goes to cell v next", grown one agent
at a time in the node's priority order, breadth first). Each time a node is visited, one constraint is taken
from its queue and PIBT completes it into the next configuration. Since every combination of next cells is
eventually tried from every configuration, the search is complete: it returns a plan whenever one exists and
says ``infeasible`` when nothing is left to try.

LaCAM* goes on after its first solution (anytime): a configuration reached again by a cheaper route rewires
the search tree (a Dijkstra pass over the known successors), and a node whose ``f = g + h`` cannot beat the
best solution is dropped. The cost is the sum of loss - every step an agent is not resting on its goal costs 1,
the cost LaCAM* minimises - with ``h`` the sum of distances to the goals (admissible). The paths returned are
trimmed after each agent's last arrival, so ``soc`` is the usual sum of arrival steps (``check_plan``'s).

With LNS as the refinement (the default), the first plan is followed by a few more searches within a third of
the time left, as LaCAM3 builds its plans: each completes a step by the best of ``monte_carlo`` PIBT runs (least
``f``), and every other one prefers each agent's next cell on spread-out paths (core/scatter.py). The cheapest
of all these plans is what LNS refines. The PIBT runs are compiled when the core is built (``PIBTGenerator``);
the Python gives the same configurations.

``guide`` lets a learned policy order PIBT's candidate cells (``lacam_nar``): called once per configuration
that PIBT completes, it returns a score per agent and action (logits, ``core.grid.ACTIONS`` order), turned into
probabilities that shift each move's distance to the goal by up to ``guide_weight``, or None (no advice: that
configuration's moves go by distance alone); the search around it, and so completeness, stays the same.
"""

from __future__ import annotations

import random
import sys
import time
from collections import deque
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from typing import Callable, Optional, Sequence

import numpy as np

from .errors import ConfigError
from .grid import Cell
from .instance import MAPFInstance

# One score per agent and action (stay, up, down, left, right) for a configuration of cell ids.
Guide = Callable[[Sequence[int]], Optional[np.ndarray]]

_UNREACHABLE = 1 << 30
LNS_NEIGHBOURHOOD = 8             # robots replanned per LNS round (MAPF-LNS2's size)
# Where robots take a third of the free cells or more, rounds of 4: each replanned robot must fit round all the
# others within the cost to beat, so big rounds mostly fail (bench/results/lns-sizes.md, seed 0, 30 s: den312d
# with 1,000 robots, 41% of the cells, 255,944 at 8 against 242,520 at 4; maze-32-32-2 with 256, 38%, 44,018
# against 42,242). Below, 8 does better (random-32-32-10 with 256, 28%: 5,783 against 5,911; den312d with 512,
# 21%: 48,849 against 49,941).
DENSE_FLEET = 1 / 3
DENSE_NEIGHBOURHOOD = 4


@dataclass(frozen=True)
class LaCAMOptions:
    time_limit_s: float = 10.0
    anytime: bool = True          # refine after the first solution until the time limit
    # How: "lns" (large neighbourhood search on the plan, core/lns.py: what brings the sum of costs down at
    # fleet size) or "lacam" (LaCAM*'s own search on: slower, but its exhaustion proves optimality).
    refine_with: str = "lns"
    # Robots replanned per LNS round; 0: LaCAM.lns_size() (8, or 4 where the fleet is dense).
    lns_neighbourhood: int = 0
    lns_rounds: int = 0           # stop the refinement after this many rounds (0: at the time limit)
    lns_neighbourhoods: tuple = ("random", "agent", "map")   # which core/lns.py neighbourhoods ALNS may choose
    lns_native: Optional[bool] = None   # the compiled LNS core: None when built, True required, False never
    lns_replanner: str = "sipp"   # how an LNS round replans a robot: "sipp" or "astar" (space-time A*), same costs
    seed: int = 0
    restart_rate: float = 0.001   # after a solution: chance per iteration to search again from the start
    node_limit: int = 0           # configurations kept; 0: about 20 M agent-cells (memory stays near 1 GB)
    # With a guide: a move's rank is its distance to the goal minus guide_weight x the guide's probability of
    # it, so the guide reorders moves within guide_weight steps of each other (inf: the guide alone).
    guide_weight: float = 1.5
    # Spread-out paths (core/scatter.py, LaCAM3's "SUO"): PIBT prefers each agent's next cell on its path, so a
    # dense fleet's plan goes round the crowd, but they take seconds at fleet size. "anytime": after the first
    # plan, up to second_searches more searches within a third of the time left, every other one preferring
    # them, the cheapest plan refined (anytime + lns only); "first": they guide the first search, as LaCAM3
    # (computed within half the time limit); "off": neither. scatter_margin: steps a path may exceed the shortest.
    scatter: str = "anytime"
    scatter_margin: int = 10
    # PIBT runs per step in those searches (LaCAM3's Monte-Carlo configuration generation), the one of least
    # f = edge cost + h kept: den312d with 1,000 robots, first plan 319,666 -> 258,266. Compiled when built.
    monte_carlo: int = 10
    second_searches: int = 8      # at most this many such searches (within a third of the time left)

    def __post_init__(self) -> None:
        if not self.time_limit_s > 0:
            raise ConfigError(f"time_limit_s must be > 0, got {self.time_limit_s}")
        if not 0.0 <= self.restart_rate <= 1.0:
            raise ConfigError(f"restart_rate must be in [0, 1], got {self.restart_rate}")
        if self.node_limit < 0:
            raise ConfigError(f"node_limit must be >= 0, got {self.node_limit}")
        if self.refine_with not in ("lns", "lacam"):
            raise ConfigError(f"refine_with must be 'lns' or 'lacam', got {self.refine_with!r}")
        if self.lns_rounds < 0:
            raise ConfigError(f"lns_rounds must be >= 0, got {self.lns_rounds}")
        unknown = set(self.lns_neighbourhoods) - {"random", "agent", "map"}
        if unknown or not self.lns_neighbourhoods:
            raise ConfigError(f"lns_neighbourhoods must be a non-empty subset of random, agent, map, got "
                              f"{self.lns_neighbourhoods!r}")
        if self.lns_replanner not in ("sipp", "astar"):
            raise ConfigError(f"lns_replanner must be 'sipp' or 'astar', got {self.lns_replanner!r}")
        if self.lns_neighbourhood < 0:
            raise ConfigError(f"lns_neighbourhood must be >= 0, got {self.lns_neighbourhood}")
        if not self.guide_weight >= 0:
            raise ConfigError(f"guide_weight must be >= 0, got {self.guide_weight}")
        if self.scatter not in ("anytime", "first", "off"):
            raise ConfigError(f"scatter must be 'anytime', 'first' or 'off', got {self.scatter!r}")
        if self.second_searches < 0:
            raise ConfigError(f"second_searches must be >= 0, got {self.second_searches}")
        if self.monte_carlo < 1:
            raise ConfigError(f"monte_carlo must be >= 1, got {self.monte_carlo}")
        if self.scatter_margin < 0:
            raise ConfigError(f"scatter_margin must be >= 0, got {self.scatter_margin}")


@dataclass
class LaCAMResult:
    """Outcome of one search. ``status``: ``solved``, ``time_limit`` or ``node_limit`` (no solution within the
    budget), ``infeasible`` (proven: no plan exists). ``optimal``: the refinement ran out of nodes to try, so
    the sum of loss of the plan is the least possible."""

    solved: bool
    status: str
    paths: Optional[list[list[Cell]]]
    soc: Optional[int]
    makespan: Optional[int]
    runtime_s: float
    first_solution_s: Optional[float]
    first_soc: Optional[int]
    optimal: bool
    nodes_generated: int
    iterations: int
    stats: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return asdict(self)


class _Constraint:
    """Low-level node: the agents ``who`` (in priority order) must go to ``where``."""

    __slots__ = ("who", "where", "depth")

    def __init__(self, who: tuple, where: tuple):
        self.who, self.where, self.depth = who, where, len(who)


class _Node:
    """High-level node: one configuration (cell ids, packed into ``key``), reached by ``parent``."""

    __slots__ = ("key", "parent", "neighbors", "g", "h", "f", "priorities", "tree")

    def __init__(self, key: bytes, parent: Optional["_Node"], g: int, h: int, priorities: np.ndarray):
        self.key, self.parent, self.g, self.h, self.f = key, parent, g, h, g + h
        self.neighbors: set = set()
        self.priorities = priorities   # float32 per agent; the integer part counts steps away from the goal
        self.tree = deque((_Constraint((), ()),))


@contextmanager
def _deep_recursion(n: int):
    """PIBT's push chains can be fleet-long: the recursion limit raised for a search of n agents."""
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, 4 * n + 1000))
    try:
        yield
    finally:
        sys.setrecursionlimit(old)


def _pack(config: Sequence[int]) -> bytes:
    return np.asarray(config, dtype=np.uint32).tobytes()


def _unpack(key: bytes) -> list[int]:
    return np.frombuffer(key, dtype=np.uint32).tolist()


class LaCAM:
    """LaCAM* for one instance; ``solve()`` may be called once per object."""

    def __init__(self, instance: MAPFInstance, options: LaCAMOptions | None = None,
                 guide: Optional[Guide] = None, distances: Optional[Callable[[Cell], list[int]]] = None):
        # The clock starts here: the budget and the first plan's time include the distance tables (LaCAM3's
        # clock, too, starts before its pre-processing).
        self.created = time.perf_counter()
        self.instance = instance
        self.options = options or LaCAMOptions()
        self.guide = guide
        grid = instance.grid
        self.n = instance.num_agents
        adj = grid.adjacency()
        # Next cells of every cell in action order (stay first), and the action index of each.
        self.moves: list[tuple[int, ...]] = [(v,) + adj[v] for v in range(grid.width * grid.height)]
        W = grid.width
        # Action of a move by its cell-id difference; on a one-column map +-1 is up/down, so W goes last.
        self._action_of_delta = {0: 0, -1: 3, 1: 4, W: 1, -W: 2}
        self.starts = [grid.index(s) for s in instance.starts]
        self.goals = [grid.index(g) for g in instance.goals]
        distinct = list(dict.fromkeys(self.goals))
        if distances is not None:
            # ``distances`` (a caller's cache, as lists with _UNREACHABLE) saves one search per goal: a
            # lifelong fleet replans from goals it has seen before.
            by_goal = {g: distances(grid.cell(g)) for g in distinct}
        else:   # all at once (compiled when built)
            by_goal = dict(zip(distinct, grid.distance_lists([grid.cell(g) for g in distinct], _UNREACHABLE)))
        self.dist: list[list[int]] = [by_goal[g] for g in self.goals]
        self.rng = random.Random(self.options.seed)
        self._shuffle = self.rng.shuffle          # PIBT's tie-breaks (a SplitMix64 stream in _generate_best)
        self._generator = self._generate          # how the search completes a constraint into a configuration
        self._dist_array: Optional[np.ndarray] = None
        self._best_native = None
        self.nodes_generated = 0
        self.scatter: Optional[list[dict[int, int]]] = None
        self._scatter_paths: list[list[int]] = []
        self.scatter_stats: Optional[dict] = None
        # The configuration of least h the last search reached (where a search that finds no plan got stuck).
        self.closest: Optional[list[int]] = None
        self.closest_stats: Optional[dict] = None
        if self.options.scatter == "first":
            self._scatter(self.created + self.options.time_limit_s / 2)

    def _scatter(self, deadline: float) -> None:
        """Spread-out paths for PIBT to prefer from now on (core/scatter.py), computed until ``deadline``."""
        from .scatter import scatter

        opts = self.options
        t0 = time.perf_counter()
        # Its own seed, so that the search's random stream is the same with and without it.
        out = scatter(self.instance.grid, self.starts, self.goals, self._dists_for_native(), opts.scatter_margin,
                      opts.seed ^ 0x5CA77E12, deadline=deadline, native=opts.lns_native)
        self.scatter = out.next_cells()
        self._scatter_paths = out.paths
        self.scatter_stats = {"collisions": out.collisions, "passes": out.passes, "native": out.native,
                              "complete": out.complete, "seconds": time.perf_counter() - t0}

    # -- costs ------------------------------------------------------------------------------------------
    def _h(self, config: Sequence[int]) -> int:
        dist = self.dist
        return sum(dist[i][v] for i, v in enumerate(config))

    def _edge(self, a: Sequence[int], b: Sequence[int]) -> int:
        goals = self.goals
        return sum(1 for i in range(self.n) if not (a[i] == goals[i] and b[i] == goals[i]))

    # -- configuration generator (PIBT under constraints) -----------------------------------------------
    def _candidates(self, i: int, v: int, scores: Optional[np.ndarray]) -> list[int]:
        """Agent i's next cells from v, best first: the guide's scores, else distance to goal; random ties."""
        cands = list(self.moves[v])
        self._shuffle(cands)
        if scores is None:
            d = self.dist[i]
            cands.sort(key=d.__getitem__)
            if self.scatter is not None:
                u = self.scatter[i].get(v)
                if u is not None and u != cands[0]:
                    cands.remove(u)            # its next cell on the spread-out path first
                    cands.insert(0, u)
        else:
            p, action, d, w = scores[i], self._action_of_delta, self.dist[i], self.options.guide_weight
            if w == float("inf"):
                cands.sort(key=lambda u: (-p[action[u - v]], d[u]))
            else:
                cands.sort(key=lambda u: d[u] - w * p[action[u - v]])
        return cands

    def _use_best_of(self, k: int) -> None:
        """From now on the search completes each constraint by ``k`` PIBT runs, keeping the least f."""
        from .lns import SplitMix64
        from .native import NATIVE, wanted

        self._best_k = k
        self._best_stream = SplitMix64(self.options.seed ^ 0xB357)
        self._best_native = None
        if wanted(self.options.lns_native):
            offsets, flat = self.instance.grid.csr()
            self._best_native = NATIVE.PIBTGenerator(offsets, flat, np.asarray(self.goals, dtype=np.int32),
                                                     self.dist_array(), self._scatter_paths)
        self._generator = self._generate_best

    def _dists_for_native(self):
        """The distance table as the compiled core takes it when it will run (no copy per call), else lists."""
        from .native import wanted

        return self.dist_array() if wanted(self.options.lns_native) else self.dist

    def dist_array(self) -> np.ndarray:
        """The distance lists as one agents x cells int32 array (built once)."""
        if self._dist_array is None:
            self._dist_array = np.asarray(self.dist, dtype=np.int32)
        return self._dist_array

    def _generate_best(self, q_from: list[int], c: _Constraint, order: list[int]) -> Optional[list[int]]:
        """LaCAM3's Monte-Carlo configuration generation: PIBT ``_best_k`` times on one SplitMix64 stream (its
        shuffles instead of ``self.rng``'s), the configuration of least edge cost + h kept (the first on a tie).
        The compiled ``PIBTGenerator`` runs the same steps and returns the same configuration."""
        from .lns import SplitMix64, _sample

        seed = self._best_stream.next()
        if self._best_native is not None:
            return self._best_native.best(q_from, list(c.who), list(c.where), order, seed, self._best_k)
        rng = SplitMix64(seed)
        best, best_f = None, None
        self._shuffle = lambda cells: _sample(rng, cells, len(cells))   # Fisher-Yates in place, as the C++
        try:
            for _ in range(self._best_k):
                q = self._generate(q_from, c, order)
                if q is not None:
                    f = self._edge(q_from, q) + self._h(q)
                    if best_f is None or f < best_f:
                        best, best_f = q, f
        finally:
            self._shuffle = self.rng.shuffle
        return best

    def _generate(self, q_from: list[int], c: _Constraint, order: list[int]) -> Optional[list[int]]:
        n = self.n
        q_to: list[Optional[int]] = [None] * n
        next_of: dict[int, int] = {}           # cell -> agent going there
        now_of = {v: i for i, v in enumerate(q_from)}
        for i, v in zip(c.who, c.where):
            if v in next_of:
                return None                    # two constrained agents on one cell
            j = now_of.get(v)
            if j is not None and j != i and q_to[j] == q_from[i]:
                return None                    # two constrained agents swap
            q_to[i] = v
            next_of[v] = i
        scores = None
        advice = self.guide(q_from) if self.guide is not None else None
        if advice is not None:
            # Probabilities: scores may be logits; softmax per agent (a constant shift changes nothing).
            raw = np.asarray(advice, dtype=np.float64)
            e = np.exp(raw - raw.max(axis=1, keepdims=True))
            scores = (e / e.sum(axis=1, keepdims=True)).tolist()

        def pibt(i: int) -> bool:
            here = q_from[i]
            cands = self._candidates(i, here, scores)
            swapper = self._swapper(i, cands[0], q_from, q_to, now_of)
            if swapper is not None:
                cands.reverse()                # step back first, so that the swapper can follow (below)
            for k_th, u in enumerate(cands):
                if u in next_of:
                    continue
                k = now_of.get(u)
                if k is not None and k != i and q_to[k] == here:
                    continue                   # swap with k
                q_to[i] = u
                next_of[u] = i
                if k is not None and k != i and q_to[k] is None and not pibt(k):
                    continue                   # k could not leave u: k stays there, try the next cell
                if k_th == 0 and swapper is not None and q_to[swapper] is None and here not in next_of:
                    q_to[swapper] = here       # pulled into the cell i left
                    next_of[here] = swapper
                return True
            q_to[i] = here                     # nowhere to go: stay (the caller's move into here fails)
            next_of[here] = i
            return False

        for i in order:
            if q_to[i] is None and not pibt(i):
                return None
        return q_to  # type: ignore[return-value]

    # -- swaps in corridors (LaCAM*'s PIBT with swap, IJCAI 2023) ------------------------------------------
    # Plain PIBT cannot let two agents facing each other in a corridor pass: the one pushed has nowhere to
    # go. When a swap is needed and a branching cell lies behind, the pusher instead steps back (its
    # candidates reversed) and pulls the other agent after it, until they reach the branch and pass.
    def _escapes(self, v: int, v_from: int, now_of: dict) -> tuple[int, Optional[int]]:
        """Neighbours of v an agent coming from v_from could go on to (not back, not a dead end held by an
        agent on its goal), and one of them."""
        adj, goals = self.moves, self.goals
        n, nxt = 0, None
        for u in adj[v][1:]:
            a = now_of.get(u)
            if u == v_from or (len(adj[u]) == 2 and a is not None and goals[a] == u):
                continue
            n, nxt = n + 1, u
        return n, nxt

    def _swap_required(self, pusher: int, puller: int, v_pusher: int, v_puller: int, now_of: dict) -> bool:
        d_push, d_pull = self.dist[pusher], self.dist[puller]
        while d_push[v_puller] < d_push[v_pusher]:
            n, nxt = self._escapes(v_puller, v_pusher, now_of)
            if n >= 2:
                return False               # a branch: they can pass there without a swap
            if n == 0:
                break
            v_pusher, v_puller = v_puller, nxt
        return d_pull[v_pusher] < d_pull[v_puller] and (d_push[v_pusher] == 0 or d_push[v_puller] < d_push[v_pusher])

    def _swap_possible(self, v_pusher: int, v_puller: int, now_of: dict) -> bool:
        origin = v_pusher
        while v_puller != origin:
            n, nxt = self._escapes(v_puller, v_pusher, now_of)
            if n >= 2:
                return True
            if n == 0:
                return False
            v_pusher, v_puller = v_puller, nxt
        return False

    def _swapper(self, i: int, best: int, q_from: list[int], q_to: list, now_of: dict) -> Optional[int]:
        """The agent i should swap with (pull behind it), or None."""
        here = q_from[i]
        if best == here:
            return None
        j = now_of.get(best)
        if (j is not None and q_to[j] is None and self._swap_required(i, j, here, best, now_of)
                and self._swap_possible(best, here, now_of)):
            return j                       # head-on in a corridor
        for u in self.moves[here][1:]:
            k = now_of.get(u)
            if k is None or best == q_from[k]:
                continue
            if self._swap_required(k, i, here, best, now_of) and self._swap_possible(best, here, now_of):
                return k                   # k behind i needs i out of its way: clear it
        return None

    # -- search -----------------------------------------------------------------------------------------
    def _order(self, node: _Node) -> list[int]:
        return sorted(range(self.n), key=lambda i: -node.priorities[i])

    def _child_priorities(self, parent: np.ndarray, config: Sequence[int]) -> np.ndarray:
        # As in LaCAM: an agent away from its goal gains priority each step, one on its goal drops back to
        # its (fractional) tie-break, so agents that wait longest move first.
        at_goal = np.fromiter((config[i] == self.goals[i] for i in range(self.n)), bool, self.n)
        return np.where(at_goal, parent - np.floor(parent), parent + 1.0).astype(np.float32)

    def _rewire(self, start: _Node, goal: Optional[_Node], open_: list) -> None:
        """Dijkstra from ``start`` over known successors: lower g where a cheaper route is now known."""
        stack = [start]
        while stack:
            a = stack.pop()
            qa = None
            for b in a.neighbors:
                if qa is None:
                    qa = _unpack(a.key)
                g = a.g + self._edge(qa, _unpack(b.key))
                if g < b.g:
                    b.g, b.f, b.parent = g, g + b.h, a
                    stack.append(b)
                    if goal is not None and b.f < goal.f:
                        open_.append(b)

    def _node_limit(self) -> int:
        return self.options.node_limit or max(1000, 20_000_000 // max(1, self.n))

    def solve(self) -> LaCAMResult:
        opts = self.options
        t0 = self.created
        deadline = t0 + opts.time_limit_s
        with _deep_recursion(self.n):
            result = self._search(t0, deadline, self._node_limit())
        if not (result.solved and opts.anytime and opts.refine_with == "lns"):
            return result
        if opts.scatter == "anytime":
            result = self.second_plan(result, t0, deadline)
        return self.refine(result, t0, deadline)

    def second_plan(self, first: LaCAMResult, t0: float, deadline: float) -> LaCAMResult:
        """``first``, or the cheapest plan of more searches within a third of the time left, when one costs
        less. Each completes a step by the best of ``monte_carlo`` PIBT runs; every other one prefers spread-out
        paths (a dense fleet gains from them, a maze may not). ``stats["scatter"]`` lists what each found
        (``second_socs``, None for a search cut short) and ``second_soc``, the least."""
        opts, now = self.options, time.perf_counter()
        if first.soc <= self._h(self.starts) or not opts.second_searches:
            return first                   # optimal already (or not asked for)
        stop = now + (deadline - now) / 3
        self._scatter(stop)
        spread, socs = self.scatter, []
        best = first
        self._use_best_of(opts.monte_carlo)
        while len(socs) < opts.second_searches and time.perf_counter() < stop:
            self._prefer(spread if len(socs) % 2 == 0 else None)
            with _deep_recursion(self.n):
                found = self._search(t0, stop, self._node_limit())
            socs.append(found.soc if found.solved else None)
            if found.solved and found.soc < best.soc:
                best = found
        self._generator = self._generate
        self._prefer(spread)
        done = [s for s in socs if s is not None]
        self.scatter_stats.update(second_socs=socs, second_soc=min(done) if done else None, first_soc=first.soc,
                                  second_s=time.perf_counter() - now)
        if best is not first:
            best.first_solution_s, best.first_soc = first.first_solution_s, first.first_soc
        return best

    def _prefer(self, next_cells: Optional[list[dict[int, int]]]) -> None:
        """PIBT puts each agent's next cell on these paths first (None: distance alone)."""
        self.scatter = next_cells
        if self._best_native is not None:
            self._best_native.prefer(self._scatter_paths if next_cells is not None else [])

    def _search(self, t0: float, deadline: float, node_limit: int) -> LaCAMResult:
        opts, n = self.options, self.n
        goal_key = _pack(self.goals)
        if any(self.dist[i][s] >= _UNREACHABLE for i, s in enumerate(self.starts)):
            return self._result("infeasible", None, t0, None, None, 0)
        big = max(1, max(self.dist[i][s] for i, s in enumerate(self.starts)) + 1)
        init_prio = np.array([self.dist[i][s] / big for i, s in enumerate(self.starts)], dtype=np.float32)
        root = _Node(_pack(self.starts), None, 0, self._h(self.starts), init_prio)
        explored: dict[bytes, _Node] = {root.key: root}
        closest, closest_s = root, 0.0
        self.nodes_generated = 1
        open_: list[_Node] = [root]
        goal: Optional[_Node] = None
        first_s = first_soc = None
        # LaCAM* lowers the sum of loss; the plan kept is the one of least sum of costs among those found.
        best: Optional[list[list[int]]] = None
        best_soc = best_loss = _UNREACHABLE
        iterations = 0
        status = None
        while open_:
            iterations += 1
            if (iterations & 63) == 0 and time.perf_counter() > deadline:
                status = "time_limit"
                break
            if goal is not None and opts.restart_rate and self.rng.random() < opts.restart_rate:
                open_.append(root)
            node = open_[-1]
            if goal is None and node.key == goal_key:
                goal = node
                first_s = time.perf_counter() - t0
                best = self._configs(goal)
                first_soc = best_soc = self._soc(best)
                best_loss = goal.g
                if not opts.anytime or opts.refine_with == "lns":
                    break
            if goal is not None and node.f >= goal.f:
                open_.pop()
                continue
            if not node.tree:
                open_.pop()
                continue
            c = node.tree.popleft()
            order = self._order(node)
            q_from = _unpack(node.key)
            if c.depth < n:
                i = order[c.depth]
                cells = list(self.moves[q_from[i]])
                self.rng.shuffle(cells)
                who = c.who + (i,)
                for v in cells:
                    node.tree.append(_Constraint(who, c.where + (v,)))
            q_to = self._generator(q_from, c, order)
            if q_to is None:
                continue
            key = _pack(q_to)
            known = explored.get(key)
            if known is not None:
                node.neighbors.add(known)
                open_.append(known)
                self._rewire(node, goal, open_)
                if goal is not None and goal.g < best_loss:
                    best_loss = goal.g
                    configs = self._configs(goal)
                    soc = self._soc(configs)
                    if soc < best_soc:
                        best, best_soc = configs, soc
                continue
            if len(explored) >= node_limit:
                status = "node_limit"
                break
            child = _Node(key, node, node.g + self._edge(q_from, q_to), self._h(q_to),
                          self._child_priorities(node.priorities, q_to))
            node.neighbors.add(child)
            explored[key] = child
            self.nodes_generated += 1
            open_.append(child)
            if child.h < closest.h:
                closest, closest_s = child, time.perf_counter() - t0
        self.closest = _unpack(closest.key)
        self.closest_stats = {"h": closest.h, "seconds": closest_s,
                              "away": sum(1 for v, g in zip(self.closest, self.goals) if v != g)}
        if best is not None and opts.anytime and opts.refine_with == "lns":
            # The first plan as it is; solve() refines it.
            return self._result("solved", None, t0, first_s, first_soc, iterations, False, len(explored),
                                None, self._paths(best))
        if best is not None:
            # Out of nodes with a solution in hand: every plan of a lower sum of loss was ruled out.
            optimal = not open_ and status is None and opts.anytime
            return self._result("solved", best, t0, first_s, first_soc, iterations, optimal, len(explored),
                                best_loss)
        return self._result(status or "infeasible", None, t0, None, None, iterations, False, len(explored))

    def refine(self, result: LaCAMResult, t0: float, deadline: float) -> LaCAMResult:
        """``result``'s plan refined by LNS (core/lns.py) until ``deadline`` (time.perf_counter()); its first
        solution figures are kept, the time counts from ``t0``, ``stats["lns"]`` says what the refinement did."""
        from .lns import refine

        opts, grid = self.options, self.instance.grid
        ids = [[grid.index(c) for c in p] for p in result.paths]
        size = opts.lns_neighbourhood or self.lns_size()
        paths, lns = refine(grid, self.goals, self._dists_for_native(), ids, deadline, self.rng.getrandbits(64),
                            size, opts.lns_rounds, opts.lns_neighbourhoods,
                            opts.lns_native, opts.lns_replanner)
        # (The sum of loss is LaCAM*'s figure; the refined plan is judged by its sum of costs alone.)
        out = self._result("solved", None, t0, result.first_solution_s, result.first_soc, result.iterations,
                           False, result.stats.get("configurations_kept", 0), None, paths)
        out.stats["lns"] = {"rounds": lns.rounds, "improved": lns.improved, "failed": lns.failed,
                            "history": lns.history, "native": lns.native, "chosen": lns.chosen, "gains": lns.gains,
                            "size": size, "replanner": opts.lns_replanner}
        return out

    def lns_size(self) -> int:
        """Robots per LNS round when none is asked for: DENSE_NEIGHBOURHOOD where the fleet takes DENSE_FLEET of
        the free cells or more, else LNS_NEIGHBOURHOOD."""
        free = len(self.instance.grid.free_cells())
        return DENSE_NEIGHBOURHOOD if self.n >= DENSE_FLEET * free else LNS_NEIGHBOURHOOD

    # -- plans ------------------------------------------------------------------------------------------
    @staticmethod
    def _configs(goal: _Node) -> list[list[int]]:
        out = []
        node: Optional[_Node] = goal
        while node is not None:
            out.append(_unpack(node.key))
            node = node.parent
        return out[::-1]

    def _paths(self, configs: list[list[int]]) -> list[list[int]]:
        paths = []
        for i, g in enumerate(self.goals):
            last = len(configs) - 1
            while last > 0 and configs[last - 1][i] == g:
                last -= 1                      # resting on its goal from here on: the path ends
            paths.append([configs[t][i] for t in range(last + 1)])
        return paths

    def _soc(self, configs: list[list[int]]) -> int:
        return sum(len(p) - 1 for p in self._paths(configs))

    def _result(self, status: str, configs: Optional[list[list[int]]], t0: float, first_s, first_soc,
                iterations: int, optimal: bool = False, kept: int = 0, loss: Optional[int] = None,
                ids: Optional[list[list[int]]] = None) -> LaCAMResult:
        paths = soc = makespan = None
        if configs is not None:
            ids = self._paths(configs)
        if ids is not None:
            cell = self.instance.grid.cell
            paths = [[cell(v) for v in p] for p in ids]
            soc = sum(len(p) - 1 for p in ids)
            makespan = max(len(p) - 1 for p in ids)
        return LaCAMResult(solved=ids is not None, status=status, paths=paths, soc=soc, makespan=makespan,
                           runtime_s=time.perf_counter() - t0, first_solution_s=first_s, first_soc=first_soc,
                           optimal=optimal, nodes_generated=self.nodes_generated, iterations=iterations,
                           stats={"configurations_kept": kept, "sum_of_loss": loss, "scatter": self.scatter_stats,
                                  "closest": self.closest_stats})


def solve_lacam(instance: MAPFInstance, options: LaCAMOptions | None = None, guide: Optional[Guide] = None,
                distances: Optional[Callable[[Cell], list[int]]] = None, **overrides) -> LaCAMResult:
    """Plan with LaCAM*; ``overrides`` replace fields of ``options`` (``time_limit_s=2``, ``anytime=False``)."""
    from dataclasses import replace

    options = replace(options or LaCAMOptions(), **overrides)
    return LaCAM(instance, options, guide, distances).solve()
