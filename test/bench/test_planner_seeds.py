"""bench/planner_seeds.py: both planners per planner seed on one instance, the table of sums of costs, their
means and ratios, resumed from the rows already written."""

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))

import planner_seeds  # noqa: E402  (bench/planner_seeds.py)


def test_each_seed_of_both_planners_is_tabled_and_a_second_run_resumes(monkeypatch, tmp_path):
    calls = []

    def lacam3_stand_in(instance, time_limit_s, binary, seed=0, workdir=None):
        # Stand-in for the LaCAM3 binary (built by bench/build_lacam3.sh, not in the test run): a fixed cost.
        calls.append(seed)
        return {"solved": True, "soc": 1000 + seed, "first_solution_s": 0.1}

    monkeypatch.setattr(planner_seeds, "run_lacam3", lacam3_stand_in)
    out = tmp_path / "seeds.jsonl"
    argv = ["--cells", "random-32-32-10-32a", "--seeds", "0,1", "--budget", "2", "--out", str(out)]
    assert planner_seeds.main(argv) == 0
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert sorted((r["planner"], r["seed"]) for r in rows) == [("lacam", 0), ("lacam", 1), ("lacam3", 0),
                                                               ("lacam3", 1)]
    ours = {r["seed"]: r["soc"] for r in rows if r["planner"] == "lacam"}
    assert all(r["solved"] for r in rows) and calls == [0, 1]
    table = out.with_suffix(".md").read_text()
    ratio = f"{ours[0] / 1000:.3f} | {ours[1] / 1001:.3f} | {(ours[0] + ours[1]) / 2 / 1000.5:.3f} |"
    assert "| random-32-32-10-32a | lacam / LaCAM3 | " + ratio in table
    assert planner_seeds.main(argv) == 0 and calls == [0, 1]          # nothing re-run
    assert len(out.read_text().splitlines()) == 4
