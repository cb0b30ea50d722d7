"""The expert planner: follows its optimal plan, replans off the plan, never publishes a conflict."""

from llm_nar_ros.core.env import MAPFEnv
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.instance import MAPFInstance, generate_instance
from llm_nar_ros.planners.expert import ExpertPlanner


def test_follows_the_cbs_plan_to_the_goals():
    inst = generate_instance(8, 0.1, 4, 3)
    planner = ExpertPlanner()
    planner.reset(inst)
    env = MAPFEnv(inst)
    while not env.done:
        out = env.step(planner.act(env.positions, env.t))
        assert out.invalid == () and out.reverted == ()
    assert env.all_at_goal and planner.replans == 0
    assert env.metrics().soc == planner.last_result.soc


def test_replans_from_the_current_cells_after_a_drift():
    inst = MAPFInstance(GridMap.empty(5, 4), ((0, 0), (4, 3)), ((4, 0), (0, 3)))
    planner = ExpertPlanner()
    planner.reset(inst)
    first = planner.act(inst.starts, 0)
    assert first != [0, 0]
    # The robots did not move (a lost step): the planner notices and plans again from there.
    again = planner.act(inst.starts, 1)
    assert planner.replans == 1 and again == first
    # A robot pushed to another cell.
    planner.act([(1, 1), (4, 3)], 2)
    assert planner.replans == 2 and planner.expected(2) == [(1, 1), (4, 3)]


def test_no_plan_within_budget_means_everyone_stays():
    inst = generate_instance(8, 0.1, 16, 9)
    planner = ExpertPlanner()
    planner.options = planner.options.__class__(time_limit_s=10.0, node_limit=1)
    planner.reset(inst)
    assert planner.paths is None and planner.failures == 1
    assert planner.act(inst.starts, 0) == [0] * 16


def test_remaining_paths_start_on_the_robots_cells_and_end_on_their_goals():
    inst = generate_instance(8, 0.1, 4, 3)
    planner = ExpertPlanner()
    planner.reset(inst)
    env = MAPFEnv(inst)
    while not env.done:
        rest = planner.remaining_paths(env.t)
        actions = planner.act(env.positions, env.t)
        assert [tuple(p[0]) for p in rest] == list(env.positions)
        assert [tuple(p[-1]) for p in rest] == list(inst.goals)
        # The next planned cell is where the joint action sends each robot.
        nxt = [p[1] if len(p) > 1 else p[0] for p in rest]
        env.step(actions)
        assert nxt == list(env.positions)
    planner.paths = None
    assert planner.remaining_paths(0) is None
