"""NaN or inf in Theta or X_L at the fusion's core (planners.llm_nar.FusionDecider, the fusion node's decider):
the step acts on the other inputs, never on logits the NaN reached, and never crashes.

One NaN anywhere in Theta or X_L reaches every agent's logits (the attention mixes the agents): before, that
gave "stay" for every robot under greedy and shielded acting, labelled a fused decision, and a crash
("Probabilities contain NaN") under sample acting.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from llm_nar_ros.core.env import resolve_joint_action
from llm_nar_ros.core.params_file import read_params
from llm_nar_ros.fusion.checkpoint import DEFAULT_CHECKPOINT, load_fusion
from llm_nar_ros.nar.acting import ACTING_MODES
from llm_nar_ros.planners.llm_nar import FusionDecider, fused_logits
from llm_nar_ros.planners.nar import NarPlanner

ROOM = Path(__file__).resolve().parents[2] / "params" / "room-5x4_agents-4.yaml"
LLM_ACTIONS = [1, 3, 4, 2]      # up, left, right, down from the room's starts: legal and conflict-free


@pytest.fixture(scope="module")
def room():
    return read_params(ROOM)[1].instance


def _decider(room, mode: str, acting: str) -> FusionDecider:
    """A decider on the shipped weights, reset on the room instance (seed 0: two of them act alike)."""
    model, _ = load_fusion(DEFAULT_CHECKPOINT)
    decider = FusionDecider(model, NarPlanner(acting=acting, seed=0), mode)
    decider.reset(room)
    return decider


def _inputs(room):
    rng = np.random.default_rng(0)
    n = len(room.starts)
    theta = np.zeros((n, 6), np.float32)
    theta[np.arange(n), LLM_ACTIONS] = theta[:, 5] = 1.0
    return theta, rng.normal(size=(n, 128)).astype(np.float32)


def test_one_nan_reaches_every_agents_fused_logits(room):
    """Why a whole input is set aside, not only the agent with the NaN."""
    model, _ = load_fusion(DEFAULT_CHECKPOINT)
    theta, x_l = _inputs(room)
    theta[0, 0] = np.nan
    assert np.isnan(fused_logits(model.eval(), theta, x_l, None)).all(axis=1).all()


@pytest.mark.parametrize("bad", [np.nan, np.inf])
@pytest.mark.parametrize("acting", ACTING_MODES)
def test_a_theta_with_nan_or_inf_acts_on_the_nar_alone(room, acting, bad):
    theta, x_l = _inputs(room)
    theta[2, 1] = bad
    actions, source = _decider(room, "llm_nar", acting).decide(room.starts, theta=theta, x_l=x_l,
                                                               llm_actions=LLM_ACTIONS)
    assert source == "nar"
    assert actions == _decider(room, "llm_nar", acting).decide(room.starts, x_l=x_l)[0]


@pytest.mark.parametrize("acting", ACTING_MODES)
@pytest.mark.parametrize("mode", ["llm_nar", "nar"])
def test_an_x_l_with_nan_acts_on_the_llms_actions(room, mode, acting):
    theta, x_l = _inputs(room)
    x_l[1, 7] = np.nan
    actions, source = _decider(room, mode, acting).decide(room.starts, theta=theta, x_l=x_l,
                                                          llm_actions=LLM_ACTIONS)
    _, executed, _, _ = resolve_joint_action(room.grid, list(room.starts), LLM_ACTIONS)
    assert (actions, source) == (list(executed), "llm")


def test_nothing_usable_is_an_error_naming_the_input(room):
    _, x_l = _inputs(room)
    x_l[0, 0] = -np.inf
    with pytest.raises(ValueError, match="no input to decide on .*; X_L has NaN or inf values"):
        _decider(room, "nar", "shielded").decide(room.starts, x_l=x_l)
