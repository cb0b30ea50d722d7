"""The learning-free PIBT baseline: executable joint actions, and it brings small fleets home."""

import numpy as np

from llm_nar_ros.core.env import resolve_joint_action
from llm_nar_ros.core.instance import generate_instance
from llm_nar_ros.eval.episodes import run_episode
from llm_nar_ros.planners import make_planner


def test_pibt_baseline_is_executable_and_mostly_succeeds():
    planner = make_planner("pibt")
    rates = []
    for seed in range(10):
        inst = generate_instance(8, 0.1, 6, seed)
        planner.reset(inst)
        acts = planner.act(inst.starts, 0)
        _, executed, invalid, reverted = resolve_joint_action(inst.grid, inst.starts, acts)
        assert executed == acts and not invalid and not reverted
        res = run_episode(planner, inst)
        assert res["executed_collisions"] == 0
        rates.append(res["success_rate"])
    assert np.mean(rates) >= 0.9
