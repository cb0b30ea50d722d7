"""core/scatter.py: spread-out paths (valid, within the margin, fewer collisions than shortest paths, the count
told right), the compiled core against the Python pass for pass, and LaCAM* using them."""

import numpy as np
import pytest

from llm_nar_ros.core import scatter as sc
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.instance import generate_instance, random_instance
from llm_nar_ros.core.lacam import solve_lacam
from llm_nar_ros.core.movingai import read_map
from llm_nar_ros.core.plan import check_plan
from llm_nar_ros.eval.evaluate import MAPS_DIR as MAPS

UNREACHABLE = 1 << 30


def ids(inst):
    grid = inst.grid
    starts = [grid.index(s) for s in inst.starts]
    goals = [grid.index(g) for g in inst.goals]
    return starts, goals, grid.distance_lists(list(inst.goals), UNREACHABLE)


def collisions(paths) -> int:
    """Pairs of paths meeting on a cell at a time, swapping along an edge, or one crossing the goal the other
    already rests on, each event once (counted here from the paths alone, not from the module's table)."""
    count = 0
    for a in range(len(paths)):
        for b in range(a + 1, len(paths)):
            p, q = paths[a], paths[b]
            if not p or not q:
                continue
            for t in range(1, min(len(p), len(q))):
                count += p[t] == q[t]
                count += p[t] == q[t - 1] and p[t - 1] == q[t]
            for x, y in ((p, q), (q, p)):          # y crosses x's goal after x arrived
                count += sum(1 for t in range(len(x), len(y)) if y[t] == x[-1])
    return count


def shortest_paths(grid, starts, goals):
    out = []
    for s, g in zip(starts, goals):
        d = grid.distance_list(grid.cell(g))
        path = [s]
        while path[-1] != g:
            path.append(min(grid.adjacency()[path[-1]], key=lambda u: (d[u], u)))
        out.append(path)
    return out


CASES = [("random", 32, 0.1, 96, 0), ("open", 16, 0.0, 60, 1), ("maze", 24, 0.25, 50, 2), ("dense", 12, 0.1, 70, 3)]


@pytest.mark.parametrize("case", CASES)
def test_the_compiled_core_gives_the_pythons_paths_pass_for_pass(case):
    assert sc._native is not None, "make build compiles llm_nar_ros/core/_lns_native.cpp"
    _, side, density, agents, seed = case
    inst = generate_instance(side, density, agents, seed=seed)
    starts, goals, dists = ids(inst)
    a = sc.scatter(inst.grid, starts, goals, dists, seed=seed, native=True)
    b = sc.scatter(inst.grid, starts, goals, dists, seed=seed, native=False)
    assert a.native and not b.native
    assert a.paths == b.paths and (a.collisions, a.passes, a.history) == (b.collisions, b.passes, b.history)
    assert a.passes >= 2 or a.collisions == 0
    assert a.complete


@pytest.mark.parametrize("native", [True, False])
def test_paths_are_valid_within_the_margin_and_the_count_is_right(native):
    inst = generate_instance(24, 0.1, 90, seed=5)
    starts, goals, dists = ids(inst)
    adj = inst.grid.adjacency()
    for margin in (0, 3, 10):
        out = sc.scatter(inst.grid, starts, goals, dists, margin=margin, seed=1, native=native)
        for i, p in enumerate(out.paths):
            assert p[0] == starts[i] and p[-1] == goals[i]
            assert all(u in adj[v] for v, u in zip(p, p[1:]))          # moves only, along the map
            assert len(p) - 1 <= dists[i][starts[i]] + margin
        assert out.collisions == collisions(out.paths) == out.history[-1]
        if margin == 0:      # only shortest paths allowed: each agent's length is its distance
            assert all(len(p) - 1 == dists[i][starts[i]] for i, p in enumerate(out.paths))


def test_it_meets_far_fewer_collisions_than_shortest_paths_on_a_crowded_map():
    grid = read_map(MAPS / "warehouse-10-20-10-2-1.map")
    inst = random_instance(grid, 200, np.random.default_rng(4))
    starts, goals, dists = ids(inst)
    out = sc.scatter(grid, starts, goals, dists, seed=0)
    naive = collisions(shortest_paths(grid, starts, goals))
    assert out.collisions < naive / 4, (out.collisions, naive)
    assert out.history[1] <= out.history[0]


def test_an_agent_on_its_goal_and_one_that_cannot_reach_it():
    grid = GridMap.from_rows(["...@.", "...@."])
    starts = [grid.index((0, 0)), grid.index((1, 1)), grid.index((4, 0))]
    goals = [grid.index((2, 0)), grid.index((1, 1)), grid.index((0, 1))]        # agent 2 is walled off
    dists = grid.distance_lists([grid.cell(g) for g in goals], UNREACHABLE)
    for native in (True, False):
        out = sc.scatter(grid, starts, goals, dists, seed=2, native=native)
        assert out.paths[1] == [starts[1]] and out.paths[2] == []
        assert out.paths[0][0] == starts[0] and out.paths[0][-1] == goals[0]
        assert out.collisions == collisions(out.paths)
    with pytest.raises(ValueError, match="margin"):
        sc.scatter(grid, starts, goals, dists, margin=-1)


def test_next_cells_follow_each_path():
    out = sc.ScatterResult(paths=[[1, 2, 3], [7]])
    assert out.next_cells() == [{1: 2, 2: 3}, {}]


def test_lacam_plans_with_it_first_or_second_and_says_so():
    grid = read_map(MAPS / "warehouse-10-20-10-2-1.map")
    inst = random_instance(grid, 150, np.random.default_rng(1))
    first = solve_lacam(inst, time_limit_s=60.0, anytime=False, scatter="first")
    assert first.solved and not check_plan(inst, first.paths)
    assert first.stats["scatter"]["native"] and first.stats["scatter"]["complete"]
    plain = solve_lacam(inst, time_limit_s=60.0, anytime=False, scatter="off")
    assert plain.stats["scatter"] is None and plain.paths != first.paths
    # Anytime: the first plan is the plain one; a second search with the paths, the cheaper refined.
    refined = solve_lacam(inst, time_limit_s=60.0, lns_rounds=50)
    s = refined.stats["scatter"]
    assert refined.first_soc == plain.soc and s["first_soc"] == plain.soc and s["second_soc"] is not None
    assert refined.soc <= min(plain.soc, s["second_soc"]) and not check_plan(inst, refined.paths)
