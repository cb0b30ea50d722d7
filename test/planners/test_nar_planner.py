"""The NAR planner: executable joint actions, X_L exposed, bad states named, seeded sampling repeats."""

import numpy as np
import pytest
import torch

from llm_nar_ros.core.env import MAPFEnv, resolve_joint_action
from llm_nar_ros.core.errors import MapError
from llm_nar_ros.core.instance import generate_instance
from llm_nar_ros.nar.checkpoint import save_checkpoint
from llm_nar_ros.nar.model import GnnNar, NarConfig
from llm_nar_ros.planners import make_planner


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    return save_checkpoint(tmp_path_factory.mktemp("nar") / "random.pt", GnnNar(NarConfig(feature_dim=48)))


@pytest.mark.parametrize("acting", ["greedy", "sample", "shielded"])
def test_actions_are_executable_and_features_exposed(checkpoint, acting):
    planner = make_planner("nar", checkpoint=checkpoint, acting=acting, seed=3)
    inst = generate_instance(8, 0.1, 10, 7)
    env = MAPFEnv(inst)
    planner.reset(inst)
    for _ in range(10):
        actions = planner.act(env.positions, env.t)
        _, executed, invalid, reverted = resolve_joint_action(inst.grid, env.positions, actions)
        assert executed == actions and not invalid and not reverted
        assert planner.last_features.shape == (10, 48) and planner.last_logits.shape == (10, 5)
        assert planner.last_inference_s > 0
        env.step(actions)


def test_seeded_sampling_repeats(checkpoint):
    def run():
        planner = make_planner("nar", checkpoint=checkpoint, acting="sample", seed=11)
        inst = generate_instance(8, 0.0, 6, 1)
        env = MAPFEnv(inst)
        planner.reset(inst)
        while not env.done:
            env.step(planner.act(env.positions, env.t))
        return env.history

    assert run() == run()


def test_bad_state_names_the_agent(checkpoint):
    planner = make_planner("nar", checkpoint=checkpoint)
    inst = generate_instance(8, 0.1, 3, 2)
    planner.reset(inst)
    obstacle = inst.grid.obstacles()[0]
    with pytest.raises(MapError, match="agent 2: .*obstacle"):
        planner.act([inst.starts[0], inst.starts[1], obstacle], 0)
    with pytest.raises(MapError, match="agent 0: .*outside"):
        planner.act([(-1, 0), inst.starts[1], inst.starts[2]], 0)


def test_unknown_acting_and_planner(checkpoint):
    with pytest.raises(ValueError, match="acting"):
        make_planner("nar", checkpoint=checkpoint, acting="best")
    with pytest.raises(ValueError, match="unknown planner"):
        make_planner("astar")
    assert np.isfinite(make_planner("expert").options.time_limit_s)
