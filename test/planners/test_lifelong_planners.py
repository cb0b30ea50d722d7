"""Every planner on changing goals: answers that obey the rules, goals reached, windowed replanning, and CBS
refused past the fleet size it can serve."""

import numpy as np
import pytest

from llm_nar_ros.core.errors import ConfigError
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.instance import random_grid, random_instance
from llm_nar_ros.core.lifelong_env import LifelongEnv
from llm_nar_ros.core.task_source import RestartGoals
from llm_nar_ros.planners.lifelong import CBS_MAX_ROBOTS, distinct_goals, make_lifelong_planner


def _run(name, robots=8, steps=60, seed=0, **options):
    rng = np.random.default_rng(seed)
    grid = random_grid(12, 0.1, rng, name="r12")
    starts = random_instance(grid, robots, rng).starts
    env = LifelongEnv(grid, starts, RestartGoals(grid, robots, seed=seed))
    planner = make_lifelong_planner(name, seed=seed, **options)
    planner.reset(grid, starts)
    for _ in range(steps):
        actions = planner.act(env.positions, env.goals(), env.step_count)
        step = env.step(actions)
        assert tuple(actions) == step.executed          # the answer obeys the rules as it stands
    return env, planner


@pytest.mark.parametrize("name, options", [("pibt", {}), ("pibt_lns", {"budget_s": None}), ("nar", {}),
                                           ("lacam", {"time_limit_s": 2.0}),
                                           ("lacam_nar", {"time_limit_s": 2.0}), ("cbs", {"time_limit_s": 2.0})])
def test_planners_finish_tasks_without_collisions(name, options):
    env, _ = _run(name, **options)
    assert env.counters.executed_collisions == 0 and env.counters.reverted == 0
    # 8 robots, 60 steps on a 12 x 12 map: a goal is about 8 steps away, so dozens of tasks; a planner that
    # stands still or wanders finishes few
    assert env.counters.tasks_finished >= 20, env.counters.tasks_finished


def test_step_planners_are_deterministic_per_seed():
    a, _ = _run("pibt", seed=4)
    b, _ = _run("pibt", seed=4)
    assert a.counters.events == b.counters.events


def test_windowed_planner_commits_its_window_and_replans_on_a_goal_change():
    grid = GridMap.empty(12, 1)
    planner = make_lifelong_planner("lacam", commit=3, time_limit_s=2.0)
    planner.reset(grid, [(0, 0)])
    pos = [(0, 0)]
    for t in range(6):   # one goal far away: a plan every 3 steps
        a = planner.act(pos, [(11, 0)], t)
        pos = [(pos[0][0] + (1 if a[0] == 4 else 0), 0)]
    assert planner.replans == 2 and pos == [(6, 0)]
    planner.act(pos, [(0, 0)], 6)                  # the goal changed: a new plan at once
    assert planner.replans == 3


def test_cbs_is_refused_above_its_fleet_size():
    planner = make_lifelong_planner("cbs")
    grid = GridMap.empty(10, 10)
    with pytest.raises(ConfigError, match=f"cbs serves at most {CBS_MAX_ROBOTS} robots"):
        planner.reset(grid, [(x, y) for x in range(10) for y in range(2)])


def test_idle_robots_are_pushed_out_of_the_way():
    # A corridor: robot 0 has no task and stands between robot 1 and its goal; PIBT pushes it along.
    grid = GridMap.empty(6, 1)
    planner = make_lifelong_planner("pibt")
    planner.reset(grid, [(2, 0), (0, 0)])
    pos = [(2, 0), (0, 0)]
    from llm_nar_ros.core.env import resolve_joint_action

    for t in range(8):
        a = planner.act(pos, [None, (4, 0)], t)
        pos = [tuple(c) for c in resolve_joint_action(grid, pos, a)[0]]
        if pos[1] == (4, 0):
            break
    assert pos[1] == (4, 0) and pos[0] == (5, 0)


def test_distinct_goals_give_stand_ins_to_idle_and_duplicate_robots():
    grid = GridMap.empty(4, 1)
    goals, stand_in = distinct_goals(grid, [(0, 0), (1, 0), (3, 0)], [(3, 0), (3, 0), None])
    assert goals[0] == (3, 0) and stand_in == [1, 2]
    assert len(set(goals)) == 3 and goals[1] == (1, 0)   # the duplicate holds its own cell
    assert goals[2] == (2, 0)                            # robot 2's own cell is robot 0's goal: the nearest other
