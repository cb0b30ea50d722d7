"""The LLM-NAR planner: fused decisions over a real loopback LLM server, NAR-only steps on LLM failures,
and start-up checks of the fusion checkpoint against the NAR and the LLM."""

import pytest
import torch

from llm_nar_ros.core.env import MAPFEnv
from llm_nar_ros.core.instance import generate_instance
from llm_nar_ros.fusion.checkpoint import FusionCheckpointError, save_fusion
from llm_nar_ros.fusion.model import FusionConfig, FusionNet
from llm_nar_ros.llm.backends.http import HttpBackend
from llm_nar_ros.planners import make_planner
from llm_nar_ros.planners.llm_nar import LlmNarPlanner


@pytest.fixture
def fusion_file(tmp_path):
    torch.manual_seed(0)
    model = FusionNet(FusionConfig(theta_dim=6, nar_dim=128, d_model=32))
    with torch.no_grad():
        for layer in model.layers:
            layer.gate_attn.fill_(1.0)
    return save_fusion(tmp_path / "fusion.pt", model)


def _episode(planner, inst):
    env = MAPFEnv(inst)
    planner.reset(inst)
    while not env.done:
        actions = planner.act(env.positions, env.t)
        out = env.step(actions)
        assert tuple(actions) == out.executed   # the planner's answer obeys the rules as it stands
    return env.metrics()


def test_llm_nar_runs_an_episode_and_counts_nar_only_steps(fusion_file, chat_server):
    inst = generate_instance(8, 0.1, 3, 5)
    chat_server.push_completion("Agent 1: up\nAgent 2: up\nAgent 3: up")
    chat_server.push(500, body="boom")           # one failed round (the backend retries once, then falls back)
    chat_server.push(500, body="boom")
    for _ in range(200):
        chat_server.push_completion("Agent 1: stay\nAgent 2: left\nAgent 3: right")
    backend = HttpBackend(chat_server.url, "m", timeout_s=60, retries=1)
    planner = make_planner("llm_nar", backend=backend, fusion_checkpoint=fusion_file)
    m = _episode(planner, inst)
    st = planner.stats()
    assert st["llm"]["fallbacks"] == 1 and st["fusion"]["nar_only_steps"] == 1
    assert st["fusion"]["decisions"] == 3 * (st["llm"]["rounds"] - 1)
    assert m.steps >= 1 and planner.last_logits.shape == (3, 5)
    backend.close()


def test_fusion_that_does_not_fit_the_nar_fails_at_start(tmp_path, chat_server):
    bad = save_fusion(tmp_path / "bad.pt", FusionNet(FusionConfig(theta_dim=6, nar_dim=64, d_model=32)))
    backend = HttpBackend(chat_server.url, "m", timeout_s=60)
    with pytest.raises(FusionCheckpointError, match="feature_dim 128"):
        LlmNarPlanner(backend, bad)
    hidden = save_fusion(tmp_path / "hidden.pt", FusionNet(FusionConfig(theta_kind="hidden", theta_dim=576,
                                                                      nar_dim=128, d_model=32)))
    with pytest.raises(ValueError, match="hidden states"):
        LlmNarPlanner(backend, hidden)      # an HTTP server exposes no hidden states
    backend.close()


def test_fusion_decider_degrades_to_whichever_input_arrived(fusion_file):
    import numpy as np

    from llm_nar_ros.fusion.checkpoint import load_fusion
    from llm_nar_ros.planners.llm_nar import FusionDecider
    from llm_nar_ros.planners.nar import NarPlanner

    inst = generate_instance(8, 0.0, 3, 2)
    nar = NarPlanner()
    nar.reset(inst)
    _, x_l = nar.infer(inst.starts)
    theta = np.zeros((3, 6), np.float32)
    theta[:, 0] = theta[:, 5] = 1.0
    fusion, _ = load_fusion(fusion_file)
    d = FusionDecider(fusion, NarPlanner(), "llm_nar")
    d.reset(inst)
    acts, src = d.decide(inst.starts, theta=theta, x_l=x_l, llm_actions=[0, 0, 0])
    assert src == "llm_nar" and len(acts) == 3
    assert d.decide(inst.starts, x_l=x_l)[1] == "nar"                      # the LLM missed its deadline
    assert d.decide(inst.starts, theta=theta, llm_actions=[1, 1, 1])[1] == "llm"   # the NAR did
    with pytest.raises(ValueError, match="x_l has 2 agents"):
        d.decide(inst.starts, theta=theta, x_l=x_l[:2], llm_actions=[0, 0, 0])
    with pytest.raises(ValueError, match="no input"):
        d.decide(inst.starts)
    only_llm = FusionDecider(fusion, NarPlanner(), "llm")
    only_llm.reset(inst)
    assert only_llm.decide(inst.starts, theta=theta, x_l=x_l, llm_actions=[0, 0, 0]) == ([0, 0, 0], "llm")
    only_nar = FusionDecider(fusion, NarPlanner(), "nar")
    only_nar.reset(inst)
    assert only_nar.decide(inst.starts, theta=theta, x_l=x_l, llm_actions=[0, 0, 0])[1] == "nar"
