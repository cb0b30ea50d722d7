"""Lifelong data aggregation: labels are CBS's first actions on the states the lifelong NAR visits, shards resume
and train together with the one-shot expert data, the maze maps are seeded mazes, the seeds are apart."""

import re

import numpy as np
import pytest

from llm_nar_ros.core.cbs import CBSOptions, solve_cbs
from llm_nar_ros.core.instance import MAPFInstance
from llm_nar_ros.core.plan import plan_actions
from llm_nar_ros.llm.collect import COLLECT_SEED_BASE
from llm_nar_ros.nar.aggregate import DAGGER_SEED_BASE
from llm_nar_ros.nar.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint
from llm_nar_ros.nar.data import TRAIN_SEED_BASE, DataCell, encode_fov, generate, load_shards
from llm_nar_ros.nar.features import FeatureSpec, state_features
from llm_nar_ros.eval.lifelong_dagger import (LIFELONG_SEED_BASE, LifelongCell, aggregate_lifelong, cell_seed,
                                           label_episode, maze_grid, training_map)
from llm_nar_ros.nar.model import NarConfig
from llm_nar_ros.nar.train import TrainOptions, train
from llm_nar_ros.planners.lifelong import distinct_goals, make_lifelong_planner


class Recording:
    """The lifelong planner, recording the state it is asked about at every step."""

    def __init__(self, inner):
        self.inner, self.seen = inner, {}

    def reset(self, grid, starts):
        self.inner.reset(grid, starts)

    def act(self, positions, goals, step):
        self.seen[step] = (list(positions), list(goals))
        return self.inner.act(positions, goals, step)


def test_labels_are_cbs_first_actions_on_the_visited_states():
    spec = load_checkpoint(DEFAULT_CHECKPOINT)[0].cfg.features
    grid = training_map("random", 7)
    planner = Recording(make_lifelong_planner("nar", seed=7))
    out, counts = label_episode(planner, grid, 6, 7, spec, steps=40, every=10, warmup=5, per_episode=3,
                                plan_steps=2, time_limit=2.0)
    assert counts["visited"] == 3 and counts["labelled"] == 3, counts
    assert sorted(set(out["step"])) == [5, 6, 15, 16, 25, 26]   # each labelled step and the next plan state
    assert len(planner.seen) == 40
    for t in (5, 15, 25):
        positions, goals = planner.seen[t]
        targets, _ = distinct_goals(grid, positions, goals)
        res = solve_cbs(MAPFInstance(grid, tuple(positions), tuple(targets)), CBSOptions(time_limit_s=2.0))
        for k in (0, 1):   # the visited state, then CBS's next state from there
            i = out["step"].index(t + k)
            cells = [p[min(k, len(p) - 1)] for p in res.paths]
            assert cells == positions or k, "the first sample is the state the policy visited"
            assert list(out["actions"][i]) == plan_actions(res.paths, k), f"step {t} + {k}"
            fov, adj = state_features(grid, cells, targets, spec)
            assert np.array_equal(out["fov"][i], encode_fov(fov, spec)), f"step {t} + {k}: another state's features"
            assert np.array_equal(out["adj"][i], adj.astype(np.uint8))


def test_shards_resume_and_train_with_the_one_shot_data(tmp_path):
    cell = LifelongCell("maze", 4)
    kw = dict(steps=20, every=6, warmup=2, per_episode=2, plan_steps=2, time_limit=2.0, episodes_per_shard=1,
              progress=False)
    m1 = aggregate_lifelong(tmp_path / "ll", [cell], 2, DEFAULT_CHECKPOINT, **kw)
    assert len(m1["shards"]) == 2 and m1["states"] > 0 and m1["labelled_this_run"] > 0
    m2 = aggregate_lifelong(tmp_path / "ll", [cell], 2, DEFAULT_CHECKPOINT, **kw)
    assert m2["visited_this_run"] == 0 and m2["states"] == m1["states"]
    _, shards = load_shards(tmp_path / "ll")
    assert sorted({int(i) for s in shards for i in s["instance"]}) == [cell_seed(cell), cell_seed(cell) + 1]
    assert all(s["fov"].shape[1:3] == (4, 4) for s in shards)

    spec = FeatureSpec()   # the shipped checkpoint's, so both directories are of one spec
    one_shot = generate(tmp_path / "nar", [DataCell(5, 0.0, 2)], 3, spec, workers=1, progress=False)
    lines = []
    cfg = NarConfig(features=spec, cnn_channels=(8, 8, 8), cnn_out=16, feature_dim=16, mlp_hidden=16)
    train([tmp_path / "nar", tmp_path / "ll"], tmp_path / "run",
          TrainOptions(epochs=1, batch_agents=16, warmup_steps=1, threads=1, max_batches_per_epoch=2), cfg,
          progress=False, log=lines.append)
    got = re.match(r"data: (\d+) train states .*, (\d+) validation states", lines[0])
    assert got and int(got[1]) + int(got[2]) == one_shot["states"] + m1["states"], lines[0]


def test_maze_maps_are_seeded_connected_mazes():
    a, b = maze_grid(17, np.random.default_rng(3)), maze_grid(17, np.random.default_rng(3))
    assert np.array_equal(a.blocked, b.blocked)
    assert not np.array_equal(a.blocked, maze_grid(17, np.random.default_rng(4)).blocked)
    label = a.components()
    assert set(np.unique(label[label >= 0])) == {0}, "a maze must be one connected piece"
    assert a.blocked[1::2, 1::2].all() and not a.blocked[::2, ::2].any()   # pillars and lattice cells
    assert 0.3 < a.blocked.mean() < 0.45   # pillars plus the walls left standing
    with pytest.raises(ValueError, match="odd"):
        maze_grid(16, np.random.default_rng(0))


def test_seeds_are_apart_from_every_other_data_set():
    firsts = [cell_seed(LifelongCell(k, n)) for k in ("random", "maze") for n in (1, 99)]
    assert min(firsts) >= LIFELONG_SEED_BASE and max(firsts) + 1_000 <= LIFELONG_SEED_BASE + 1_000_000
    assert LIFELONG_SEED_BASE >= max(TRAIN_SEED_BASE, DAGGER_SEED_BASE, COLLECT_SEED_BASE) + 1_000_000
    assert len(set(firsts)) == 4
    with pytest.raises(ValueError, match="unknown"):
        LifelongCell("warehouse", 8)
