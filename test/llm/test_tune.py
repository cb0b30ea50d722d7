"""Task-tuning the embedded LLM (``llm/tune.py``, ``llm/tune_data.py``, ``--llm-adapter``), with the real model.

A few states of 2 agents on the 8x8 empty map, a few LoRA steps at a high learning rate: enough for the loss
on those states to fall, not to plan.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from llm_nar_ros.cli import main as cli_main
from llm_nar_ros.core.grid import ACTIONS
from llm_nar_ros.llm.backends.embedded import EmbeddedBackend
from llm_nar_ros.llm.backends.options import BackendOptionError, backend_options
from llm_nar_ros.llm.backends.scoring import MOVE_WORDS, score_moves
from llm_nar_ros.llm.local_model import merged_model_directory
from llm_nar_ros.llm.tune import (TuneError, TuneOptions, example_tokens, move_loss, source_probabilities, train_llm,
                                  word_indices)
from llm_nar_ros.core.env import resolve_joint_action
from llm_nar_ros.core.errors import ConfigError
from llm_nar_ros.core.instance import generate_instance
from llm_nar_ros.llm.tune_data import (FROZEN_STEPS, TUNE_SEED_BASE, cell_index, collect_tune_data, load_states,
                                       local_examples, paper_example)

import torch  # noqa: E402


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("tune") / "data"
    collect_tune_data(root, [(8, 0.0, 2)], 3, sources=["cbs", "nar"], time_limit=2.0, progress=False)
    return root


@pytest.fixture(scope="module")
def backend():
    be = EmbeddedBackend(dtype="float32", threads=2, decoding="scored")
    yield be
    be.close()


def test_data_has_cbs_labels_history_and_a_manifest(data):
    manifest = json.loads((data / "manifest.json").read_text())
    assert {s["source"] for s in manifest["shards"]} == {"cbs", "nar"}
    assert manifest["episodes_per_cell"] == {"cbs": 3, "nar": 3} and "llm_rollout" not in manifest
    rows = load_states(data)
    assert len(rows) == manifest["states"] > 0
    for r in rows:
        assert len(r["positions"]) == len(r["labels"]) == 2
        assert len(r["history"]) == r["step"] % 5      # the rounds since the paper session's last reset
    # the paper prompt replays the rounds since the reset as user turns and one-line-per-agent replies
    row = next(r for r in rows if len(r["history"]) == 2)
    msgs, answers, labels = paper_example(row)
    assert [m["role"] for m in msgs] == ["system", "user", "assistant", "user", "assistant", "user"]
    assert msgs[2]["content"] == "\n".join(f"Agent {i + 1}: {ACTIONS[a]}" for i, a in enumerate(row["history"][0][1]))
    assert answers == ["Agent 1:", "Agent 2:"] and labels == row["labels"]
    convs, _, _ = local_examples(row)
    assert len(convs) == 2 and "Agent 2 at" in convs[1][1]["content"]


def test_collecting_again_writes_nothing(data):
    before = {p: p.stat().st_mtime_ns for p in data.rglob("*.jsonl.gz")}
    collect_tune_data(data, [(8, 0.0, 2)], 3, sources=["cbs", "nar"], time_limit=2.0, progress=False)
    assert {p: p.stat().st_mtime_ns for p in data.rglob("*.jsonl.gz")} == before


def test_source_weights_set_how_often_a_source_is_drawn():
    rows = [{"source": "cbs"}] * 3 + [{"source": "llm"}]
    assert source_probabilities(rows, None) is None
    p = source_probabilities(rows, {"llm": 3.0})     # cbs keeps weight 1: the one llm state is half the draws
    assert p.sum() == pytest.approx(1.0) and p[3] == pytest.approx(0.5)
    with pytest.raises(TuneError, match="nar"):
        source_probabilities(rows, {"nar": 2.0})
    with pytest.raises(TuneError, match="source_weights"):
        source_probabilities(rows, {"cbs": 0.0, "llm": 0.0})


def test_seeds_follow_the_cell_not_its_place_in_the_list():
    assert cell_index("8x8-0pct-2a", [(8, 0.0, 2)]) == 0
    assert cell_index("20x20-10pct-16a", [(8, 0.0, 2), (20, 0.1, 16)]) == 29   # the paper's last cell
    assert cell_index("8x8-0pct-3a", [(8, 0.0, 2), (8, 0.0, 3)]) == 31          # not a paper cell: 30 + place


def test_the_llm_source_is_the_llm_own_rollout_labelled_by_cbs(tmp_path, backend):
    root = tmp_path / "data"
    with pytest.raises(ConfigError, match="llm"):
        collect_tune_data(root, [(8, 0.1, 4)], 1, sources=["llm"], progress=False)
    manifest = collect_tune_data(root, [(8, 0.1, 4)], 1, sources=["llm"], time_limit=2.0, progress=False,
                                 llm=backend, llm_label="embedded, untuned", llm_max_steps=6)
    assert manifest["llm_rollout"]["backend"] == "embedded, untuned" and manifest["episodes_per_cell"] == {"llm": 1}
    rows = load_states(root)
    seed = TUNE_SEED_BASE + 1 + 10_000 * cell_index("8x8-10pct-4a", [])   # one seed on: never a validation one
    assert {r["seed"] for r in rows} == {seed} and seed % 10 != 0
    assert 1 <= len(rows) <= 6 and [r["step"] for r in rows] == list(range(len(rows)))
    inst = generate_instance(8, 0.1, 4, seed)
    assert rows[0]["positions"] == [list(p) for p in inst.starts]
    # each state is the previous one moved by the LLM's answer through the rules (the answer is the history's)
    for prev, row in zip(rows, rows[1:]):
        answer = row["history"][-1][1] if row["history"] else None
        if answer is not None:
            nxt, _, _, _ = resolve_joint_action(inst.grid, [tuple(p) for p in prev["positions"]], answer)
            assert [list(p) for p in nxt] == row["positions"]
    assert all(r["labelled"] for r in rows)
    if len(rows) < 6:   # stopped early: no agent moved for FROZEN_STEPS steps, or every agent got home
        last = rows[-1]["positions"]
        home = all(abs(p[0] - g[0]) + abs(p[1] - g[1]) <= 1 for p, g in zip(last, inst.goals))
        assert rows[-FROZEN_STEPS]["positions"] == last or home


@pytest.mark.parametrize("kind", ["paper", "local", "local-next"])
def test_the_training_pass_scores_what_scored_decoding_scores(data, backend, kind):
    row = load_states(data)[4]
    toks, labels = example_tokens(backend, row, kind, 4096)
    with torch.no_grad():
        loss, logp5 = move_loss(backend, toks, labels)
    backend.reset_cache()
    scored = score_moves(backend, toks)
    np.testing.assert_allclose(logp5, scored.logprobs, atol=1e-3)
    # the loss is the mean cross-entropy of CBS's move words among them
    want = -np.mean([scored.logprobs[i, MOVE_WORDS.index(ACTIONS[a])] for i, a in enumerate(labels)])
    assert float(loss) == pytest.approx(want, abs=1e-3)
    assert list(word_indices([0, 1, 2, 3, 4])) == [4, 0, 1, 2, 3]


@pytest.mark.slow
def test_train_llm_lowers_the_loss_saves_resumes_and_the_adapter_changes_scores(data, tmp_path):
    out = tmp_path / "run"
    opts = TuneOptions(steps=4, lr=3e-3, warmup=0, prompts=("local",), eval_every=4, save_every=2, val_states=2,
                       threads=2)
    history = train_llm(data, out, opts, progress=False, log=lambda m: None)
    assert len(history["loss"]) == 4
    assert (out / "last" / "state.json").is_file() and (out / "learning_curve.png").is_file()
    # resuming: the same run goes on from step 4, takes steps 4 and 5, and keeps the first four as they were
    history2 = train_llm(data, out, TuneOptions(**{**opts.__dict__, "steps": 6}), progress=False, log=lambda m: None)
    assert [r["step"] for r in history2["loss"]] == list(range(6))
    assert history2["loss"][:4] == history["loss"]
    with pytest.raises(TuneError, match="lr"):
        train_llm(data, out, TuneOptions(**{**opts.__dict__, "steps": 7, "lr": 1e-4}), progress=False)
    adapter = out / "adapter"
    assert (adapter / "adapter_config.json").is_file()
    # a run started from that adapter begins where it ended: step 0 (the same example) has a lower loss
    init = train_llm(data, tmp_path / "init", TuneOptions(**{**opts.__dict__, "steps": 1, "eval_every": 100,
                                                            "init_adapter": str(adapter)}),
                     progress=False, log=lambda m: None)
    assert init["loss"][0]["loss"] < history["loss"][0]["loss"] - 0.1
    with pytest.raises(TuneError, match="rank"):
        train_llm(data, tmp_path / "init4", TuneOptions(**{**opts.__dict__, "rank": 4, "init_adapter": str(adapter)}),
                  progress=False, log=lambda m: None)

    rows = [r for r in load_states(data) if r["seed"] % 10 != 0][:6]
    base = EmbeddedBackend(dtype="float32", threads=2, decoding="scored")
    tuned = EmbeddedBackend(dtype="float32", threads=2, decoding="scored", adapter=adapter)
    assert tuned.model_name.endswith("+adapter") and tuned.load_info["adapter"] == str(adapter)

    def mean_loss(be):
        with torch.no_grad():
            return np.mean([float(move_loss(be, *example_tokens(be, r, "local", 4096))[0]) for r in rows])

    assert mean_loss(tuned) < mean_loss(base) - 0.1
    toks, _ = example_tokens(base, rows[0], "local", 4096)
    a, b = score_moves(base, toks).logprobs, score_moves(tuned, toks).logprobs
    assert np.abs(a - b).max() > 0.05
    # the merged model directory (what `transformers serve` loads) scores as the adapter does
    merged = EmbeddedBackend(model_path=merged_model_directory(adapter, tmp_path / "merged"), dtype="float32",
                             threads=2, decoding="scored")
    np.testing.assert_allclose(score_moves(merged, toks).logprobs, b, atol=1e-3)
    for be in (base, tuned, merged):
        be.close()


def test_a_bad_adapter_is_rejected_naming_it(tmp_path):
    with pytest.raises(BackendOptionError) as err:
        backend_options("embedded", adapter=str(tmp_path / "missing"))
    assert err.value.field == "adapter"
    (tmp_path / "empty").mkdir()
    with pytest.raises(BackendOptionError, match="adapter_config.json"):
        backend_options("embedded", adapter=str(tmp_path / "empty"))
    assert backend_options("embedded", adapter="")[1].get("adapter") is None


def test_cli_bad_adapter_is_one_error_line_and_exit_2(tmp_path, capsys):
    rc = cli_main(["solve", "--random", "8", "--agents", "2", "--seed", "0", "--planner", "llm",
                   "--llm-adapter", str(tmp_path / "nope"), "--json"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    errors = [line for line in err if line.startswith("error:")]
    assert len(errors) == 1 and "--llm-adapter" in errors[0] and "nope" in errors[0]


@pytest.mark.parametrize("weights", ["llm", "llm=x", "=2"])
def test_cli_bad_source_weights_is_one_error_line_and_exit_2(tmp_path, capsys, weights):
    rc = cli_main(["train-llm", "--data", str(tmp_path / "none"), "--episodes", "0", "--out", str(tmp_path / "o"),
                   "--source-weights", weights])
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert rc == 2 and len(errors) == 1 and "--source-weights" in errors[0]
