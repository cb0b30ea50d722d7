"""core/lns.py: the two replanners (space-time A* and SIPP: around others, within a cost bound, the same costs),
its neighbourhoods, and the compiled core against the Python: the same plan, round for round, on maps of every
kind, with either replanner."""

import random

import pytest

from llm_nar_ros.core import lns
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.instance import generate_instance
from llm_nar_ros.core.lacam import LaCAM, LaCAMOptions, solve_lacam
from llm_nar_ros.core.plan import check_plan, lower_bound

NO_LIMIT = float("inf")


def first_plan(inst):
    """A LaCAM* first plan in cell ids, and the goals and distance lists LaCAM* hands the refinement."""
    r = solve_lacam(inst, time_limit_s=600.0, anytime=False)
    grid, search = inst.grid, LaCAM(inst, LaCAMOptions())
    return [[grid.index(c) for c in p] for p in r.paths], search.goals, search.dist


REPLANNERS = [lns.space_time_astar, lns.safe_interval_astar]


@pytest.mark.parametrize("replan", REPLANNERS)
def test_replans_around_everyone_else(replan):
    # A 3x1 corridor with a bay above its middle: the other agent sits in the middle until t = 2.
    grid = GridMap.from_rows([".@.@", "...."])
    res = lns._Reservations(grid.width * grid.height)
    other = [grid.index((1, 0))] * 3 + [grid.index((1, 1))]      # waits, then steps up into the bay
    res.add(1, other)
    dist = grid.distance_list((3, 0))
    path = replan(grid.adjacency(), dist, grid.index((0, 0)), grid.index((3, 0)), res, horizon=20)
    cells = [grid.cell(v) for v in path]
    assert cells[0] == (0, 0) and cells[-1] == (3, 0)
    for t, c in enumerate(cells):       # never where the other is, never through it
        assert c != grid.cell(other[min(t, len(other) - 1)])
    assert len(path) - 1 == 5           # waits two steps for the middle to clear (3 moves + 2 waits)
    # The bound is the cost to beat: at 5 the same path, below it none.
    assert replan(grid.adjacency(), dist, grid.index((0, 0)), grid.index((3, 0)), res, horizon=20, bound=5) == path
    assert replan(grid.adjacency(), dist, grid.index((0, 0)), grid.index((3, 0)), res, horizon=20, bound=4) is None


@pytest.mark.parametrize("replan", REPLANNERS)
def test_an_agent_rests_on_its_goal_only_after_the_last_visit_of_another(replan):
    grid = GridMap.from_rows(["...."])
    res = lns._Reservations(grid.width)
    res.add(1, [3, 3, 2, 2, 2, 2, 2, 1, 0])      # passes through cell 1 at t = 7, then rests on 0
    path = replan(grid.adjacency(), grid.distance_list((1, 0)), 2, 1, res, horizon=40)
    assert path is None                          # it would have to cross the other: impossible on a line
    res = lns._Reservations(grid.width)
    res.add(1, [1, 1, 1, 1, 2, 3])               # leaves cell 1 at t = 4
    path = replan(grid.adjacency(), grid.distance_list((1, 0)), 0, 1, res, horizon=40)
    assert path == [0, 0, 0, 0, 1]               # waits, then follows it in once cell 1 is free for good


@pytest.mark.parametrize("replan", REPLANNERS)
def test_no_path_onto_a_goal_another_robot_rests_on(replan):
    """A goal another robot rests on forever: no path, bounded or not (bounded, the search ends once every node
    within the cost to beat is tried, which is what makes a round that cannot pay cheap)."""
    grid = GridMap.from_rows(["." * 30] * 30)
    res = lns._Reservations(grid.width * grid.height)
    res.add(1, [grid.index((29, 29))])
    dist = grid.distance_list((29, 29))
    adj = grid.adjacency()
    budget = 20_000
    assert replan(adj, dist, 0, grid.index((29, 29)), res, horizon=200, budget=budget) is None
    assert replan(adj, dist, 0, grid.index((29, 29)), res, horizon=200, budget=budget, bound=60) is None


