"""The temporal plan graph: an edge for every shared cell in plan order, the strict release rule, rotations as
groups, refused moves, and execution to the end under random holds on CBS and LaCAM* plans (no deadlock)."""

import functools

import numpy as np
import pytest

from llm_nar_ros.core.cbs import CBSOptions, solve_cbs
from llm_nar_ros.core.delays import DelayModel, DelaySpec
from llm_nar_ros.core.errors import MapError, PlanError
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.instance import random_grid, random_instance
from llm_nar_ros.core.lacam import LaCAMOptions, solve_lacam
from llm_nar_ros.core.tpg import Edge, TemporalPlanGraph, Visit, finish_times
from llm_nar_ros.eval.episodes import transition_violations

# A 2 x 2 block turning once clockwise in one step: legal in the paper's env (no vertex, no swap conflict).
ROTATION = [[(0, 0), (0, 1), (0, 1)], [(0, 1), (1, 1)], [(1, 1), (1, 0), (1, 0), (2, 0)], [(1, 0), (0, 0)]]


def expected_edges(paths) -> set:
    """By brute force over plan times: (j, m) -> (i, k) whenever j's visit m of i's visit k's cell came first."""
    visits = []
    for p in paths:
        v = [(tuple(p[0]), 0)]
        for t in range(1, len(p)):
            if tuple(p[t]) != v[-1][0]:
                v.append((tuple(p[t]), t))
        visits.append(v)
    out = set()
    for i, vi in enumerate(visits):
        for k, (cell, t_in) in enumerate(vi):
            for j, vj in enumerate(visits):
                for m, (cell_j, t_j) in enumerate(vj):
                    if j != i and k > 0 and cell_j == cell and t_j < t_in:
                        out.add(Edge(Visit(j, m), Visit(i, k)))
    return out


@functools.lru_cache(maxsize=None)
def plans() -> list[tuple[str, GridMap, list]]:
    """CBS and LaCAM* plans of dense random instances (followers are common there), plus the rotation."""
    out = [("rotation", GridMap.empty(3, 2), ROTATION)]
    for seed in range(24):
        rng = np.random.default_rng(seed)
        try:
            inst = random_instance(random_grid(7, 0.15, rng), int(rng.integers(6, 14)), rng, source=f"s{seed}")
        except MapError:
            continue
        lacam = solve_lacam(inst, LaCAMOptions(time_limit_s=5.0, anytime=False, seed=seed))
        if lacam.solved:
            out.append((f"lacam-{seed}", inst.grid, lacam.paths))
        if seed < 8:
            cbs = solve_cbs(inst, CBSOptions(time_limit_s=5.0))
            if cbs.solved:
                out.append((f"cbs-{seed}", inst.grid, cbs.paths))
    return out


def test_an_edge_for_every_shared_cell_in_plan_order():
    assert len(plans()) > 20
    shared = 0
    for name, _, paths in plans():
        g = TemporalPlanGraph.from_paths(paths)
        assert set(g.edges) == expected_edges(paths), name
        assert len(g.edges) == len(set(g.edges)), name
        for e in g.edges:   # in plan order: the earlier visit entered first
            assert g.enter[e.earlier.robot][e.earlier.index] < g.enter[e.later.robot][e.later.index]
        shared += len(g.edges)
    assert shared > 100


def test_a_follower_waits_until_the_leader_has_left():
    # robot 0 leads east along a row, robot 1 follows one cell behind (moves into 0's cell every step)
    paths = [[(1, 0), (2, 0), (3, 0)], [(0, 0), (1, 0), (2, 0)]]
    g = TemporalPlanGraph.from_paths(paths)
    assert g.visits == [[(1, 0), (2, 0), (3, 0)], [(0, 0), (1, 0), (2, 0)]]
    assert set(g.edges) == {Edge(Visit(0, 0), Visit(1, 1)), Edge(Visit(0, 1), Visit(1, 2))}
    assert g.ready(0) and not g.ready(1)
    assert g.blockers(1) == [0] and g.blockers(0) == []
    assert g.ready_groups() == [[0]]
    with pytest.raises(PlanError, match=r"robot 1 entered \(1, 0\) before robots \[0\]"):
        g.advance(1)
    g.advance(0)   # the leader reached (2, 0): (1, 0) is free, and nobody visits (3, 0) before it
    assert g.ready_groups() == [[0], [1]]


def test_progress_rules_and_the_end_of_a_window():
    paths = [[(1, 0), (2, 0), (3, 0)], [(0, 0), (1, 0), (2, 0)]]
    g = TemporalPlanGraph.from_paths(paths)
    g.advance(0)
    assert g.ready(0), "nobody visits (3, 0) before robot 0"
    g.advance(1)
    assert g.blockers(1) == [0]          # (2, 0): robot 0 is still there
    g.advance(0)
    assert g.next_cell(0) is None and not g.ready(0) and g.blockers(0) == []
    with pytest.raises(PlanError, match="past the end"):
        g.advance(0)
    g.advance(1)
    assert g.done and g.executed_moves == g.total_moves == 4


