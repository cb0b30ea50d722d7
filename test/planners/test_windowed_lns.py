"""Windowed PIBT + LNS (planners.windowed_lns) in the lifelong environment: answers pass the step rules
unchanged, the search is deterministic for a seed under an iteration budget, and every robot keeps finishing
errands."""

import pytest

from llm_nar_ros.core.env import resolve_joint_action
from llm_nar_ros.core.errors import ConfigError
from llm_nar_ros.core.instance import generate_instance
from llm_nar_ros.core.lifelong_env import LifelongEnv
from llm_nar_ros.core.task_source import RestartGoals
from llm_nar_ros.planners.windowed_lns import PibtLnsLifelong


def _run(seed: int, robots: int = 14, steps: int = 120, **options):
    inst = generate_instance(10, 0.15, robots, seed)
    env = LifelongEnv(inst.grid, inst.starts, RestartGoals(inst.grid, robots, seed=seed))
    planner = PibtLnsLifelong(window=6, budget_s=None, max_iterations=20, seed=seed, **options)
    planner.reset(inst.grid, inst.starts)
    answers, done_by = [], [0] * robots
    for t in range(steps):
        positions = list(env.positions)
        acts = planner.act(positions, env.goals(), t)
        _, executed, invalid, reverted = resolve_joint_action(inst.grid, positions, acts)
        assert executed == acts and not invalid and not reverted, f"step {t}: the answer broke a rule"
        answers.append(acts)
        for robot, _ in env.step(acts).tasks_done:
            done_by[robot] += 1
    return env.counters, planner.stats(), answers, done_by


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_answers_keep_the_rules_and_every_robot_finishes_errands(seed):
    counters, stats, _, done_by = _run(seed)
    assert counters.executed_collisions == 0 and counters.reverted == 0 and counters.invalid == 0
    assert stats["reverted"] == 0
    assert min(done_by) >= 1, f"robots that never finished an errand: {[i for i, d in enumerate(done_by) if not d]}"
    assert counters.tasks_finished >= 2 * len(done_by)
    assert stats["lns_iterations"] > 0


def test_same_seed_same_answers():
    a = _run(3, steps=60)[2]
    b = _run(3, steps=60)[2]
    assert a == b


def test_bad_options_are_refused():
    with pytest.raises(ConfigError, match="window"):
        PibtLnsLifelong(window=0)
    with pytest.raises(ConfigError, match="max_iterations"):
        PibtLnsLifelong(budget_s=None, max_iterations=0)
