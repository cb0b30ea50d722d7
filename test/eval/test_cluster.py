"""``eval/cluster.py`` on a real cluster: a ``dask scheduler`` and two ``dask worker`` processes on localhost, one
killed mid-run; an unreachable scheduler; a LocalCluster against a serial run."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from llm_nar_ros.cli import main

ROOT = Path(__file__).resolve().parents[2]
DASK = Path(sys.executable).with_name("dask")
CELL = "20x20-10pct-16a"
# what the planner decides (wall times and the config stamp are the machine's)
FIELDS = ("cell", "seed", "soc", "makespan", "success_rate", "average_step", "steps", "executed_collisions",
          "positions")


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    return env


def _start(cmd: list, log: Path) -> subprocess.Popen:
    # its own session: a kill of its group takes the nanny and the worker process it started
    return subprocess.Popen([str(c) for c in cmd], stdout=open(log, "w"), stderr=subprocess.STDOUT, env=_env(),
                            start_new_session=True)


def _wait_for(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def _rows(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def _decided(rows: list[dict]) -> list[tuple]:
    return sorted(tuple(json.dumps(r.get(f), sort_keys=True) for f in FIELDS) for r in rows)


def _stop(procs) -> None:
    for p in procs:
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


@pytest.mark.slow
def test_a_worker_killed_mid_run_loses_no_episode_and_writes_none_twice(tmp_path, capsys):
    sched_file = tmp_path / "scheduler.json"
    procs = [_start([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--dashboard-address",
                     "127.0.0.1:0", "--scheduler-file", sched_file], tmp_path / "scheduler.log")]
    try:
        _wait_for(lambda: sched_file.exists() and sched_file.stat().st_size > 0, 120, "the scheduler file")
        address = json.loads(sched_file.read_text())["address"]
        workers = [_start([DASK, "worker", address, "--nthreads", "1", "--nworkers", "1", "--name", f"w{k}",
                           "--dashboard-address", "127.0.0.1:0"], tmp_path / f"worker{k}.log") for k in (0, 1)]
        procs += workers
        out = tmp_path / "cluster"
        jsonl = out / "nar-shielded.jsonl"
        run = subprocess.Popen([sys.executable, "-m", "llm_nar_ros.cli", "evaluate", "--planner", "nar", "--episodes",
                                "40", "--cells", CELL, "--out", str(out), "--no-progress", "--no-plots",
                                "--scheduler", address], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=_env())
        procs.append(run)
        _wait_for(lambda: len(_rows(jsonl)) >= 2 or run.poll() is not None, 300, "the first episodes")
        assert run.poll() is None, run.communicate()
        os.killpg(workers[0].pid, signal.SIGKILL)
        stdout, stderr = run.communicate(timeout=600)
        assert run.returncode == 0, stderr
        assert "2 worker(s) now; dashboard http://127.0.0.1:" in stderr
        assert "dask: worker tcp://127.0.0.1:" in stderr and " lost; " in stderr and "re-queued" in stderr, stderr
        rows = _rows(jsonl)
        assert sorted((r["cell"], r["seed"]) for r in rows) == [(CELL, s) for s in range(40)]   # each exactly once
        assert json.loads(stdout.strip().splitlines()[-1])["ran"] == 40
    finally:
        _stop(procs)
    rc = main(["evaluate", "--planner", "nar", "--episodes", "40", "--cells", CELL, "--out", str(tmp_path / "serial"),
               "--no-progress", "--no-plots"])
    assert rc == 0, capsys.readouterr().err
    assert _decided(rows) == _decided(_rows(tmp_path / "serial" / "nar-shielded.jsonl"))


@pytest.mark.slow
def test_a_scheduler_that_does_not_answer_is_one_line_and_exit_2(tmp_path):
    with socket.socket() as s:          # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    res = subprocess.run([sys.executable, "-m", "llm_nar_ros.cli", "evaluate", "--planner", "pibt", "--episodes", "1",
                          "--cells", "8x8-0pct-2a", "--out", str(tmp_path), "--no-progress", "--scheduler",
                          f"tcp://127.0.0.1:{port}"], capture_output=True, text=True, env=_env(), timeout=300)
    assert res.returncode == 2, res.stderr
    errors = [ln for ln in res.stderr.splitlines() if ln.startswith("error")]
    assert len(errors) == 1 and f"--scheduler tcp://127.0.0.1:{port}: no Dask scheduler answers there" in errors[0]
    assert "Traceback" not in res.stderr
    assert not (tmp_path / "pibt.jsonl").exists() or not _rows(tmp_path / "pibt.jsonl")


def test_a_scheduler_address_is_checked_before_anything_runs(capsys, tmp_path):
    with pytest.raises(SystemExit) as stop:
        main(["evaluate", "--planner", "pibt", "--cells", "8x8-0pct-2a", "--out", str(tmp_path), "--scheduler",
              "localhost:8786"])
    assert stop.value.code == 2 and "tcp://HOST:8786" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())