def test_a_cells_safe_intervals_follow_its_reservations():
    """Free between visits, never from a robot's rest on, and again once a path is taken away."""
    res = lns._Reservations(6)
    assert res.intervals(2) == [(0, lns.FOREVER)]
    res.add(1, [2, 2, 3, 4, 5])         # on 2 at t = 0, 1
    res.add(2, [0, 1, 2, 1, 0])         # on 2 at t = 2, on 0 from t = 4 for good
    res.add(3, [5, 5, 5, 4, 3, 2, 2])   # on 2 from t = 5: it rests there
    assert res.intervals(2) == [(3, 4)]
    assert res.intervals(0) == [(1, 3)]
    assert res.intervals(1) == [(0, 0), (2, 2), (4, lns.FOREVER)]
    res.remove(3, [5, 5, 5, 4, 3, 2, 2])
    assert res.intervals(2) == [(3, lns.FOREVER)]
    res.remove(1, [2, 2, 3, 4, 5])
    assert res.intervals(2) == [(0, 1), (3, lns.FOREVER)]


@pytest.mark.parametrize("seed", range(4))
def test_sipp_finds_the_cost_space_time_astar_finds(seed):
    """On a crowded plan, every robot replanned around all the others, free and bounded by its old cost and
    below: both find a path or neither, of the same cost, and SIPP's path keeps the whole plan valid."""
    inst = generate_instance(16, 0.15, 50, seed=seed)
    paths, goals, dists = first_plan(inst)
    grid, adj = inst.grid, inst.grid.adjacency()
    horizon = max(len(p) for p in paths) + 2 * (grid.width + grid.height)
    rng = random.Random(seed)
    found = 0
    for i in rng.sample(range(len(paths)), 15):
        res = lns._Reservations(grid.width * grid.height)
        for j, p in enumerate(paths):
            if j != i:
                res.add(j, p)
        for bound in (1 << 60, len(paths[i]) - 1, len(paths[i]) - 3):
            a = lns.space_time_astar(adj, dists[i], paths[i][0], goals[i], res, horizon, bound=bound)
            b = lns.safe_interval_astar(adj, dists[i], paths[i][0], goals[i], res, horizon, bound=bound)
            assert (a is None) == (b is None)
            if b is not None:
                found += 1
                assert len(a) == len(b) and b[0] == paths[i][0] and b[-1] == goals[i]
                plan = [p if j != i else b for j, p in enumerate(paths)]
                assert not check_plan(inst, [[grid.cell(v) for v in p] for p in plan])
    assert found >= 15


@pytest.mark.parametrize("kind", ["random", "agent", "map"])
def test_every_neighbourhood_has_the_size_asked_for_and_no_agent_twice(kind):
    inst = generate_instance(8, 0.1, 24, seed=5)
    paths, goals, dists = first_plan(inst)
    grid = inst.grid
    res = lns._Reservations(grid.width * grid.height)
    for i, p in enumerate(paths):
        res.add(i, p)
    rng = lns.SplitMix64(0)
    adj = grid.adjacency()
    crossings = [v for v in range(len(adj)) if len(adj[v]) >= 3]
    rows = max(len(p) for p in paths)
    for k in (1, 2, 8, 24):
        for _ in range(50):
            if kind == "agent":
                group = lns._agent_based(paths, dists, res, adj, k, rng, set())
            elif kind == "map":
                group = lns._map_based(len(paths), res, adj, crossings, rows, k, rng)
            else:
                group = lns._sample(rng, list(range(len(paths))), k)
            assert len(group) == k and len(set(group)) == k and set(group) <= set(range(len(paths)))


def test_the_map_neighbourhood_takes_the_agents_through_an_intersection():
    inst = generate_instance(16, 0.1, 40, seed=2)
    paths, goals, dists = first_plan(inst)
    grid = inst.grid
    res = lns._Reservations(grid.width * grid.height)
    for i, p in enumerate(paths):
        res.add(i, p)
    rows = max(len(p) for p in paths)
    adj = grid.adjacency()
    for s in range(20):
        crossing = [v for v in range(len(adj)) if len(adj[v]) >= 3 and res.agents_at(v, rows)][s]
        group = lns._map_based(len(paths), res, adj, [crossing], rows, 3, lns.SplitMix64(s))
        through = [i for i, p in enumerate(paths) if crossing in p]
        assert group[:min(3, len(through))] == sorted(through, key=lambda i: paths[i].index(crossing))[:3]


