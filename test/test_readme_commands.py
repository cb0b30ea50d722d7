"""The README's command families, run as a new user runs them: in a fresh clone, short versions of the long
ones. Each must succeed, put its output where the README says, and leave `git status` of the clone clean
(measuring never rewrites what is committed; `llm-nar report` on the committed results renders them again
byte for byte)."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def clone(tmp_path):
    if not (ROOT / ".git").exists():   # a directory in a clone, a file in a worktree
        pytest.fail(f"{ROOT} is not a git checkout: this test clones it (git clone, as the README starts); run the "
                    "suite from a clone of the repository")
    path = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", "--no-hardlinks", str(ROOT), str(path)], check=True)
    return path


def git_status(path: Path) -> str:
    return subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"], cwd=path,
                          capture_output=True, text=True, check=True).stdout


@pytest.mark.slow
def test_readme_command_families_run_from_a_clone_and_leave_it_clean(clone, chat_server):
    # The clone has no build of its own: `llm-nar` is the installed one on PATH (scripts/env.sh), run with the
    # clone as its working directory, as the README's commands are.
    env = dict(os.environ, PYTHONUNBUFFERED="1")

    def run(cmd: str, timeout: float = 600) -> subprocess.CompletedProcess:
        proc = subprocess.run(shlex.split(cmd), cwd=clone, env=env, capture_output=True, text=True, timeout=timeout)
        assert proc.returncode == 0, f"{cmd}\n{proc.stderr[-3000:]}"
        return proc

    # Solving (README "Using it", "Fleet scale"): the shipped maps, a plot under out/.
    run("llm-nar solve --map test/data/maps/random-32-32-10.map --scen test/data/maps/random-32-32-10-random-1.scen "
        "--agents 20 --time-limit 30 --plot out/paths.png")
    assert (clone / "out" / "paths.png").stat().st_size > 0
    solved = json.loads(run("llm-nar solve --random 32 --obstacles 0.1 --agents 100 --planner lacam_nar "
                            "--first-solution --json").stdout)
    assert solved["solved"] and solved["seed"] == 0

    # Measuring (README "Results"): a fresh directory under out/evaluate/, the record untouched.
    run("llm-nar evaluate --planner expert --cells 8x8-0pct-2a --episodes 2 --no-progress")
    assert len(list((clone / "out" / "evaluate").glob("*/expert.jsonl"))) == 1

    # Lifelong (README "Lifelong MAPF"): a LoRR example, short; the output folder under out/lifelong/.
    m = json.loads(run("llm-nar lifelong --problem data/lorr/example_problems/maze.domain/maze-example_40.json "
                       "--planner pibt --steps 30 --seed 0 --json --no-progress").stdout.splitlines()[-1])
    assert m["robots"] == 40 and m["executed_collisions"] == 0
    assert (clone / "out" / "lifelong" / "maze-example_40-pibt-s0" / "lorr_output.json").exists()

    # Fusion data and training (README "The LLM for MAPF", "LLM-NAR: the fusion"), short.
    for _ in range(60):
        chat_server.push_completion("Agent 1: stay\nAgent 2: stay")
    run(f"llm-nar collect-llm --cells 5x5-0pct-2a --episodes 1 --sources cbs --backend http --base-url "
        f"{chat_server.url} --model m")
    assert len(list((clone / "out" / "collect-llm").glob("*/manifest.json"))) == 1
    run("llm-nar train-fusion --data data/llm,data/llm-more --out out/fusion-train --threads 1 --steps 4 "
        "--eval-every 2 --no-progress")
    assert (clone / "out" / "fusion-train" / "best.pt").is_file()

    # GNN-NAR data and training (README "The GNN-NAR"), short: data/nar is not committed.
    run("llm-nar gen-data --out data/nar --instances 1 --workers 1 --no-extra")
    run("llm-nar train-nar --data data/nar --out out/nar-train/main --epochs 1 --max-batches 2")

    # A benchmark without --record (README "The CBS expert"): into out/bench/, not bench/results/.
    run("python bench/cbs.py --instances 1 --cells 8x8-0%:2", timeout=300)
    assert len(list((clone / "out" / "bench" / "cbs").glob("*/*.md"))) == 1

    # README "Recording and replaying runs" (a bring-up recorded by `--record` and by record.sh, `llm-nar replay`
    # of its bag, replay.sh) runs in test/test_graph.py (test_expert_graph_records_and_its_replay_gives_every_
    # step_again), the bags named relative to the caller's working directory as here: one bring-up for both.

    # The report (README "Results"): the committed raw results render to the committed page and figures.
    run("llm-nar report")

    assert git_status(clone) == "", git_status(clone)
