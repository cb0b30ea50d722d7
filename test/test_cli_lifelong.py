"""`llm-nar lifelong`, called in-process: every planner on a small map, a LoRR problem, the output files, resume,
and bad input (exit 2 naming what is wrong)."""

import json
from pathlib import Path

import pytest

from llm_nar_ros.cli import main

ROOT = Path(__file__).resolve().parents[1]
MAZE = ROOT / "data" / "lorr" / "example_problems" / "maze.domain" / "maze-example_40.json"
MAP = "\n".join(["..........", "..@@......", "......@...", "..........", "...@......",
                 "......@@..", "..........", ".@........", "..........", ".........."])
REQUIRED = {"tasks_finished", "throughput_per_step", "plan_time_p50_s", "plan_time_p95_s", "executed_collisions",
            "seed"}


@pytest.fixture
def small_map(tmp_path):
    p = tmp_path / "ten.txt"
    p.write_text(MAP)
    return p


def run_json(capsys, argv):
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 0, err
    last = json.loads(out.strip().splitlines()[-1])
    assert REQUIRED <= set(last)
    return last, err


@pytest.mark.parametrize("planner, robots, steps", [("pibt", 6, 60), ("pibt_lns", 6, 40), ("nar", 6, 60),
                                                    ("lacam", 6, 60),
                                                    ("lacam_nar", 6, 40), ("cbs", 4, 40), ("llm_nar", 2, 4)])
def test_every_planner_runs_on_a_small_map(capsys, small_map, tmp_path, planner, robots, steps):
    out = tmp_path / "run"
    m, err = run_json(capsys, ["lifelong", "--map", str(small_map), "--agents", str(robots), "--planner", planner,
                               "--steps", str(steps), "--seed", "1", "--out", str(out), "--json", "--no-progress"]
                        + (["--time-limit", "2"] if planner in ("lacam", "lacam_nar", "cbs") else []))
    assert "seed 1" in err and m["seed"] == 1 and m["steps"] == steps
    assert m["executed_collisions"] == 0
    if planner != "llm_nar":   # 2 robots, 4 steps (the embedded LLM takes about a second a step): too short
        assert m["tasks_finished"] > 0
    lorr = json.loads((out / "lorr_output.json").read_text())
    assert lorr["numTaskFinished"] == m["tasks_finished"] and len(lorr["plannerTimes"]) == steps
    assert all(len(e) == 4 for e in lorr["events"]) and (out / "throughput.png").stat().st_size > 1000


def test_a_lorr_problem_runs_with_its_pool_and_resumes(capsys, tmp_path):
    out = tmp_path / "maze"
    base = ["lifelong", "--problem", str(MAZE), "--planner", "pibt", "--seed", "0", "--out", str(out), "--json",
            "--no-progress"]
    whole, _ = run_json(capsys, base + ["--steps", "120"])
    assert whole["robots"] == 40 and whole["errands_finished"] > whole["tasks_finished"] > 0
    assert 0 < whole["task_latency_p50_steps"] <= whole["task_latency_p95_steps"]
    again = tmp_path / "maze2"
    first, _ = run_json(capsys, [a if a != str(out) else str(again) for a in base] + ["--steps", "100"])
    assert first["resumed_at_step"] == 0
    second, _ = run_json(capsys, [a if a != str(out) else str(again) for a in base] + ["--steps", "120"])
    assert second["resumed_at_step"] == 100 and not second["resumed_planner_reset"]
    for key in ("tasks_finished", "errands_finished", "task_latency_p50_steps"):
        assert second[key] == whole[key], key             # a resumed run is the uninterrupted run


def test_the_first_n_robots_of_a_problem(capsys, tmp_path):
    m, _ = run_json(capsys, ["lifelong", "--problem", str(MAZE), "--agents", "10", "--planner", "pibt",
                             "--steps", "5", "--out", str(tmp_path / "o"), "--json", "--no-progress"])
    assert m["robots"] == 10


@pytest.mark.parametrize("argv, message", [
    (["--agents", "3"], "give --problem LORR.json or --map FILE"),
    (["--map", "MAP"], "--map needs --agents N"),
    (["--map", "MAP", "--agents", "500"], "500 agents but the largest connected component has"),
    (["--problem", "BAD"], "BAD.json:1: not JSON"),
    (["--map", "MAP", "--agents", "20", "--planner-override", "cbs"], "cbs serves at most 16 robots"),
    (["--map", "MAP", "--agents", "2", "--commit", "3"], "--commit and --time-limit apply to the windowed planners"),
])
def test_bad_input_exits_2_naming_it(capsys, small_map, tmp_path, argv, message):
    bad = tmp_path / "BAD.json"
    bad.write_text("{")
    planner = "pibt"
    if "--planner-override" in argv:
        planner = argv[argv.index("--planner-override") + 1]
        argv = argv[:argv.index("--planner-override")]
    argv = [str(small_map) if a == "MAP" else str(bad) if a == "BAD" else a for a in argv]
    rc = main(["lifelong", *argv, "--planner", planner, "--steps", "3", "--out", str(tmp_path / "o"),
               "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and message in err, err


def test_tpg_with_delays_in_ticks(capsys, small_map, tmp_path):
    out = tmp_path / "tpg"
    m, err = run_json(capsys, ["lifelong", "--map", str(small_map), "--agents", "6", "--planner", "pibt",
                               "--steps", "60", "--seed", "2", "--out", str(out), "--json", "--no-progress",
                               "--execution", "tpg", "--delays", "0.05,2,6"])
    assert "seed 2" in err and "execution tpg, delays 0.05,2,6 (steps are ticks)" in err
    assert (m["execution"], m["delays"], m["steps"], m["seed"]) == ("tpg", "0.05,2,6", 60, 2)
    assert m["executed_collisions"] == 0 and m["tasks_finished"] > 0 and m["holds"] > 0
    assert json.loads((out / "metrics.json").read_text())["window_remakes"] == m["window_remakes"] > 0


def test_seeds_run_serially_and_on_two_dask_workers_alike(capsys, small_map, tmp_path):
    """--seeds 3: one run per seed in OUT/s<seed>, and their mean; on --workers 2 (a local Dask cluster) the same
    runs, each seed once."""
    def seeds(out, *extra):
        rc = main(["lifelong", "--map", str(small_map), "--agents", "6", "--planner", "pibt", "--steps", "40",
                   "--seeds", "3", "--seed", "4", "--out", str(out), "--no-progress", "--json", *extra])
        o, e = capsys.readouterr()
        assert rc == 0, e
        return json.loads(o.strip().splitlines()[-1]), e

    serial, _ = seeds(tmp_path / "serial")
    spread, err = seeds(tmp_path / "dask", "--workers", "2")
    assert "a local cluster of 2 worker processes" in err
    assert serial["seeds"] == spread["seeds"] == [4, 5, 6]
    assert [(r["seed"], r["tasks_finished"]) for r in serial["runs"]] == \
        [(r["seed"], r["tasks_finished"]) for r in spread["runs"]]
    assert serial["mean"] == spread["mean"]
    for s in (4, 5, 6):
        assert json.loads((tmp_path / "dask" / f"s{s}" / "metrics.json").read_text())["seed"] == s
    assert json.loads((tmp_path / "dask" / "seeds.json").read_text())["seeds"] == [4, 5, 6]
