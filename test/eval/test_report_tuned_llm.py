"""The report's Tuned LLM section: the tuned LLM's cells against GPT-3.5-turbo's row, counted from the raw rows."""

import json
import shutil
from pathlib import Path

from llm_nar_ros.eval.paper import SUCCESS_RATE
from llm_nar_ros.eval.report.results import load_results_dir
from llm_nar_ros.eval.report.tuned_llm import section_tuned_llm

ROOT = Path(__file__).resolve().parents[2]
RECORD = ROOT / "bench" / "results" / "tuned-llm"


def _results(tmp_path, rows):
    d = tmp_path / "results" / "tuned-llm"
    d.mkdir(parents=True)
    (d / "llm-tuned-local.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    shutil.copy(RECORD / "history.json", d / "history.json")
    return load_results_dir(tmp_path / "results")


def test_the_count_against_gpt_is_the_raw_rows_count(tmp_path):
    rows = [json.loads(line) for line in (RECORD / "llm-tuned-local.jsonl").read_text().splitlines() if line]
    text = "\n".join(section_tuned_llm(_results(tmp_path, rows), ".."))
    by_cell: dict[str, list[float]] = {}
    for r in rows:
        by_cell.setdefault(r["cell"], []).append(r["success_rate"])
    won = 0
    for cell, rates in by_cell.items():
        r0 = next(r for r in rows if r["cell"] == cell)
        won += sum(rates) / len(rates) >= SUCCESS_RATE["GPT-3.5-turbo"][(r0["side"], r0["ratio"], r0["agents"])]
    assert f"at or above GPT-3.5-turbo on {won} of the {len(by_cell)} cells" in text
    assert "learning_curve.png" in text and "not tested here" in text


def test_a_cell_below_gpt_is_not_bold_and_one_above_is(tmp_path):
    rows = [json.loads(line) for line in (RECORD / "llm-tuned-local.jsonl").read_text().splitlines() if line]
    two = [dict(r, success_rate=1.0) for r in rows if r["cell"] == "8x8-0pct-8a"] + \
          [dict(r, success_rate=0.0) for r in rows if r["cell"] == "28x28-0pct-2a"]
    text = "\n".join(section_tuned_llm(_results(tmp_path, two), ".."))
    assert "| 8x8-0pct-8a | 75.00 | - | **100.00** (1 ep.) |" in text
    assert "| 28x28-0pct-2a | 100.00 | - | 0.00 (1 ep.) |" in text
    assert "on 1 of the 2 cells" in text


def test_two_tuned_runs_are_compared_on_the_same_episodes(tmp_path):
    rows = [json.loads(line) for line in (RECORD / "llm-tuned-local.jsonl").read_text().splitlines() if line]
    first = [r for r in rows if r["cell"] in ("8x8-0pct-4a", "28x28-0pct-2a")]   # 8x8-0pct-4a: seeds 0 and 1
    assert {r["seed"] for r in first if r["cell"] == "8x8-0pct-4a"} == {0, 1}
    second = [dict(r, success_rate=0.0, config=dict(r["config"], adapter=r["config"]["adapter"] + "-dagger",
                                                    unstick=2))
              for r in first if r["cell"] == "8x8-0pct-4a" and r["seed"] == 0]
    res = _results(tmp_path, first)
    (res.root / "tuned-llm" / "llm-tuned-again.jsonl").write_text("".join(json.dumps(r) + "\n" for r in second))
    text = "\n".join(section_tuned_llm(load_results_dir(res.root), ".."))
    seed0 = next(r for r in first if r["cell"] == "8x8-0pct-4a" and r["seed"] == 0)
    # the first run's column on 8x8-0pct-4a is its seed 0 only, the one episode the second run has
    assert f"| 8x8-0pct-4a | 90.63 | - | {'**' if seed0['success_rate'] >= 0.90625 else ''}" \
           f"{100 * seed0['success_rate']:.2f}" in text
    assert "(1 ep.) | 0.00 (1 ep.) |" in text
    assert "Mean success over the 1 cells every tuned run covers (the same episodes)" in text
    assert "smollm2-mapf-lora, local prompt, scored over all its 2 cells:" in text
    # the first run has more episodes than the cut: its own table over all of them, means from its raw rows
    both = [r["success_rate"] for r in first if r["cell"] == "8x8-0pct-4a"]
    assert "SmolLM2 + smollm2-mapf-lora, local prompt, scored on every episode it has " \
           "(`tuned-llm/llm-tuned-local.jsonl`, seeds 0..1;" in text
    ok = sum(both) / 2 >= 0.90625
    assert f"| 8x8-0pct-4a | 2 | {'**' if ok else ''}{100 * sum(both) / 2:.2f}{'**' if ok else ''} | 90.63 |" in text
    assert "smollm2-mapf-lora-dagger, local prompt, scored, unstick 2 on every episode" not in text
    # a run that unsticks says so in its label; the one that does not, not
    assert "SmolLM2 + smollm2-mapf-lora-dagger, local prompt, scored, unstick 2 |" in text
    assert "SmolLM2 + smollm2-mapf-lora, local prompt, scored |" in text