def test_a_rotation_is_one_group_that_moves_together():
    g = TemporalPlanGraph.from_paths(ROTATION)
    assert g.groups == [[Visit(0, 1), Visit(1, 1), Visit(2, 1), Visit(3, 1)]]
    for i in range(4):
        assert g.ready(i) and g.blockers(i) == []
    assert g.ready_groups() == [[0, 1, 2, 3]]
    for i in (2, 0, 3, 1):   # the executor lands the group's moves one by one in the same tick
        g.advance(i)
    assert g.ready_groups() == [[2]]     # robot 2 goes on east; the others are at their ends
    g.advance(2)
    assert g.done


def test_a_rotation_waits_for_a_late_member():
    # robot 2 reaches the block one step late (from (2, 1)); the block turns once it is in place
    paths = [[(0, 0), (0, 0), (0, 1)], [(0, 1), (0, 1), (1, 1)], [(2, 1), (1, 1), (1, 0)], [(1, 0), (1, 0), (0, 0)]]
    g = TemporalPlanGraph.from_paths(paths)
    assert len(g.groups) == 1 and {v.robot for v in g.groups[0]} == {0, 1, 2, 3}
    assert g.ready_groups() == [[2]]
    assert g.blockers(0) == g.blockers(1) == g.blockers(3) == [2]
    with pytest.raises(PlanError, match=r"robot 0 entered \(0, 1\) before robots \[2\]"):
        g.advance(0)
    g.advance(2)
    assert g.ready_groups() == [[0, 1, 2, 3]]


def test_invalid_plans_are_refused():
    with pytest.raises(PlanError, match="robots 0 and 1 swap"):
        TemporalPlanGraph.from_paths([[(0, 0), (1, 0)], [(1, 0), (0, 0)]])
    with pytest.raises(PlanError, match=r"robots 0 and 1 both at \(1, 0\) at plan time 1"):
        TemporalPlanGraph.from_paths([[(0, 0), (1, 0)], [(2, 0), (1, 0)]])
    with pytest.raises(PlanError, match="robot 0: jumps"):
        TemporalPlanGraph.from_paths([[(0, 0), (2, 0)]])
    with pytest.raises(PlanError, match=r"both at \(1, 0\) at plan time 2"):   # 1 parks where 0 passes later
        TemporalPlanGraph.from_paths([[(0, 0), (0, 0), (1, 0), (2, 0)], [(1, 1), (1, 0)]])


def execute(grid: GridMap, paths, seed: int, rate: float) -> tuple[int, int]:
    """Run the TPG of ``paths`` tick by tick under random holds: every ready, unheld group moves (one tick).
    Returns (ticks, rotation groups moved); asserts every tick legal and the end reached."""
    g = TemporalPlanGraph.from_paths(paths)
    holds = DelayModel(len(paths), DelaySpec(rate, 1, 6), seed, integer=True)
    positions = [g.cell(i) for i in range(len(paths))]
    ticks = rotations = 0
    while not g.done:
        ticks += 1
        assert ticks < 2000, f"no progress: blockers {[g.blockers(i) for i in range(len(paths))]}"
        holds.advance(1)
        after = list(positions)
        for group in g.ready_groups():
            if any(holds.held(i) for i in group):
                continue
            rotations += len(group) > 1
            for i in group:
                after[i] = g.next_cell(i)
                g.advance(i)
        assert transition_violations(grid, positions, after) == [], ticks
        positions = after
    assert positions == [tuple(p[-1]) for p in paths]
    return ticks, rotations


def test_no_deadlock_under_random_holds():
    rotations = 0
    for _, grid, paths in plans():
        for seed in range(6):
            _, turned = execute(grid, paths, seed, rate=0.15 if seed else 0.0)
            rotations += turned
    assert rotations >= 6        # the hand-made rotation at least, under every seed
    # LaCAM* turns blocks too: the random plans have rotations of their own
    assert sum(bool(TemporalPlanGraph.from_paths(p).groups) for n, _, p in plans() if n != "rotation") >= 3


def test_without_holds_no_robot_is_late_unless_it_follows():
    """Without following (entering a cell in the step it is left) every visit lands no later than its plan
    time; each move takes a tick in any case."""
    for name, grid, paths in plans():
        g = TemporalPlanGraph.from_paths(paths)
        follows = any(g.enter[e.later.robot][e.later.index] == g.enter[e.earlier.robot][e.earlier.index + 1]
                      for e in g.edges)
        ticks, _ = execute(grid, paths, 0, rate=0.0)
        assert ticks >= max(len(v) - 1 for v in g.visits), name
        if not follows:
            assert ticks <= max(g.enter[i][-1] for i in range(len(paths))), name


