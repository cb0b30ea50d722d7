"""A temporal plan graph (TPG): a joint plan executed without lockstep, each robot waiting only on its own
dependencies (Hönig et al., RA-L 2019; LoRR 2026's executor).

``TemporalPlanGraph.from_paths(paths)`` takes one cell path per robot (``paths[i][t]``: robot i's cell at plan
time t, t = 0 where it stands now; a short path stays at its end). Each robot's *visits* are its path with
consecutive repeats merged; visit k of robot i occupies its cell over plan times ``[enter, leave]``. Whenever
another robot j visits the same cell earlier in the plan (its visit m entered before i's visit k), there is an
edge (j, m) -> (i, k): robot i may ENTER visit k only once robot j has REACHED its visit m + 1 (has left the
cell). The release is strict, so a robot never moves into a cell that is occupied or being left.

Following in one plan step is legal in the paper's environment, so a valid plan may move robots round a cycle
in one step (a rotation); their visits then wait on each other, a cycle in the graph. Every such cycle is made
of visits entered at one plan time (an edge never goes back in time and a robot's own visits go forward), so
the strongly connected components of the edges between visits entered at the same time are exactly the
rotations; each becomes a *group* that moves together. Every other part of the graph of a valid plan is
acyclic, so some robot or group can always move: execution never deadlocks.

The graph knows nothing about time or motion: the executor asks ``ready_groups()``, moves robots, and calls
``advance(i)`` when robot i has reached its next cell (refused with ``PlanError`` if it was not allowed to).
"""

from __future__ import annotations

from typing import NamedTuple, Optional, Sequence

from .errors import PlanError
from .grid import Cell


class Visit(NamedTuple):
    robot: int
    index: int          # position in the robot's visits (0: where it stands now)


class Edge(NamedTuple):
    """``earlier`` visited the cell of ``later`` first: ``later`` is entered once ``earlier``'s robot has
    reached its next visit."""

    earlier: Visit
    later: Visit


def path_visits(path: Sequence[Cell]) -> tuple[list[Cell], list[int]]:
    """(cells with consecutive repeats merged, the plan time each is entered)."""
    cells, enter = [tuple(path[0])], [0]
    for t in range(1, len(path)):
        c = tuple(path[t])
        if c != cells[-1]:
            cells.append(c)
            enter.append(t)
    return cells, enter


def check_paths(paths: Sequence[Sequence[Cell]]) -> None:
    """PlanError naming the robot and time of an empty path, a jump, a vertex conflict or a swap."""
    if not paths:
        return
    for i, p in enumerate(paths):
        if not len(p):
            raise PlanError(f"robot {i}: empty path")
        for t in range(1, len(p)):
            (ax, ay), (bx, by) = p[t - 1], p[t]
            if abs(ax - bx) + abs(ay - by) > 1:
                raise PlanError(f"robot {i}: jumps from {tuple(p[t - 1])} to {tuple(p[t])} at plan time {t}")
    horizon = max(len(p) for p in paths)
    before = [tuple(p[0]) for p in paths]
    for t in range(horizon):
        now = [tuple(p[min(t, len(p) - 1)]) for p in paths]
        seen: dict[Cell, int] = {}
        for i, c in enumerate(now):
            if c in seen:
                raise PlanError(f"robots {seen[c]} and {i} both at {c} at plan time {t}")
            seen[c] = i
        if t:
            origin = {c: i for i, c in enumerate(before)}
            for i, (a, b) in enumerate(zip(before, now)):
                j = origin.get(b)
                if a != b and j is not None and j != i and now[j] == a:
                    raise PlanError(f"robots {i} and {j} swap {a} and {b} at plan time {t}")
        before = now


