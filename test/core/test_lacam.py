"""LaCAM*: valid plans, completeness (proven infeasible where the brute force finds no plan), the sum of loss
it reaches against the joint-space optimum, corridors that need PIBT's swap, a guide that cannot break it,
determinism, and large fleets.

The tiny sweep runs to exhaustion (its results do not depend on how busy the machine is: the time limit is
far beyond what it needs), like test_cbs's node budget.
"""

import functools

import numpy as np
import pytest

from brute_force import optimal_soc
from llm_nar_ros.core.errors import MapError
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.instance import MAPFInstance, generate_instance, random_grid, random_instance
from llm_nar_ros.core.lacam import LaCAM, LaCAMOptions, solve_lacam
from llm_nar_ros.core.plan import check_plan, lower_bound

TINY_SEEDS = range(300)
NO_LIMIT = 600.0  # s: never reached by these instances, so the outcome is the search's own


def instance(rows, starts, goals) -> MAPFInstance:
    return MAPFInstance(GridMap.from_rows(rows), starts, goals)


@functools.lru_cache(maxsize=None)
def tiny_results():
    """(seed, instance, brute-force optimum or None, LaCAM* result run to exhaustion)."""
    out = []
    for seed in TINY_SEEDS:
        rng = np.random.default_rng(seed)
        side = int(rng.integers(2, 6))
        ratio = float(rng.choice([0.0, 0.1, 0.2, 0.3]))
        agents = int(rng.integers(1, 4))
        try:
            inst = random_instance(random_grid(side, ratio, rng), agents, rng, source=f"tiny-seed{seed}")
        except MapError:
            continue
        out.append((seed, inst, optimal_soc(inst), solve_lacam(inst, time_limit_s=NO_LIMIT, refine_with="lacam")))
    return tuple(out)


def test_tiny_instances_complete_and_optimal_in_sum_of_loss():
    solved = infeasible = 0
    for seed, inst, opt, r in tiny_results():
        if opt is None:
            assert r.status == "infeasible" and r.paths is None, (seed, r.status)
            infeasible += 1
            continue
        assert r.solved and not check_plan(inst, r.paths), (seed, check_plan(inst, r.paths or []))
        assert r.optimal, seed          # run to exhaustion
        # Sum of loss never exceeds the sum of costs of the same plan, so the least loss is at most opt;
        # the plan kept costs at least opt (brute force) and LaCAM* only rarely misses it.
        assert r.stats["sum_of_loss"] <= opt <= r.soc, (seed, r.stats, opt, r.soc)
        assert r.soc == sum(len(p) - 1 for p in r.paths) and r.first_soc >= r.soc
        solved += 1
    assert solved > 200 and infeasible > 10
    assert sum(r.soc == opt for _, _, opt, r in tiny_results() if opt is not None) >= 0.95 * solved


def test_a_swap_in_a_dead_corridor_is_proven_impossible():
    # A one-cell-wide corridor: the two robots can never pass each other.
    r = solve_lacam(instance(["...."], [(0, 0), (3, 0)], [(3, 0), (0, 0)]), time_limit_s=NO_LIMIT)
    assert r.status == "infeasible" and not r.solved and r.paths is None


@pytest.mark.parametrize("anytime", [False, True])
def test_robots_pass_each_other_in_a_corridor_with_one_bay(anytime):
    # Plain PIBT deadlocks here (each pushes the other); the swap lets them pass at the bay.
    rows = ["@@@.@@@",
            "......."]
    inst = instance(rows, [(0, 0), (6, 0)], [(6, 0), (0, 0)])
    r = solve_lacam(inst, time_limit_s=NO_LIMIT, anytime=anytime, lns_rounds=50)
    assert r.solved and not check_plan(inst, r.paths)
    assert r.first_solution_s is not None and r.soc >= lower_bound(inst) + 2


def test_first_solution_mode_stops_at_the_first_goal():
    inst = generate_instance(16, 0.1, 16, seed=1)
    first = solve_lacam(inst, time_limit_s=NO_LIMIT, anytime=False)
    assert first.solved and not first.optimal and first.soc == first.first_soc
    assert not check_plan(inst, first.paths)


def test_lacam_refinement_never_keeps_a_worse_plan():
    inst = generate_instance(16, 0.1, 16, seed=1)
    r = solve_lacam(inst, LaCAMOptions(time_limit_s=NO_LIMIT, node_limit=3000, refine_with="lacam"))
    assert r.solved and r.soc <= r.first_soc and not check_plan(inst, r.paths)
    assert r.stats["configurations_kept"] <= 3000


