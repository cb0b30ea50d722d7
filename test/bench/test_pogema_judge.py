"""bench/pogema/judge.py: POGEMA's own lifelong environment, our planner behind ``llm-nar policy-server``.

The judge runs as it is meant to, under .venv-pogema (``make test`` builds it) on the published experiment file
of the random maps; its pure parts (the experiment's reading, the collision count) are also checked here, in
the project's venv, where pyyaml and tqdm are at the same pins and pogema is not needed to import the script.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PYTHON = ROOT / ".venv-pogema" / "bin" / "python"
JUDGE = ROOT / "bench" / "pogema" / "judge.py"
SETS = ROOT / "bench" / "pogema" / "lifelong"
RANDOM, RANDOM_MAPS = SETS / "01-random.yaml", SETS / "01-random-maps.yaml"
sys.path.insert(0, str(JUDGE.parent))

import judge  # noqa: E402  (bench/pogema/judge.py)


def run_judge(*argv, experiment=RANDOM, maps=RANDOM_MAPS) -> subprocess.CompletedProcess:
    assert PYTHON.exists(), ".venv-pogema is missing: `make pogema` (a prerequisite of `make test`) builds it"
    return subprocess.run([str(PYTHON), str(JUDGE), str(experiment), str(maps), *map(str, argv)],
                          capture_output=True, text=True, timeout=600, cwd=ROOT)


def test_two_random_maps_of_8_agents_scored_by_pogema_then_resumed(tmp_path):
    out = tmp_path / "judge"
    first = run_judge("--planner", "pibt", "--agents", "8", "--first", "2", "--out", out)
    assert first.returncode == 0, first.stderr[-3000:]
    result = json.loads(first.stdout.splitlines()[-1])
    assert list(result) == ["8"]
    cell = result["8"]
    episodes = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert [(e["map_name"], e["seed"], e["num_agents"]) for e in episodes] == [
        ("validation-random-seed-000", 0, 8), ("validation-random-seed-001", 0, 8)]
    assert all(e["steps"] == 256 and e["avg_throughput"] > 0 for e in episodes)
    assert cell["episodes"] == 2 and cell["avg_throughput"] > 0
    assert cell["avg_throughput"] == pytest.approx(sum(e["avg_throughput"] for e in episodes) / 2, abs=1e-12)
    assert cell["executed_collisions"] == 0 and cell["moves_not_executed"] == 0
    assert 0 <= cell["plan_time_p95_s"] <= cell["plan_time_max_s"]
    # The published figures beside ours: RHCR on the same two maps (0.539 and 1.844 in its raw results), and the
    # best mean over all 128 maps.
    assert cell["published_same_episodes"]["RHCR"] == pytest.approx((0.5390625 + 1.84375) / 2)
    assert "| 8 | 2 |" in first.stdout and "1.191 (RHCR) | 0.625 (RHCR) |" in first.stdout

    again = run_judge("--planner", "pibt", "--agents", "8", "--first", "2", "--out", out)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "2 episodes, 2 already in" in again.stderr
    assert [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()] == episodes
    assert (out / "server.log").read_text().count("--- ") == 1   # no server started: nothing left to run
    assert json.loads(again.stdout.splitlines()[-1]) == result


def test_episodes_on_two_dask_workers_are_the_serial_ones(tmp_path):
    """--workers 2: a local Dask cluster, each worker with its own policy server; every episode once, scored as
    serially (the planner's decisions do not depend on where they run)."""
    serial = run_judge("--planner", "pibt", "--agents", "8", "--first", "4", "--out", tmp_path / "serial")
    spread = run_judge("--planner", "pibt", "--agents", "8", "--first", "4", "--out", tmp_path / "dask",
                       "--workers", "2")
    assert serial.returncode == 0 and spread.returncode == 0, spread.stderr[-3000:]
    assert "judge: dask, 2 worker(s) now; dashboard http://127.0.0.1:" in spread.stderr

    def episodes(out):
        rows = [json.loads(ln) for ln in (out / "episodes.jsonl").read_text().splitlines()]
        return sorted((r["map_name"], r["seed"], r["avg_throughput"], r["steps"], r["executed_collisions"])
                      for r in rows)

    assert len(episodes(tmp_path / "dask")) == 4
    assert episodes(tmp_path / "serial") == episodes(tmp_path / "dask")
    assert sorted(p.name for p in (tmp_path / "dask").glob("server-*.log")) == ["server-0.log", "server-1.log"]


@pytest.mark.parametrize("old, new, named", [
    pytest.param("collision_system: 'soft'", "colision_system: 'soft'", "environment.colision_system: unknown key",
                 id="misspelt key"),
    pytest.param("max_episode_steps: 256", "max_episode_steps: {grid_search: [64, 256]}",
                 "environment.max_episode_steps: expected a value (grid_search: only over num_agents, map_name, "
                 "seed)", id="grid_search on a fixed key"),
    pytest.param("  seed: 0\n", "", "environment.seed: missing", id="no seed"),
    pytest.param("collision_system: 'soft'", "collision_system: 'bouncy'", "environment.collision_system: "
                 "unexpected value", id="a value GridConfig refuses"),
    pytest.param("validation-random-seed-001,", "validation-random-seed-999,",
                 "environment.map_name: 'validation-random-seed-999' is not in the maps file", id="unknown map"),
])
def test_a_bad_experiment_file_exits_2_naming_the_key(tmp_path, old, new, named):
    text = RANDOM.read_text()
    bad = tmp_path / "01-random.yaml"
    bad.write_text(text.replace(old, new, 1))
    assert bad.read_text() != text
    proc = run_judge("--planner", "pibt", "--agents", "8", "--first", "2", "--out", tmp_path / "out",
                     experiment=bad)
    assert proc.returncode == 2 and named in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "out" / "episodes.jsonl").exists()


