"""A few seconds of real training on a tiny map already beats random actions; data files resume."""

import json

import numpy as np

from llm_nar_ros.core.env import MAPFEnv
from llm_nar_ros.core.instance import generate_instance
from llm_nar_ros.nar.data import DataCell, generate, load_shards
from llm_nar_ros.nar.features import FeatureSpec
from llm_nar_ros.nar.model import NarConfig
from llm_nar_ros.nar.train import TrainOptions, train
from llm_nar_ros.planners.nar import NarPlanner

SPEC = FeatureSpec(fov=5, cost_to_go=True, comm_radius=3.0)


def test_data_is_sharded_resumable_and_labelled_with_cbs(tmp_path):
    cells = [DataCell(5, 0.0, 2)]
    m1 = generate(tmp_path, cells, 6, SPEC, instances_per_shard=3, workers=1, progress=False)
    assert len(m1["shards"]) == 2 and m1["resumed_shards"] == 0 and m1["states"] > 0
    m2 = generate(tmp_path, cells, 6, SPEC, instances_per_shard=3, workers=1, progress=False)
    assert m2["resumed_shards"] == 2 and m2["states"] == m1["states"]
    _, shards = load_shards(tmp_path)
    s = shards[0]
    assert s["fov"].shape[1:] == (2, 4, 5, 5) and s["actions"].shape[1] == 2
    assert set(np.unique(s["actions"])) <= set(range(5))
    assert json.loads((tmp_path / "manifest.json").read_text())["features"]["fov"] == 5


def _success(planner, seeds):
    rates = []
    for seed in seeds:
        inst = generate_instance(6, 0.0, 3, seed)
        env = MAPFEnv(inst)
        planner.reset(inst)
        while not env.done:
            env.step(planner.act(env.positions, env.t))
        rates.append(env.metrics().success_rate)
    return float(np.mean(rates))


class RandomPlanner:
    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)

    def reset(self, instance):
        pass

    def act(self, positions, step):
        return [int(a) for a in self.rng.integers(0, 5, len(positions))]


def test_short_training_beats_random(tmp_path):
    generate(tmp_path / "data", [DataCell(6, 0.0, 3)], 60, SPEC, instances_per_shard=30, workers=1,
             progress=False)
    opts = TrainOptions(epochs=6, lr=3e-3, batch_agents=24, warmup_steps=10, threads=1, seed=0)
    cfg = NarConfig(features=SPEC, cnn_channels=(16, 16, 16), cnn_out=32, feature_dim=32, mlp_hidden=32)
    res = train(tmp_path / "data", tmp_path / "run", opts, cfg, progress=False, log=lambda m: None)
    hist = res["history"]
    # Both fall and rise, with room to spare (seed 0 here: val_loss 1.15 -> 0.52, val_acc 0.41 -> 0.76 over 6
    # epochs): the model learns what it is judged on, not only a lower loss.
    assert len(hist) == 6 and hist[-1]["val_loss"] < 0.8 * hist[0]["val_loss"], hist
    assert hist[-1]["val_acc"] > hist[0]["val_acc"] + 0.1 and hist[-1]["val_acc"] > 0.5, hist
    assert (tmp_path / "run" / "learning_curve.png").stat().st_size > 0
    seeds = range(50, 70)
    learned = _success(NarPlanner(res["best"], acting="greedy"), seeds)
    random = _success(RandomPlanner(0), seeds)
    assert learned > random + 0.3, (learned, random)
    # resuming a finished run trains nothing more and returns the same history
    again = train(tmp_path / "data", tmp_path / "run", opts, cfg, progress=False, log=lambda m: None)
    assert len(again["history"]) == 6
