"""CBS: optimality against the joint-space brute force, plan validity, target conflicts, determinism,
budgets and the option switches.

The tiny sweep runs CBS under a node budget (not a time limit), so its results do not depend on how busy
the machine is. The hand-made target-conflict cases below once exposed an incomplete target split (a vertex
constraint on the parked agent instead of "finish after t"); they stay as regression tests.
"""

import dataclasses
import functools
import itertools

import numpy as np
import pytest

from brute_force import optimal_soc
from llm_nar_ros.core.cbs import CBS, CBSOptions, solve_cbs
from llm_nar_ros.core.errors import MapError
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.instance import MAPFInstance, generate_instance, random_grid, random_instance
from llm_nar_ros.core.plan import check_plan, lower_bound

TINY_SEEDS = range(600)
TINY_NODE_LIMIT = 5000
SWITCHES = ("rectangle_reasoning", "cg_heuristic", "target_reasoning", "bypass", "conflict_avoidance",
            "prioritize_conflicts")

def instance(rows, starts, goals) -> MAPFInstance:
    return MAPFInstance(GridMap.from_rows(rows), starts, goals)


def tiny_instance(seed: int):
    """A seeded instance on a 2x2..5x5 map, obstacle ratio 0..0.3, 1..3 agents (None where none exists)."""
    rng = np.random.default_rng(seed)
    side = int(rng.integers(2, 6))
    ratio = float(rng.choice([0.0, 0.1, 0.2, 0.3]))
    agents = int(rng.integers(1, 4))
    try:
        return random_instance(random_grid(side, ratio, rng), agents, rng, source=f"tiny-seed{seed}")
    except MapError:
        return None


@functools.lru_cache(maxsize=None)
def tiny_cases():
    """(seed, instance, brute-force optimum or None) for every seed that yields an instance."""
    out = []
    for seed in TINY_SEEDS:
        inst = tiny_instance(seed)
        if inst is not None:
            out.append((seed, inst, optimal_soc(inst)))
    return tuple(out)


@functools.lru_cache(maxsize=None)
def tiny_results(target_reasoning: bool, solvable_only: bool):
    """(seed, instance, optimum, CBS result) under a node budget (deterministic, unlike a time limit)."""
    out = []
    for seed, inst, opt in tiny_cases():
        if solvable_only and opt is None:
            continue
        # An unsolvable instance only has to be never claimed: a small budget shows that.
        budget = TINY_NODE_LIMIT if opt is not None else 300
        res = solve_cbs(inst, time_limit_s=120.0, node_limit=budget, target_reasoning=target_reasoning)
        out.append((seed, inst, opt, res))
    return tuple(out)


def assert_valid(inst, res):
    assert res.solved and res.status == "solved"
    assert check_plan(inst, res.paths) == []
    assert res.soc == sum(len(p) - 1 for p in res.paths)
    assert res.makespan == max(len(p) - 1 for p in res.paths)
    assert res.soc >= lower_bound(inst)


# -- (a) optimality on tiny instances --------------------------------------------------------------------------
def test_tiny_sweep_covers_enough_instances():
    cases = tiny_cases()
    solvable = [c for c in cases if c[2] is not None]
    assert len(solvable) >= 200
    assert len(cases) - len(solvable) >= 10  # some unsolvable ones too
    assert {c[1].grid.width for c in cases} == {2, 3, 4, 5}
    assert {c[1].num_agents for c in cases} == {1, 2, 3}
    assert {int(c[1].grid.blocked.sum()) for c in cases if c[1].grid.width == 5} == {0, 2, 5, 8}


def test_tiny_unsolvable_never_claimed():
    claimed = [seed for seed, _, opt, res in tiny_results(True, False) if opt is None and res.solved]
    assert claimed == []
    for _seed, _, opt, res in tiny_results(True, False):
        if opt is None:
            assert res.status in ("node_limit", "infeasible") and res.paths is None and res.soc is None


def test_tiny_solved_plans_are_valid_and_never_beat_the_optimum():
    for seed, inst, opt, res in tiny_results(True, False):
        if res.solved:
            assert opt is not None, seed
            assert check_plan(inst, res.paths) == [], seed
            assert res.soc >= opt, seed
            assert res.root_soc == lower_bound(inst), seed