def test_a_server_that_dies_stops_the_judge_with_its_stderr(tmp_path):
    dying = f"{sys.executable} -c \"import sys; sys.stderr.write('no planner here'); sys.exit(3)\""
    proc = run_judge("--planner", "pibt", "--agents", "8", "--first", "1", "--out", tmp_path, "--server", dying)
    assert proc.returncode == 2, proc.stderr
    assert "died before answering 'reset' (exit 3)" in proc.stderr and "no planner here" in proc.stderr


def test_the_grid_is_expanded_in_file_order_and_cut_per_agent_count():
    fixed, grid = judge.load_experiment(RANDOM)
    assert fixed == {"on_target": "restart", "max_episode_steps": 256, "observation_type": "POMAPF",
                     "collision_system": "soft"}
    assert grid["num_agents"] == [8, 16, 24, 32, 48, 64] and grid["seed"] == [0] and len(grid["map_name"]) == 128
    chosen = judge.select_episodes(grid, [64, 8], 3)
    assert list(chosen) == [64, 8]
    assert chosen[8] == [(f"validation-random-seed-00{i}", 0) for i in range(3)]
    _, warehouse = judge.load_experiment(SETS / "03-warehouse.yaml")
    assert judge.select_episodes(warehouse, None, 2)[32] == [("wfi_warehouse", 0), ("wfi_warehouse", 1)]
    with pytest.raises(judge.JudgeError, match=r"--agents 7: not in the experiment's num_agents"):
        judge.select_episodes(grid, [8, 7], 1)


def test_the_published_figures_are_taken_on_the_same_episodes():
    pub = judge.published_beside("01-random", 8, [("validation-random-seed-000", 0), ("validation-random-seed-001", 0)])
    assert pub["same"]["RHCR"] == pytest.approx((0.5390625 + 1.84375) / 2) and pub["same_episodes"]["RHCR"] == 2
    assert round(pub["all"]["RHCR"], 3) == 0.625 and round(pub["all"]["MATS-LP"], 3) == 0.596   # the paper's means
    # MATS-LP ran warehouse seeds 0..49 only: of seeds 48..55 it has two.
    pub = judge.published_beside("03-warehouse", 192, [("wfi_warehouse", s) for s in range(48, 56)])
    assert pub["same_episodes"] == {"RHCR": 8, "Follower": 8, "MATS-LP": 2}
    assert round(pub["all"]["Follower"], 3) == 3.937
    assert judge.published_beside("my-set", 8, [("m", 0)]) == {}


def test_collisions_are_counted_from_the_positions_alone():
    before = [[0, 0], [0, 1], [2, 2], [3, 3]]
    assert judge.executed_collisions(before, [[0, 1], [0, 2], [2, 3], [3, 4]]) == 0   # a train: no conflict
    assert judge.executed_collisions(before, [[0, 1], [0, 0], [2, 2], [3, 3]]) == 1   # 0 and 1 swap
    assert judge.executed_collisions(before, [[0, 0], [0, 1], [3, 3], [3, 3]]) == 1   # 2 moves onto 3
    assert judge.executed_collisions(before, [[1, 1]] * 3 + [[3, 3]]) == 3            # three in one cell: 3 pairs
    assert judge.to_ours([[0, 0], [2, 5]], height=3) == [[0, 2], [5, 0]]              # (row, col) -> (x, y north)


def test_the_judge_venv_holds_exactly_the_pinned_requirements():
    def norm(line: str) -> str:
        name, _, version = line.partition("==")
        return f"{name.strip().lower().replace('_', '-')}=={version.strip()}"

    pinned = {norm(ln.split("#")[0]) for ln in (ROOT / "requirements-pogema.txt").read_text().splitlines()
              if ln.split("#")[0].strip()}
    assert all("==" in p and p.split("==")[1] for p in pinned), pinned
    alone = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}   # env.sh puts install/ on it
    frozen = subprocess.run([str(PYTHON), "-m", "pip", "freeze", "--disable-pip-version-check"], capture_output=True,
                            text=True, check=True, timeout=120, env=alone).stdout
    assert {norm(ln) for ln in frozen.splitlines() if ln.strip()} == pinned


def test_the_judge_imports_nothing_of_the_package():
    # It runs under .venv-pogema: the planner is reached through the server process only.
    tree = ast.parse(JUDGE.read_text())
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert names and not [n for n in names if n.split(".")[0] == "llm_nar_ros"]