@pytest.mark.parametrize("replanner", lns.REPLANNERS)
@pytest.mark.parametrize("case", [
    ("random", 32, 0.1, 64, 0), ("room", 32, 0.0, 48, 1), ("maze", 24, 0.25, 40, 2), ("dense", 12, 0.1, 60, 3)])
def test_the_compiled_core_gives_the_pythons_plan_round_for_round(case, replanner):
    """The same rounds, improvements, neighbourhood choices and paths from both cores on maps of several kinds
    (open, blocked, dense fleets), every refined plan valid and never dearer than the first."""
    assert lns._lns_native is not None, "make build compiles llm_nar_ros/core/_lns_native.cpp"
    _, side, density, agents, seed = case
    inst = generate_instance(side, density, agents, seed=seed)
    paths, goals, dists = first_plan(inst)
    out = {}
    for native in (True, False):
        out[native] = lns.refine(inst.grid, goals, dists, paths, NO_LIMIT, seed=1000 + seed, neighbourhood=8,
                                 max_rounds=150, native=native, replanner=replanner)
    (a, sa), (b, sb) = out[True], out[False]
    assert sa.native and not sb.native
    assert a == b
    assert (sa.rounds, sa.improved, sa.failed, sa.chosen, sa.gains) == (sb.rounds, sb.improved, sb.failed,
                                                                         sb.chosen, sb.gains)
    assert [s for _, s in sa.history] == [s for _, s in sb.history]
    assert sa.rounds == 150 or sa.soc_after == lower_bound(inst)
    assert sa.soc_after <= sa.soc_before and sa.soc_after == sum(len(p) - 1 for p in a)
    cells = [[inst.grid.cell(v) for v in p] for p in a]
    assert not check_plan(inst, cells)


def test_only_the_neighbourhoods_asked_for_are_chosen():
    inst = generate_instance(16, 0.1, 40, seed=7)
    paths, goals, dists = first_plan(inst)
    _, stats = lns.refine(inst.grid, goals, dists, paths, NO_LIMIT, seed=3, max_rounds=60,
                          neighbourhoods=("agent", "map"))
    assert set(stats.chosen) == {"agent", "map"} and sum(stats.chosen.values()) == stats.rounds == 60
    with pytest.raises(ValueError, match="neighbourhoods"):
        lns.refine(inst.grid, goals, dists, paths, NO_LIMIT, seed=3, neighbourhoods=("ring",))
    with pytest.raises(ValueError, match="replanner"):
        lns.refine(inst.grid, goals, dists, paths, NO_LIMIT, seed=3, replanner="cbs")


def test_the_weights_follow_what_pays():
    """ALNS: a neighbourhood that never improves loses weight, so it is chosen less than one that does."""
    inst = generate_instance(24, 0.1, 80, seed=9)
    paths, goals, dists = first_plan(inst)
    _, stats = lns.refine(inst.grid, goals, dists, paths, NO_LIMIT, seed=4, max_rounds=400)
    assert stats.improved > 0
    best = max(stats.gains, key=stats.gains.get)
    worst = min(stats.gains, key=stats.gains.get)
    assert stats.gains[best] > stats.gains[worst]
    assert stats.chosen[best] > stats.chosen[worst]


def test_the_compiled_distance_tables_are_the_breadth_first_lists():
    """GridMap.distance_lists (the compiled BFS LaCAM* builds its tables with) equals distance_list per source,
    blocked and unreachable cells included, on a map with walls and a closed pocket."""
    assert lns._lns_native is not None, "make build compiles llm_nar_ros/core/_lns_native.cpp"
    grid = GridMap.from_rows(["..@...", ".@@.@.", "..@@.@", "@...@.", "......"])
    sources = [grid.cell(v) for v in range(grid.width * grid.height)]
    assert grid.distance_lists(sources) == [grid.distance_list(s) for s in sources]
    assert grid.distance_lists(sources, 99) == [[d if d >= 0 else 99 for d in grid.distance_list(s)]
                                               for s in sources]
    inst = generate_instance(32, 0.2, 50, seed=11)
    goals = list(inst.goals)
    assert inst.grid.distance_lists(goals) == [inst.grid.distance_list(g) for g in goals]