def test_same_seed_same_plan_other_seed_still_valid():
    inst = generate_instance(20, 0.1, 16, seed=2)
    a = solve_lacam(inst, time_limit_s=NO_LIMIT, anytime=False, seed=5)
    b = solve_lacam(inst, time_limit_s=NO_LIMIT, anytime=False, seed=5)
    c = solve_lacam(inst, time_limit_s=NO_LIMIT, anytime=False, seed=6)
    assert a.paths == b.paths
    assert c.solved and not check_plan(inst, c.paths)


def _distance_guide(inst, stubborn=None):
    """Scores = -distance to the goal after each move; ``stubborn`` agent is told to stay, whatever."""
    grid = inst.grid
    dist = [grid.distance_list(g) for g in inst.goals]
    deltas = (0, grid.width, -grid.width, -1, 1)   # stay, up, down, left, right in cell ids
    calls = []

    def guide(config):
        calls.append(len(config))
        scores = np.full((len(config), 5), -1e9)
        for i, v in enumerate(config):
            for a, d in enumerate(deltas):
                if d == 0 or v + d in grid.adjacency()[v]:
                    scores[i, a] = -dist[i][v + d]
        if stubborn is not None:
            scores[stubborn] = -1e9
            scores[stubborn, 0] = 0.0
        return scores

    return guide, calls


def test_a_guide_orders_the_moves_and_bad_advice_does_not_break_completeness():
    inst = generate_instance(8, 0.1, 6, seed=3)
    good, calls = _distance_guide(inst)
    r = LaCAM(inst, LaCAMOptions(time_limit_s=NO_LIMIT, anytime=False), guide=good).solve()
    assert calls and set(calls) == {6}
    assert r.solved and not check_plan(inst, r.paths)
    # Agent 0 told to stay forever: the low-level constraints still make it move, at the price of search.
    bad, _ = _distance_guide(inst, stubborn=0)
    s = LaCAM(inst, LaCAMOptions(time_limit_s=NO_LIMIT, anytime=False), guide=bad).solve()
    assert s.solved and not check_plan(inst, s.paths) and s.iterations > r.iterations


def test_a_large_fleet_is_planned():
    inst = generate_instance(32, 0.1, 150, seed=4)
    r = solve_lacam(inst, time_limit_s=NO_LIMIT, anytime=False)
    assert r.solved and not check_plan(inst, r.paths) and r.soc >= lower_bound(inst)


def test_lns_refinement_lowers_the_sum_of_costs_of_a_large_fleet():
    inst = generate_instance(32, 0.1, 64, seed=4)
    first = solve_lacam(inst, time_limit_s=NO_LIMIT, anytime=False)
    r = solve_lacam(inst, time_limit_s=NO_LIMIT, lns_rounds=300)
    assert r.solved and not check_plan(inst, r.paths)
    assert r.first_soc == first.soc and lower_bound(inst) <= r.soc < first.soc
    lns = r.stats["lns"]
    assert lns["rounds"] == 300 and lns["improved"] == len(lns["history"]) > 0
    assert lns["history"][-1][1] == r.soc and [s for _, s in lns["history"]] == sorted(
        (s for _, s in lns["history"]), reverse=True)


def test_a_search_that_finds_no_plan_says_how_near_it_got():
    """``closest``: the configuration of least h the search reached, one cell per robot, none shared; its h and
    the robots away from their goals as stats. A solved search got to h = 0 with nobody away."""
    inst = generate_instance(12, 0.1, 60, seed=3)
    search = LaCAM(inst, LaCAMOptions(time_limit_s=NO_LIMIT, anytime=False, node_limit=5))
    r = search.solve()
    assert r.status == "node_limit" and not r.solved
    q, stats = search.closest, r.stats["closest"]
    assert len(q) == inst.num_agents == len(set(q))
    assert stats["h"] == search._h(q) < search._h(search.starts) and stats["seconds"] >= 0
    assert stats["away"] == sum(1 for v, g in zip(q, search.goals) if v != g) > 0
    done = solve_lacam(inst, time_limit_s=NO_LIMIT, anytime=False)
    assert done.solved and done.stats["closest"]["h"] == 0 and done.stats["closest"]["away"] == 0