def test_tiny_sweep_optimal_default_options():
    wrong = [(seed, res.soc, opt) for seed, _, opt, res in tiny_results(True, False)
             if res.solved and res.soc != opt]
    assert wrong == []


def test_tiny_sweep_no_timeouts_default_options():
    timeouts = [seed for seed, _, opt, res in tiny_results(True, False) if opt is not None and not res.solved]
    assert timeouts == []


def test_tiny_sweep_optimal_without_target_reasoning():
    results = tiny_results(False, True)
    assert sum(res.solved for *_, res in results) >= 200
    for seed, inst, opt, res in results:
        if res.solved:
            assert res.soc == opt, seed
            assert check_plan(inst, res.paths) == [], seed


# -- hand-made target conflicts ------------------------------------------------------------------------------
# y=1: @ @ @ . @     a pocket at (3, 1)
# y=0: . . . . .
CORRIDOR = ["@@@.@", "....."]


def test_target_conflict_in_a_corridor():
    # Agent 0 reaches its goal (2, 0) at step 1, but agent 1 (heading to (4, 0)) must pass it: agent 0 has to
    # step into the pocket and come back. Agent 0 costs 5, agent 1 costs 4.
    inst = instance(CORRIDOR, ((1, 0), (0, 0)), ((2, 0), (4, 0)))
    assert optimal_soc(inst) == 9
    res = solve_cbs(inst)
    assert_valid(inst, res)
    assert res.soc == 9 and res.makespan == 5
    assert [len(p) - 1 for p in res.paths] == [5, 4]
    assert (3, 1) in res.paths[0]


def test_target_conflict_with_an_agent_starting_on_its_goal():
    inst = instance(CORRIDOR, ((2, 0), (0, 0)), ((2, 0), (4, 0)))
    assert optimal_soc(inst) == 9
    res = solve_cbs(inst)
    assert_valid(inst, res)
    assert res.soc == 9 and [len(p) - 1 for p in res.paths] == [5, 4]


def test_edge_conflict_in_a_corridor_with_a_pocket():
    # Two agents swap ends of a 3-cell corridor with a pocket at (1, 1): one waits in the pocket.
    inst = instance(["@.@", "..."], ((0, 0), (2, 0)), ((2, 0), (0, 0)))
    assert optimal_soc(inst) == 7
    res = solve_cbs(inst)
    assert_valid(inst, res)
    assert res.soc == 7 and sorted(len(p) - 1 for p in res.paths) == [3, 4]


# y=2: . .
# y=1: . .
# y=0: . @      agent 1's goal (0, 0) is reached only through agent 0's goal (0, 1)
DEAD_END = ["..", "..", ".@"]


def dead_end():
    return instance(DEAD_END, ((0, 0), (1, 1)), ((0, 1), (0, 0)))


def test_dead_end_optimum_by_hand():
    inst = dead_end()
    # Agent 0 steps onto its goal, moves on to (0, 2) and comes back; agent 1 follows it into the dead end.
    plan = [[(0, 0), (0, 1), (0, 2), (0, 1)], [(1, 1), (1, 1), (0, 1), (0, 0)]]
    assert check_plan(inst, plan) == []
    assert optimal_soc(inst) == 6
    res = solve_cbs(inst, time_limit_s=2.0, target_reasoning=False)
    assert_valid(inst, res)
    assert res.soc == 6


def test_dead_end_solved_with_default_options():
    res = solve_cbs(dead_end(), time_limit_s=1.0)
    assert res.solved and res.soc == 6


# y=3: . . . @
# y=2: . . . .
# y=1: . @ . .
# y=0: . . . .
DETOUR = ["...@", "....", ".@..", "...."]


def detour():
    return instance(DETOUR, ((0, 1), (1, 2)), ((0, 2), (0, 1)))


def test_detour_optimum_by_hand():
    inst = detour()
    plan = [[(0, 1), (0, 2), (0, 3), (0, 2)], [(1, 2), (1, 2), (0, 2), (0, 1)]]
    assert check_plan(inst, plan) == []
    assert optimal_soc(inst) == 6
    res = solve_cbs(inst, target_reasoning=False)
    assert_valid(inst, res)
    assert res.soc == 6