def execute_released(paths, seed: int, rate: float, substeps: int = 6, release: int = 5) -> int:
    """The release-on-leaving rule on the graph: a move takes ``substeps`` sub-ticks, the robot is advanced in
    the graph (its source released for the others) after ``release`` of them and stays busy until it arrives.
    Asserts that no cell is ever held by two robots (a mover holds its source until its release point, and its
    target from its start), and that the end is reached. Returns the sub-ticks run."""
    g = TemporalPlanGraph.from_paths(paths)
    holds = DelayModel(len(paths), DelaySpec(rate, 1, 6), seed, integer=True)
    moves: dict[int, list] = {}          # robot -> [sub-ticks done, source, target, group]
    sub = 0
    while not g.done or moves:
        assert sub < 20000, f"no progress: blockers {[g.blockers(i) for i in range(len(paths))]}"
        if sub % substeps == 0:
            holds.advance(1)
        for group in g.ready_groups():
            if any(i in moves or holds.held(i) for i in group):
                continue
            for i in group:
                moves[i] = [0, g.cell(i), g.next_cell(i), group]
        for i, m in moves.items():
            m[0] += not holds.held(i)
        for i, m in list(moves.items()):
            if m[1] is not None and all(moves[j][0] >= release for j in m[3]):
                for j in m[3]:
                    g.advance(j)
                    moves[j][1] = None          # released: it holds only its target now
            if m[1] is None and m[0] >= substeps:
                del moves[i]
        held: dict = {}
        for i in range(len(paths)):
            cells = {g.cell(i)} | ({moves[i][1]} if i in moves and moves[i][1] is not None else set())
            for c in cells:
                j = held.get(c)
                assert j is None or (i in moves and j in moves[i][3]), (sub, i, j, c)
                held[c] = i
        sub += 1
    assert [g.cell(i) for i in range(len(paths))] == [tuple(p[-1]) for p in paths]
    return sub


def test_release_on_leaving_never_deadlocks_nor_shares_a_cell():
    """Every plan of the corpus, released 5/6 through each move (the robot busy until it arrives), under random
    holds: nobody holds a cell another robot holds, and the end is reached."""
    for _, _, paths in plans():
        for seed in range(4):
            execute_released(paths, seed, rate=0.15 if seed else 0.0)


def test_a_follower_starts_once_the_leader_is_past_its_release_point():
    # 1 follows 0 along a row for two steps: it starts its first move 5 sub-ticks after 0 (not 6, on arrival)
    paths = [[(1, 0), (2, 0), (3, 0)], [(0, 0), (1, 0), (2, 0)]]
    assert execute_released(paths, 0, 0.0) == 6 + 5 + 6      # 0's two moves end at 12, 1's at 5 + 12
    assert execute_released(paths, 0, 0.0, release=6) == 6 + 6 + 6   # release on arrival: a move time later


def test_finish_times_are_the_sub_ticks_an_execution_without_holds_takes():
    """The critical paths through the graph (moves of 6 sub-ticks released after 5) give exactly the finish of
    executing the plan, rotations and followers included, for every plan of the corpus."""
    for name, _, paths in plans():
        g = TemporalPlanGraph.from_paths(paths)
        n = len(paths)
        assert max(finish_times(g, [0] * n, [6] * n, [5] * n)) == execute_released(paths, 0, 0.0), name
        assert max(finish_times(g, [0] * n, [6] * n, [6] * n)) == execute_released(paths, 0, 0.0, release=6), name


def test_finish_times_of_a_late_leader_a_move_in_flight_and_a_robot_done():
    paths = [[(1, 0), (2, 0), (3, 0)], [(0, 0), (1, 0), (2, 0)], [(5, 5)]]
    g = TemporalPlanGraph.from_paths(paths)
    # the leader may start at 7: its moves start at 7 and 13; the follower enters (1, 0) once the leader is 5
    # into its first move (12, arriving 18) and (2, 0) once it is 5 into its second (18); robot 2 has no move
    assert finish_times(g, [7, 0, 4], [6, 6, 6], [5, 5, 5]) == [19, 24, 4]
    # the leader's first move started 2 sub-ticks ago: it releases at 3, arrives at 4; a slower follower (8)
    assert finish_times(g, [0, 0, 0], [6, 8, 6], [5, 7, 5], started=[-2, None, None]) == [10, 3 + 8 + 8, 0]
    g.advance(0)   # the leader has reached (2, 0): the follower may enter (1, 0) now
    assert finish_times(g, [0, 0, 0], [6, 6, 6], [5, 5, 5]) == [6, 12, 0]   # two moves of its own
