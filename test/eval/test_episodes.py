"""run_episode: the expert reaches the CBS optimum, bad answers are counted, executed steps are re-checked."""

import pytest

from llm_nar_ros.core.cbs import solve_cbs
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.instance import MAPFInstance, generate_instance
from llm_nar_ros.eval.episodes import paths_of, run_episode, transition_violations
from llm_nar_ros.planners import make_planner


def test_expert_reaches_the_cbs_optimum():
    inst = generate_instance(8, 0.1, 4, 3)
    cbs = solve_cbs(inst)
    ep = run_episode(make_planner("expert"), inst)
    n, t_max = inst.num_agents, 3 * 8
    assert ep["t_max"] == t_max and ep["agents"] == n
    assert ep["success_rate"] == 1.0 and ep["csr"] is True
    assert ep["average_step"] == pytest.approx(cbs.soc / (n * t_max))
    assert ep["soc"] == cbs.soc and ep["makespan"] == cbs.makespan == ep["steps"]
    assert ep["executed_collisions"] == 0 and ep["planner_invalid"] == ep["planner_reverted"] == 0
    assert len(ep["positions"]) == ep["steps"] + 1 and ep["positions"][0] == [list(s) for s in inst.starts]
    assert len(ep["step_ms"]) == ep["steps"] and ep["time_source"] == "act"
    assert ep["planner_ms"]["p50"] <= ep["planner_ms"]["p95"] <= ep["planner_ms"]["max"]
    # Cut at the arrival steps, the executed paths are the optimal plan's costs.
    assert [len(p) - 1 for p in paths_of(ep["positions"], inst.goals)] == [len(p) - 1 for p in cbs.paths]


class Crasher:
    """Sends two facing agents into each other every step (the rules must revert both), and reports a
    fixed inference time."""

    name = "crasher"

    def reset(self, instance):
        self.last_inference_s = 0.0

    def act(self, positions, step):
        self.last_inference_s = 0.002
        return [4, 3, 7]  # right, left (into each other: a swap), and an action that does not exist


def test_conflicting_answers_are_counted_and_never_executed():
    inst = MAPFInstance(GridMap.empty(4, 1), ((1, 0), (2, 0), (3, 0)), ((2, 0), (1, 0), (3, 0)))
    ep = run_episode(Crasher(), inst, t_max=5)
    assert ep["steps"] == 5 and ep["success_rate"] == pytest.approx(1 / 3)
    assert ep["planner_reverted"] == 2 * 5 and ep["planner_invalid"] == 5
    assert ep["reverted_moves"] == 10 and ep["invalid_moves"] == 5
    assert ep["executed_collisions"] == 0
    assert all(joint == [[1, 0], [2, 0], [3, 0]] for joint in ep["positions"])
    assert ep["time_source"] == "last_inference_s" and ep["planner_ms"]["p50"] == pytest.approx(2.0)
    assert ep["average_step"] == pytest.approx((5 + 5 + 0) / (3 * 5))


def test_transition_check_finds_collisions():
    grid = GridMap.empty(3, 3)
    assert transition_violations(grid, [(0, 0), (1, 0)], [(0, 1), (1, 1)]) == []
    assert any("vertex" in p for p in transition_violations(grid, [(0, 0), (2, 0)], [(1, 0), (1, 0)]))
    assert any("swap" in p for p in transition_violations(grid, [(0, 0), (1, 0)], [(1, 0), (0, 0)]))
    assert any("jumped" in p for p in transition_violations(grid, [(0, 0)], [(2, 0)]))
    assert any("blocked" in p for p in transition_violations(grid, [(0, 0)], [(-1, 0)]))


def test_nar_episode_reports_inference_time(random_checkpoint):
    inst = generate_instance(8, 0.0, 4, 0)
    ep = run_episode(make_planner("nar", checkpoint=random_checkpoint, acting="shielded"), inst)
    assert ep["time_source"] == "last_inference_s" and ep["executed_collisions"] == 0
    assert 0.0 <= ep["success_rate"] <= 1.0 and 0.0 <= ep["average_step"] <= 1.0
    assert len(ep["step_ms"]) == ep["steps"] >= 1 and ep["planner_ms"]["p50"] > 0