def test_detour_optimal_with_default_options():
    res = solve_cbs(detour())
    assert res.solved and res.soc == 6


def test_default_options_optimal_on_a_generated_6x6_instance():
    inst = generate_instance(6, 0.2, 5, 11)
    better = solve_cbs(inst, target_reasoning=False)
    assert check_plan(inst, better.paths) == [] and better.soc == 29
    assert solve_cbs(inst).soc == better.soc


def test_default_options_optimal_on_a_generated_8_agent_instance():
    inst = generate_instance(6, 0.1, 8, 1)
    better = solve_cbs(inst, target_reasoning=False)
    assert check_plan(inst, better.paths) == [] and better.soc == 34
    assert solve_cbs(inst).soc == better.soc


# -- (b) paper settings --------------------------------------------------------------------------------------
@pytest.mark.parametrize("side,ratio,agents", [(20, 0.0, 8), (20, 0.1, 8), (8, 0.0, 8), (8, 0.1, 8),
                                               (16, 0.1, 10)])
def test_paper_setting_plans_replay(side, ratio, agents):
    for seed in range(10):
        inst = generate_instance(side, ratio, agents, seed)
        res = solve_cbs(inst, time_limit_s=10.0)
        assert_valid(inst, res)
        assert res.root_soc == lower_bound(inst) <= res.soc
        assert len(res.paths) == agents
        assert [tuple(p[0]) for p in res.paths] == list(inst.starts)
        assert [tuple(p[-1]) for p in res.paths] == list(inst.goals)
        assert solve_cbs(inst, time_limit_s=10.0, target_reasoning=False).soc == res.soc


def test_trivial_instances():
    inst = instance(["...", "..."], ((0, 0), (2, 1)), ((0, 0), (2, 1)))  # everybody already home
    res = solve_cbs(inst)
    assert res.solved and res.soc == 0 and res.makespan == 0 and res.paths == [[(0, 0)], [(2, 1)]]
    one = instance(["...", ".@.", "..."], ((0, 0),), ((2, 2),))
    res = solve_cbs(one)
    assert_valid(one, res)
    assert res.soc == 4 and res.nodes_generated == 1


# -- (d) determinism -----------------------------------------------------------------------------------------
def test_deterministic():
    for args in ((8, 0.1, 8, 6), (20, 0.1, 8, 8), (6, 0.2, 5, 3)):
        inst = generate_instance(*args)
        a, b = solve_cbs(inst), CBS(generate_instance(*args)).solve()
        assert a.paths == b.paths and a.soc == b.soc
        assert (a.nodes_generated, a.nodes_expanded, a.low_level_calls) == (
            b.nodes_generated, b.nodes_expanded, b.low_level_calls)


# -- (e) budgets ---------------------------------------------------------------------------------------------
def swap_corridor():
    """Two agents swapping ends of a 3-cell corridor: unsolvable, and CBS cannot prove it."""
    return instance(["..."], ((0, 0), (2, 0)), ((2, 0), (0, 0)))


def assert_gave_up(res, status):
    assert res.solved is False and res.status == status
    assert res.paths is None and res.soc is None and res.makespan is None


def test_node_limit():
    inst = generate_instance(20, 0.1, 8, 8)  # the root has conflicts (SOC 128 > lower bound 126)
    assert solve_cbs(inst).soc > lower_bound(inst)
    res = solve_cbs(inst, node_limit=1)
    assert_gave_up(res, "node_limit")
    res = solve_cbs(swap_corridor(), time_limit_s=30.0, node_limit=40)
    assert_gave_up(res, "node_limit")
    assert res.nodes_generated >= 40


def test_node_limit_one_still_returns_a_conflict_free_root():
    inst = generate_instance(20, 0.0, 8, 1)
    assert solve_cbs(inst).nodes_generated == 1  # the root has no conflict
    res = solve_cbs(inst, node_limit=1)
    assert res.solved and res.soc == lower_bound(inst)


