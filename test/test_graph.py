"""The whole fleet graph over real DDS: scripts/bringup.sh runs every node and finishes an episode."""

import json
import os
import subprocess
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
    assert proc.returncode == 0, proc.stderr
    assert result["finished"] is True
    assert result["success_rate"] == 1.0 and result["csr"] is True
    assert result["executed_collisions"] == 0
    assert result["steps"] >= 1 and 0 < result["average_step"] <= 1
    assert Path(result["picture"]).is_file()
    # bring-up stopped exactly what it started: no pids file left, every node log present.
    logs = tmp_path / "logs"
    assert not (logs / "pids").exists()
    for name in ("kinematic_sim", "mocap", "grid_state", "dispatcher", "expert", "episode_monitor"):
        assert (logs / f"{name}.log").is_file(), name
