"""The Tuned LLM section's fusion half: same episodes only, 'above both' as defined, the claim sentence from it."""

import json
from pathlib import Path

from llm_nar_ros.eval.report.results import load_results_dir
from llm_nar_ros.eval.report.tuned_fusion import beats, section_tuned_fusion

ROOT = Path(__file__).resolve().parents[2] / "bench" / "results"
CELLS = ("8x8-0pct-8a", "28x28-0pct-2a")


def _rows(path: Path, cells=CELLS, seeds=(0,)) -> list[dict]:
    rows = [json.loads(line) for line in path.read_text().splitlines() if line]
    return [r for r in rows if r["cell"] in cells and r["seed"] in seeds]


def _results(tmp_path, fused: list[dict], validation: dict | None = None):
    d = tmp_path / "results"
    (d / "tuned-llm").mkdir(parents=True)
    for name, rows in (("nar-shielded.jsonl", _rows(ROOT / "nar-shielded.jsonl", seeds=(0, 1))),
                       ("tuned-llm/llm-tuned-local.jsonl", _rows(ROOT / "tuned-llm" / "llm-tuned-local.jsonl")),
                       ("tuned-llm/llm_nar-tuned-onehot.jsonl", fused)):
        (d / name).write_text("".join(json.dumps(r) + "\n" for r in rows))
    if validation:
        (d / "tuned-llm" / "fusion-onehot.json").write_text(json.dumps(validation))
    return load_results_dir(d)


def _fused(success: dict, avg: dict) -> list[dict]:
    base = _rows(ROOT / "nar-shielded.jsonl")
    return [dict(r, success_rate=success[r["cell"]], average_step=avg[r["cell"]],
                 config=dict(r["config"], planner="llm_nar", theta="onehot", close_gates=False)) for r in base]


def test_above_both_is_success_first_then_average_step():
    assert beats({"success": 1.0, "avg_step": 0.9}, {"success": 0.9, "avg_step": 0.2})
    assert beats({"success": 1.0, "avg_step": 0.2}, {"success": 1.0, "avg_step": 0.3})
    assert not beats({"success": 1.0, "avg_step": 0.3}, {"success": 1.0, "avg_step": 0.3})   # a tie is not above


def test_the_claim_is_counted_on_the_shared_episodes_only(tmp_path):
    nar = {r["cell"]: r for r in _rows(ROOT / "nar-shielded.jsonl")}
    # above the NAR on the first cell (a lower average step at its success), a tie on the second
    success = {c: nar[c]["success_rate"] for c in CELLS}
    avg = {CELLS[0]: nar[CELLS[0]]["average_step"] - 0.05, CELLS[1]: nar[CELLS[1]]["average_step"]}
    text = "\n".join(section_tuned_fusion(_results(tmp_path, _fused(success, avg))))
    # NAR's seed 1 is left out: no LLM-NAR episode has it
    assert "on the 2 (cell, seed) episodes of LLM-NAR on the tuned LLM that every other file holds too (seeds 0..0;" \
        in text
    assert "holds only in part here:** LLM-NAR on the tuned LLM, one-hot Θ is above both" in text
    assert "on 1 of the 2 cells, and below the GNN-NAR alone on 0." in text
    text = "\n".join(section_tuned_fusion(_results(tmp_path / "b", _fused(success, {c: nar[c]["average_step"]
                                                                                        for c in CELLS}))))
    assert "does not hold here:** on none of the 2 cells" in text


def test_validation_counts_come_from_the_train_fusion_line(tmp_path):
    v = {"val_acc": 0.98, "val_nar_acc": 0.97, "val_llm_acc": 0.9, "val_agent_samples": 1000,
         "val_nar_wrong_fused_right": 17, "val_nar_right_fused_wrong": 7, "val_llm_right_nar_wrong": 25}
    nar = {r["cell"]: r for r in _rows(ROOT / "nar-shielded.jsonl")}
    res = _results(tmp_path, _fused({c: 0.0 for c in CELLS}, {c: nar[c]["average_step"] for c in CELLS}), v)
    text = "\n".join(section_tuned_fusion(res))
    assert "| one-hot Θ | 1000 | 98.00% | 97.00% | 90.00% | 17 | 7 | 25 |" in text
    assert "does not hold here" in text


def test_an_ablation_on_fewer_cells_neither_shrinks_the_table_nor_makes_the_claim(tmp_path):
    nar = {r["cell"]: r for r in _rows(ROOT / "nar-shielded.jsonl")}
    res = _results(tmp_path, _fused({c: nar[c]["success_rate"] for c in CELLS},
                                    {c: nar[c]["average_step"] for c in CELLS}))
    closed = [dict(r, success_rate=1.0, average_step=0.01, config=dict(r["config"], close_gates=True))
              for r in _fused({c: 1.0 for c in CELLS}, {c: 0.01 for c in CELLS}) if r["cell"] == CELLS[0]]
    (res.root / "tuned-llm" / "llm_nar-tuned-gate-closed.jsonl").write_text(
        "".join(json.dumps(r) + "\n" for r in closed))
    text = "\n".join(section_tuned_fusion(load_results_dir(res.root)))
    assert "on the 2 (cell, seed) episodes" in text
    row = next(line for line in text.splitlines() if line.startswith(f"| {CELLS[1]} |"))
    assert row.rstrip().endswith("| - |")                       # the ablation did not run there
    nar0 = nar[CELLS[0]]
    assert ("one-hot Θ, gates closed: mean success 100.00%, average step 0.010 on its 1 cells (the GNN-NAR alone "
            f"on them: {100 * nar0['success_rate']:.2f}%, {nar0['average_step']:.3f})") in text
    assert "does not hold here" in text                         # gates closed is not LLM-NAR's claim


def test_the_tuned_llm_alone_is_the_one_with_the_fusion_adapter(tmp_path):
    nar = {r["cell"]: r for r in _rows(ROOT / "nar-shielded.jsonl")}
    alone = _rows(ROOT / "tuned-llm" / "llm-tuned-local.jsonl")
    sha = alone[0]["config"]["adapter_sha256"]
    fused = [dict(r, config=dict(r["config"], adapter_sha256=sha))
             for r in _fused({c: nar[c]["success_rate"] for c in CELLS}, {c: nar[c]["average_step"] for c in CELLS})]
    res = _results(tmp_path, fused)
    # another adapter's run, sorted first: not the fusion's LLM, so not its "tuned LLM alone"
    other = [dict(r, success_rate=0.0, average_step=1.0, config=dict(r["config"], adapter_sha256="0" * 64))
             for r in alone]
    (res.root / "tuned-llm" / "llm-tuned-another.jsonl").write_text("".join(json.dumps(r) + "\n" for r in other))
    # the same adapter unsticking, sorted first too: it draws moves the fusion never sees, so not it either
    drawn = [dict(r, success_rate=0.0, average_step=1.0, config=dict(r["config"], unstick=2)) for r in alone]
    (res.root / "tuned-llm" / "llm-tuned-drawn.jsonl").write_text("".join(json.dumps(r) + "\n" for r in drawn))
    text = "\n".join(section_tuned_fusion(load_results_dir(res.root)))
    mine = {r["cell"]: r for r in alone}[CELLS[0]]
    row = next(line for line in text.splitlines() if line.startswith(f"| {CELLS[0]} |")).split(" | ")
    assert row[3] == f"{100 * mine['success_rate']:.2f}% / {mine['average_step']:.3f}"