def _strong_components(nodes: Sequence[Visit], succ: dict[Visit, list[Visit]]) -> list[list[Visit]]:
    """Tarjan's strongly connected components of size > 1 (iterative: rotations may chain)."""
    index: dict[Visit, int] = {}
    low: dict[Visit, int] = {}
    on_stack: set[Visit] = set()
    stack: list[Visit] = []
    out: list[list[Visit]] = []
    counter = 0
    for root in nodes:
        if root in index:
            continue
        work = [(root, iter(succ.get(root, ())))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(succ.get(w, ()))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


class TemporalPlanGraph:
    """The TPG of one plan window and each robot's progress in it (``progress[i]``: the visit it has reached)."""

    def __init__(self, visits: list[list[Cell]], enter: list[list[int]], needs: list[list[list[Visit]]],
                 edges: list[Edge], groups: list[list[Visit]]):
        self.visits = visits                  # [robot][visit] -> cell
        self.enter = enter                    # [robot][visit] -> plan time it is entered
        self._needs = needs                   # [robot][visit] -> visits (robot, index) that must be reached first
        self.edges = edges
        self.groups = groups                  # rotations: visits that move together (each of another robot)
        self._group_of: dict[Visit, int] = {v: g for g, members in enumerate(groups) for v in members}
        self.progress: list[int] = [0] * len(visits)

    @classmethod
    def from_paths(cls, paths: Sequence[Sequence[Cell]]) -> "TemporalPlanGraph":
        check_paths(paths)
        visits, enter = [], []
        for p in paths:
            cells, times = path_visits(p)
            visits.append(cells)
            enter.append(times)
        by_cell: dict[Cell, list[tuple[int, Visit]]] = {}
        for i, cells in enumerate(visits):
            for k, c in enumerate(cells):
                by_cell.setdefault(c, []).append((enter[i][k], Visit(i, k)))
        needs: list[list[list[Visit]]] = [[[] for _ in cells] for cells in visits]
        edges: list[Edge] = []
        same_time: dict[Visit, list[Visit]] = {}   # needed visit -> visits entered at its time that need it
        for seq in by_cell.values():
            seq.sort()
            for a, (t_later, later) in enumerate(seq):
                for _, earlier in seq[:a]:
                    if earlier.robot == later.robot or later.index == 0:
                        continue   # a robot's own visits are ordered by its path; visit 0 is where it stands
                    edges.append(Edge(earlier, later))
                    reached = Visit(earlier.robot, earlier.index + 1)   # exists: the plan has no vertex conflict
                    needs[later.robot][later.index].append(reached)
                    if enter[reached.robot][reached.index] == t_later:   # left the cell as `later` entered
                        same_time.setdefault(reached, []).append(later)
        groups = _strong_components(sorted(same_time), same_time)
        return cls(visits, enter, needs, edges, groups)

    # -- queries -----------------------------------------------------------------------------------
    @property
    def num_robots(self) -> int:
        return len(self.visits)

    def cell(self, i: int) -> Cell:
        return self.visits[i][self.progress[i]]

    def next_cell(self, i: int) -> Optional[Cell]:
        """Robot i's next cell; None at the end of its window."""
        k = self.progress[i] + 1
        return self.visits[i][k] if k < len(self.visits[i]) else None

    def _group(self, i: int) -> Optional[list[Visit]]:
        """The visits that move with robot i's next one (itself alone outside a rotation); None at its end."""
        k = self.progress[i] + 1
        if k >= len(self.visits[i]):
            return None
        g = self._group_of.get(Visit(i, k))
        return [Visit(i, k)] if g is None else self.groups[g]

    def blockers(self, i: int) -> list[int]:
        """The robots robot i waits for before its next move (empty: it may move, or it is at its end)."""
        members = self._group(i)
        if members is None:
            return []
        inside = set(members)
        waits = set()
        for v in members:
            if self.progress[v.robot] < v.index - 1:
                waits.add(v.robot)      # a member of its rotation is not there yet
            for need in self._needs[v.robot][v.index]:
                if need not in inside and self.progress[need.robot] < need.index:
                    waits.add(need.robot)
        waits.discard(i)
        return sorted(waits)

    def ready(self, i: int) -> bool:
        """Robot i may start its next move now (with its rotation group, if it has one)."""
        return self.next_cell(i) is not None and not self.blockers(i)

    def ready_groups(self) -> list[list[int]]:
        """The robots that may move now, as groups: ``[i]``, or a rotation's robots (which move together)."""
        out, taken = [], set()
        for i in range(self.num_robots):
            if i in taken or not self.ready(i):
                continue
            robots = sorted(v.robot for v in self._group(i) if self.progress[v.robot] == v.index - 1)
            taken.update(robots)
            out.append(robots)
        return out

    def advance(self, i: int) -> None:
        """Robot i has reached its next cell. PlanError if it was not allowed to move there."""
        nxt = self.next_cell(i)
        if nxt is None:
            raise PlanError(f"robot {i} advanced past the end of its window at {self.cell(i)}")
        if not self.ready(i):
            raise PlanError(f"robot {i} entered {nxt} before robots {self.blockers(i)} left it or got in place")
        self.progress[i] += 1

    @property
    def executed_moves(self) -> int:
        return sum(self.progress)

    @property
    def total_moves(self) -> int:
        return sum(len(v) - 1 for v in self.visits)

    @property
    def done(self) -> bool:
        return all(p == len(v) - 1 for p, v in zip(self.progress, self.visits))


def finish_times(graph: TemporalPlanGraph, free_at: Sequence[float], duration: Sequence[float],
                 release: Sequence[float], started: Optional[Sequence[Optional[float]]] = None) -> list[float]:
    """When each robot would reach the end of its window if nothing more went wrong (the graph's critical paths).

    ``free_at[i]``: the earliest time robot i may start its next move (0: now; later for a robot held or still
    arriving). ``duration[i]``: its move time; ``release[i]``: how far into a move it frees its source cell.
    ``started[i]``: the time its next move already started (a move in flight, not yet released), else None.
    A robot at the end of its window finishes at ``free_at[i]``."""
    n = graph.num_robots
    started = started if started is not None else [None] * n
    start: dict[Visit, float] = {}
    layers: dict[int, list[Visit]] = {}
    for i in range(n):
        for k in range(graph.progress[i] + 1, len(graph.visits[i])):
            layers.setdefault(graph.enter[i][k], []).append(Visit(i, k))
    neg = float("-inf")

    def reached(v: Visit) -> Optional[float]:
        """When robot v.robot reaches visit v.index (frees the one before); None while not known yet."""
        if v.index <= graph.progress[v.robot]:
            return neg
        s = start.get(v)
        return None if s is None else s + release[v.robot]

    for t in sorted(layers):
        todo = layers[t]
        while todo:
            later = []
            for v in todo:
                i, k = v
                gi = graph._group_of.get(v)
                members = graph.groups[gi] if gi is not None else [v]
                inside = set(members)
                best, known = neg, True
                for m in members:
                    r, q = m
                    if q == graph.progress[r] + 1:
                        s0 = started[r]
                        if s0 is not None:
                            best = max(best, s0)
                            continue
                        best = max(best, free_at[r])
                    else:
                        prev = start.get(Visit(r, q - 1))
                        if prev is None:
                            known = False
                            break
                        best = max(best, prev + duration[r])
                    for need in graph._needs[r][q]:
                        if need in inside:
                            continue
                        at = reached(need)
                        if at is None:
                            known = False
                            break
                        best = max(best, at)
                    if not known:
                        break
                if not known:
                    later.append(v)
                    continue
                for m in members:
                    start[m] = best
            if len(later) == len(todo):
                raise PlanError(f"finish_times: visits entered at plan time {t} wait on each other")
            todo = later
    out = []
    for i in range(n):
        last = len(graph.visits[i]) - 1
        out.append(free_at[i] if last <= graph.progress[i] else start[Visit(i, last)] + duration[i])
    return out