def test_time_limit():
    res = solve_cbs(generate_instance(20, 0.1, 8, 8), time_limit_s=0.0)
    assert_gave_up(res, "time_limit")
    res = solve_cbs(swap_corridor(), time_limit_s=0.05)
    assert_gave_up(res, "time_limit")
    assert 0.05 <= res.runtime_s < 60.0   # the limit ended it (the swap has no solution): only a hang guard above


def test_options_and_overrides_merge():
    opts = CBSOptions(node_limit=40, bypass=False)
    res = solve_cbs(swap_corridor(), opts, time_limit_s=30.0)
    assert_gave_up(res, "node_limit")
    assert res.stats["bypasses"] == 0
    with pytest.raises(TypeError):
        solve_cbs(swap_corridor(), no_such_option=True)


# -- (f) every option combination ----------------------------------------------------------------------------
def test_every_option_combination_gives_the_same_optimum():
    instances = [generate_instance(6, 0.1, 4, seed) for seed in range(20)]
    reference = [solve_cbs(inst) for inst in instances]
    assert sum(r.nodes_generated > 1 for r in reference) >= 8  # enough instances need a real search
    for flags in itertools.product((True, False), repeat=len(SWITCHES)):
        kw = dict(zip(SWITCHES, flags))
        for inst, ref in zip(instances, reference):
            res = solve_cbs(inst, time_limit_s=5.0, **kw)
            assert res.solved, kw
            assert res.soc == ref.soc, kw
            assert check_plan(inst, res.paths) == [], kw


def test_other_option_switches_give_the_same_optimum():
    """Every further boolean switch of CBSOptions and each non-default conflict_order, one at a time, then all
    at once: the same optimum, and each changes the search (nodes generated) on some instance, or it would test
    nothing. The instances need a real search (up to ~150 high-level nodes): on smaller ones no switch changes
    a thing."""
    defaults = CBSOptions()
    extra = [f.name for f in dataclasses.fields(CBSOptions) if f.name not in SWITCHES and isinstance(f.default, bool)]
    # wdg_all_pairs only changes the WDG heuristic's weights: flipped with that on, against that alone.
    needs = {"wdg_all_pairs": {"wdg_heuristic": True}}
    variants = [({**needs.get(name, {}), name: not getattr(defaults, name)}, needs.get(name, {})) for name in extra]
    modes = ("earliest", "latest", "busiest")
    assert defaults.conflict_order in modes
    variants += [({"conflict_order": mode}, {}) for mode in modes if mode != defaults.conflict_order]
    variants.append(({"target_reasoning": False, **{name: not getattr(defaults, name) for name in extra}}, {}))
    instances = [generate_instance(8, 0.2, 8, seed) for seed in range(6)]
    baselines: dict[str, list] = {}
    for kw, base in variants:
        key = repr(sorted(base.items()))
        if key not in baselines:
            baselines[key] = [solve_cbs(inst, time_limit_s=60.0, **base) for inst in instances]
        reference = baselines[key]
        results = [solve_cbs(inst, time_limit_s=60.0, **kw) for inst in instances]   # the limit: a hang guard
        for inst, ref, res in zip(instances, reference, results):
            assert ref.solved and res.solved and res.soc == ref.soc, kw
            assert check_plan(inst, res.paths) == [], kw
        assert any(res.nodes_generated != ref.nodes_generated for res, ref in zip(results, reference)), \
            f"{kw} did not change the search on any instance (against {base or 'the defaults'})"


def test_the_time_limit_holds_for_a_large_fleet():
    # 256 agents on a MovingAI map: the root's conflict graph is huge; the budget must still end the search
    # (it used to be checked only between nodes, and the CG heuristic's exact vertex cover never finished).
    import time

    from llm_nar_ros.core.cbs import CBSOptions, solve_cbs
    from llm_nar_ros.eval.evaluate import select_cells

    inst = select_cells("random-32-32-10-256a")[0].instance(0)
    t0 = time.perf_counter()
    res = solve_cbs(inst, CBSOptions(time_limit_s=0.5))
    assert res.status == "time_limit" and res.paths is None
    # It ended, by the limit. The upper bound only guards against a hang (it never finished before the fix): how
    # far past 0.5 s the last check comes depends on the machine's load, not on the code.
    assert time.perf_counter() - t0 < 60.0