def test_a_dense_fleet_is_refined_in_smaller_rounds():
    """LNS replans 8 robots a round, 4 where the fleet takes a third of the free cells or more, and the size
    asked for whatever the density; the refined plan stays valid."""
    from llm_nar_ros.core.lacam import DENSE_NEIGHBOURHOOD, LNS_NEIGHBOURHOOD

    sparse = generate_instance(12, 0.1, 20, seed=3)       # 20 robots on about 130 free cells
    dense = generate_instance(12, 0.1, 60, seed=3)        # 60 on the same cells: more than a third
    free = len(dense.grid.free_cells())
    assert 20 < free / 3 <= 60
    for inst, size in ((sparse, LNS_NEIGHBOURHOOD), (dense, DENSE_NEIGHBOURHOOD)):
        assert LaCAM(inst).lns_size() == size
        r = solve_lacam(inst, time_limit_s=NO_LIMIT, lns_rounds=20)
        assert r.stats["lns"]["size"] == size and r.solved and not check_plan(inst, r.paths)
    r = solve_lacam(dense, time_limit_s=NO_LIMIT, lns_rounds=20, lns_neighbourhood=8)
    assert r.stats["lns"]["size"] == 8
    assert DENSE_NEIGHBOURHOOD < LNS_NEIGHBOURHOOD


@pytest.mark.parametrize("bad", [{"time_limit_s": 0}, {"time_limit_s": float("nan")}, {"restart_rate": 2.0},
                                 {"node_limit": -1}, {"refine_with": "cbs"}, {"lns_rounds": -1},
                                 {"lns_neighbourhood": -1}, {"guide_weight": -1.0},
                                 {"lns_neighbourhoods": ()}, {"lns_neighbourhoods": ("random", "ring")},
                                 {"scatter": "always"}, {"scatter_margin": -1}, {"monte_carlo": 0},
                                 {"second_searches": -1}, {"lns_replanner": "cbs"}])
def test_options_are_checked(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        LaCAMOptions(**bad)


@pytest.mark.parametrize("case", [(32, 0.1, 64, 0), (24, 0.25, 40, 2), (12, 0.1, 110, 4), (10, 0.2, 70, 5)])
def test_best_of_k_pibt_gives_the_same_plan_compiled_and_in_python(case):
    """The second search's Monte-Carlo generator (k PIBT runs per step on a SplitMix64 stream, spread-out paths
    preferred): the compiled PIBTGenerator and the Python give the same search, step for step."""
    from llm_nar_ros.core.native import NATIVE

    assert NATIVE is not None, "make build compiles llm_nar_ros/core/_lns_native.cpp"
    side, ratio, agents, seed = case
    inst = generate_instance(side, ratio, agents, seed=seed)
    out = {}
    for native in (True, False):
        search = LaCAM(inst, LaCAMOptions(time_limit_s=NO_LIMIT, seed=1, lns_native=native, anytime=False))
        search._scatter(float("inf"))
        search._use_best_of(5)
        r = search.solve()
        assert r.solved and not check_plan(inst, r.paths)
        out[native] = (r.paths, r.soc, search.nodes_generated, r.iterations)
    assert out[True] == out[False]
    # One run per step, without spread-out paths: the plain search's moves, but on the SplitMix64 stream.
    one = LaCAM(inst, LaCAMOptions(time_limit_s=NO_LIMIT, seed=1, anytime=False))
    one._use_best_of(1)
    r = one.solve()
    assert r.solved and not check_plan(inst, r.paths)


def test_the_second_search_is_reported_and_the_cheaper_plan_refined():
    inst = generate_instance(32, 0.2, 120, seed=8)
    plain = solve_lacam(inst, time_limit_s=NO_LIMIT, anytime=False)
    r = solve_lacam(inst, time_limit_s=NO_LIMIT, lns_rounds=20)
    s = r.stats["scatter"]
    assert s["first_soc"] == plain.soc == r.first_soc and s["second_soc"] is not None and s["native"]
    assert len(s["second_socs"]) == 8 and s["second_soc"] == min(s["second_socs"])
    assert r.soc <= min(plain.soc, s["second_soc"]) and not check_plan(inst, r.paths)
    off = solve_lacam(inst, time_limit_s=NO_LIMIT, lns_rounds=20, scatter="off")
    assert off.stats["scatter"] is None and off.first_soc == plain.soc
