"""The whole fleet graph over real DDS: scripts/bringup.sh runs every node and finishes an episode."""

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def bringup(params: str, domain: int, tmp_path: Path, speedup: float = 4.0) -> tuple[dict, subprocess.CompletedProcess]:
    env = dict(os.environ)
    env.pop("ROS_DOMAIN_ID", None)
    proc = subprocess.run([str(ROOT / "scripts/bringup.sh"), str(ROOT / "params" / params), "--domain", str(domain),
                           "--speedup", str(speedup), "--timeout", "240", "--log-dir", str(tmp_path / "logs")],
                          capture_output=True, text=True, timeout=300, env=env)
    lines = proc.stdout.strip().splitlines()
    assert lines, proc.stderr
    return json.loads(lines[-1]), proc


@pytest.mark.slow
@pytest.mark.parametrize("params,domain", [("room-5x4_agents-4.yaml", 91), ("empty-8-8_agents-4.yaml", 92)])
def test_expert_graph_finishes_the_episode_without_collisions(params, domain, tmp_path):
    result, proc = bringup(params, domain, tmp_path)
    logs = tmp_path / "logs"
    diagnosis = proc.stderr + "".join(f"\n--- {f.name} ---\n" + "\n".join(f.read_text().splitlines()[-15:])
                                      for f in sorted(logs.glob("*.log")))
    assert proc.returncode == 0, diagnosis
    assert result["finished"] is True and result["success_rate"] == 1.0, diagnosis
    assert result["csr"] is True
    assert result["executed_collisions"] == 0
    assert result["steps"] >= 1 and 0 < result["average_step"] <= 1
    assert Path(result["picture"]).is_file()
    # bring-up stopped exactly what it started: no pids file left, every node log present.
    assert not (logs / "pids").exists()
    for name in ("kinematic_sim", "mocap", "grid_state", "dispatcher", "expert", "episode_monitor"):
        assert (logs / f"{name}.log").is_file(), name


def _pids(log_dir: Path) -> list[int]:
    f = log_dir / "pids"
    return [int(line.split()[0]) for line in f.read_text().splitlines()] if f.exists() else []


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie is gone for our purposes.
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().split()[2] != "Z"


def _wait(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.1)


@pytest.mark.slow
def test_ctrl_c_stops_exactly_the_started_processes(tmp_path):
    logs = tmp_path / "logs"
    proc = subprocess.Popen([str(ROOT / "scripts/bringup.sh"), str(ROOT / "params" / "room-5x4_agents-4.yaml"),
                             "--domain", "93", "--log-dir", str(logs)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _wait(lambda: len(_pids(logs)) == 6, 30, "five nodes and the episode monitor")
    pids = _pids(logs)
    assert all(_alive(p) for p in pids)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=30)
    _wait(lambda: not any(_alive(p) for p in pids), 15, "every started node to stop")
    assert not (logs / "pids").exists()


@pytest.mark.slow
def test_teardown_stops_a_bringup_left_running(tmp_path):
    logs = tmp_path / "logs"
    proc = subprocess.Popen([str(ROOT / "scripts/bringup.sh"), str(ROOT / "params" / "room-5x4_agents-4.yaml"),
                             "--domain", "94", "--log-dir", str(logs)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    _wait(lambda: len(_pids(logs)) == 6, 30, "five nodes and the episode monitor")
    pids = _pids(logs)
    os.kill(proc.pid, signal.SIGKILL)  # the script dies without its trap: the nodes are left running
    proc.wait()
    assert all(_alive(p) for p in pids)
    out = subprocess.run([str(ROOT / "scripts/teardown.sh"), str(logs)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    _wait(lambda: not any(_alive(p) for p in pids), 15, "teardown to stop every node")
    assert out.stdout.count("stopped ") == 6


@pytest.mark.slow
def test_recording_a_live_episode_captures_every_step(tmp_path):
    from llm_nar_ros.bags.offline import recorded_steps, replay

    bag = tmp_path / "live.bag"
    env = dict(os.environ)
    env.pop("ROS_DOMAIN_ID", None)
    proc = subprocess.run([str(ROOT / "scripts/bringup.sh"), str(ROOT / "params" / "room-5x4_agents-4.yaml"),
                           "--domain", "95", "--speedup", "4.0", "--timeout", "240", "--record", str(bag),
                           "--log-dir", str(tmp_path / "logs")], capture_output=True, text=True, timeout=300,
                          env=env)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    steps = recorded_steps(bag)
    # Every state from step 0 to the final one, and the final one is the finished episode.
    assert [s.step for s in steps] == list(range(result["steps"] + 1))
    assert steps[-1].done and steps[0].episode == result["episode"]
    assert all(r.same for r in replay(bag))
