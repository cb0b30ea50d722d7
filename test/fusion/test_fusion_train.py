"""Fusion training on real collect-llm shards (loopback OpenAI server, the shipped GNN-NAR), checkpoints,
and the train-fusion command."""

import json

import numpy as np
import pytest
import torch

from llm_nar_ros.fusion.checkpoint import (FusionCheckpointError, check_fits_nar, load_fusion, save_fusion)
from llm_nar_ros.fusion.data import FusionDataError, load_fusion_data, slice_theta
from llm_nar_ros.fusion.model import FusionConfig, FusionNet
from llm_nar_ros.fusion.train import FusionTrainOptions, evaluate, split, train_fusion
from llm_nar_ros.llm.backends.http import HttpBackend
from llm_nar_ros.llm.collect import collect
from llm_nar_ros.nar.checkpoint import load_checkpoint

CELL = [(6, 0.0, 3)]


@pytest.fixture(scope="module")
def nar():
    model, _ = load_checkpoint()
    return model


@pytest.fixture
def dataset(tmp_path, chat_server):
    # an LLM that always says the same thing: the fusion must learn from X_L to beat it
    for _ in range(2000):
        chat_server.push_completion("Agent 1: up\nAgent 2: left\nAgent 3: stay")
    backend = HttpBackend(chat_server.url, "m", timeout_s=60)
    collect(tmp_path, backend, CELL, 10, sources=["cbs"], episodes_per_shard=5, seed=100, progress=False,
            backend_label="http m")
    backend.close()
    return tmp_path


def test_data_joins_theta_with_the_nar_view(dataset, nar):
    groups, info = load_fusion_data([dataset], nar, "onehot", progress=False)
    (g,) = groups
    assert (info["cases"], info["val_cases"]) == (8, 2) and g.agents == 3
    assert info["theta_width"] == 6 and info["nar_dim"] == 128
    assert g.theta.shape[1:] == (3, 6) and g.x_l.shape[1:] == (3, 128) and g.adj.shape[1:] == (3, 3)
    assert g.adj[:, range(3), range(3)].all()                 # self always linked
    assert (g.nar_logits.argmax(-1) == g.labels).mean() > 0.7  # the shipped NAR imitates CBS
    few, info = load_fusion_data([dataset], nar, "onehot", max_cases=3, progress=False)
    assert len(np.unique(few[0].instance)) == 5 and info["cases"] == 3   # validation cases are all kept
    with pytest.raises(FusionDataError, match="--theta hidden"):
        load_fusion_data([dataset], nar, "hidden", progress=False)
    with pytest.raises(FusionDataError, match="no manifest"):
        load_fusion_data([dataset / "nowhere"], nar, "onehot", progress=False)


def test_slice_theta_of_both():
    both = np.arange(2 * 3 * 10).reshape(2, 3, 10)
    assert slice_theta(both, "both", "onehot").shape == (2, 3, 6)
    assert slice_theta(both, "both", "hidden").shape == (2, 3, 4)
    with pytest.raises(FusionDataError, match="'dist' needs a dataset collected with"):
        slice_theta(both, "both", "dist")


def test_slice_theta_of_all_gives_every_kind():
    full = np.arange(2 * 3 * 16).reshape(2, 3, 16)   # onehot 6, dist 6, hidden 4
    np.testing.assert_array_equal(slice_theta(full, "all", "onehot"), full[..., :6])
    np.testing.assert_array_equal(slice_theta(full, "all", "dist"), full[..., 6:12])
    np.testing.assert_array_equal(slice_theta(full, "all", "hidden"), full[..., 12:])
    np.testing.assert_array_equal(slice_theta(full, "all", "both"), np.concatenate([full[..., :6], full[..., 12:]], -1))


def test_a_short_training_lowers_the_loss_opens_the_gates_and_uses_x_l(dataset, nar, tmp_path):
    groups, info = load_fusion_data([dataset], nar, "onehot", progress=False)
    train_g, val_g = split(groups, 5)
    cfg = FusionConfig(theta_dim=6, nar_dim=128, d_model=64)
    torch.manual_seed(0)
    before = evaluate(FusionNet(cfg), val_g)["loss"]
    opts = FusionTrainOptions(steps=300, eval_every=100, warmup_steps=20, d_model=64, batch_states=16)
    res = train_fusion(groups, info, tmp_path / "run", opts, meta={"nar": {"feature_dim": 128}}, progress=False)
    h = res["history"]
    assert h[-1]["train_loss"] < h[0]["train_loss"] and min(x["val_loss"] for x in h) < before
    assert max(abs(a) for a, _ in h[-1]["gates"]) > 0.01
    model, meta = load_fusion(res["best"])
    assert meta["nar"]["feature_dim"] == 128 and meta["data"]["cases"] == 8
    theta, x_l, adj, _ = groups[0].tensors(np.arange(8))
    with torch.no_grad():
        a = model(theta, x_l, cross_mask=adj)
        b = model(theta, x_l + torch.randn_like(x_l), cross_mask=adj)
    assert not torch.allclose(a, b, atol=1e-4)   # trained: the output depends on X_L
    model.close_gates()
    with torch.no_grad():
        assert torch.equal(model(theta, x_l, cross_mask=adj), model(theta, x_l + 1.0, cross_mask=adj))
    for name in ("best.pt", "last.pt", "history.json", "learning_curve.png"):
        assert (tmp_path / "run" / name).is_file()
    v = evaluate(load_fusion(res["best"])[0], val_g)
    # the corrections and breakages are counts whose difference is the accuracy gained over the NAR
    gained = v["nar_wrong_fused_right"] - v["nar_right_fused_wrong"]
    assert gained == round((v["acc"] - v["nar_acc"]) * v["agent_samples"])
    assert 0 <= v["llm_right_nar_wrong"] <= round((1 - v["nar_acc"]) * v["agent_samples"])
    assert h[-1]["val_agent_samples"] == v["agent_samples"]
    again = train_fusion(groups, info, tmp_path / "run", opts, progress=False)   # resumes: nothing to do
    assert [x["step"] for x in again["history"]] == [x["step"] for x in h]


def test_checkpoint_round_trip_and_width_checks(tmp_path):
    model = FusionNet(FusionConfig(theta_dim=6, nar_dim=32, d_model=32))
    path = save_fusion(tmp_path / "f.pt", model, {"note": "x"})
    back, meta = load_fusion(path)
    assert meta == {"note": "x"} and back.cfg == model.cfg
    for k, v in model.state_dict().items():
        assert torch.equal(v, back.state_dict()[k])
    with pytest.raises(FusionCheckpointError, match="feature_dim 128"):
        check_fits_nar(back, 128, str(path))
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(FusionCheckpointError, match="junk.pt"):
        load_fusion(tmp_path / "junk.pt")
    with pytest.raises(FusionCheckpointError, match="no such"):
        load_fusion(tmp_path / "missing.pt")


def test_train_fusion_cli(dataset, tmp_path, capsys):
    from llm_nar_ros.cli import main

    rc = main(["train-fusion", "--data", str(dataset), "--steps", "40", "--eval-every", "20", "--d-model", "32",
               "--out", str(tmp_path / "cli"), "--ship", str(tmp_path / "shipped.pt"), "--no-progress"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 0 and out["steps"] == 40 and out["cases"] == 8 and (tmp_path / "shipped.pt").is_file()
    assert main(["train-fusion", "--data", str(tmp_path / "none"), "--steps", "1", "--out", str(tmp_path / "x"),
                 "--no-progress"]) == 2
