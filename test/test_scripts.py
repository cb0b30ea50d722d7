"""The scripts as a ROS 2 Jazzy user runs them: no script needs the venv, and bring-up's exit codes are the README's.

- No script of scripts/ but env.sh (which sets the venv up for this checkout) names ``.venv``: they use the
  ``python3`` on PATH and say what it lacks.
- A bring-up from a copy of the repository that has no ``.venv/``, with a PATH that has no ``.venv`` in it, runs
  an expert episode to its end (exit 0, the metrics). The venv here plays the ROS 2 Jazzy install: its prefix is
  on AMENT_PREFIX_PATH (the wheels' ament index, as /opt/ros/jazzy), and ``python3`` on PATH is a two-line script
  in a temporary directory that execs the venv's interpreter. A symlink to it would not do: Python finds its venv
  (``pyvenv.cfg``) next to the path it was started by, so through a link in another directory it is the bare
  base interpreter, which imports neither rclpy nor yaml; started by its own path, the interpreter is the venv's,
  and the ROS wheels' bootstrapper (a .pth that re-executes ``sys.executable`` with LD_LIBRARY_PATH from
  ``sys.prefix``) works as in the venv.
- Exit 3 when no episode starts within ``--timeout`` (a grid_state that holds state 0 back longer), and exit 2
  when the episode monitor stops at start-up (an unknown key in its own section), as every node that stops at
  start-up: real bring-ups, on the tests-scripts domains (llm_nar_ros.domains), one after the other.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from llm_nar_ros.core.params_file import read_params, write_params
from llm_nar_ros.domains import domain
from test_graph import bringup, diagnosis

ROOT = Path(__file__).resolve().parents[1]
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"


def scripts_domain(index: int) -> int:
    """The index-th domain of the tests-scripts block: 0 the bring-up without the venv, 1 the exit-code ones."""
    return domain("tests-scripts", index)


def test_no_script_but_env_sh_needs_the_venv():
    hits = [f"{path.relative_to(ROOT)}:{n}: {line.strip()}"
            for path in sorted((ROOT / "scripts").glob("*.sh")) + sorted((ROOT / "scripts" / "bin").iterdir())
            if path.name != "env.sh"
            for n, line in enumerate(path.read_text().splitlines(), 1) if ".venv" in line]
    assert not hits, "scripts that name .venv (use the python3 on PATH):\n" + "\n".join(hits)


def test_env_sh_can_be_sourced_by_a_nounset_script_with_nothing_sourced_before():
    # bringup.sh runs under `set -u` and sources env.sh when no ROS environment is on: colcon's setup.bash reads
    # COLCON_TRACE unset, which stopped every such bring-up ("COLCON_TRACE: unbound variable").
    script = f'set -eu; source "{ROOT}/scripts/env.sh"; case $- in *u*) echo "nounset $AMENT_PREFIX_PATH" ;; esac'
    proc = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=60,
                          env={"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root")})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"nounset {ROOT / 'install' / 'llm_nar_ros'}:"), proc.stdout


def interpreter_dir(tmp_path: Path, *flags: str) -> Path:
    """A directory (no '.venv' in its path) whose ``python3`` runs the venv's interpreter by its own path."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    venv_python = ROOT / ".venv" / "bin" / "python3"
    assert venv_python.exists(), "no .venv: run `make build`"
    python3 = bin_dir / "python3"
    python3.write_text(f'#!/bin/sh\nexec "{venv_python}" {" ".join(flags)} "$@"\n')
    python3.chmod(0o755)
    return bin_dir


def bare_env(bin_dir: Path, **extra: str) -> dict:
    """A ROS user's environment without the venv on PATH: python3 and ros2 from ``bin_dir``, then the system."""
    env = {"PATH": f"{bin_dir}:/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root"),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", **extra}
    assert ".venv" not in env["PATH"]
    return env


def test_bringup_names_what_the_python3_on_path_lacks(tmp_path):
    # -S: no site-packages, so no yaml (the params check's reader); the check refuses before any node starts.
    bin_dir = interpreter_dir(tmp_path, "-S")
    (bin_dir / "ros2").symlink_to(ROOT / "scripts" / "bin" / "ros2")
    env = bare_env(bin_dir, AMENT_PREFIX_PATH=str(ROOT / "install" / "llm_nar_ros"))
    proc = subprocess.run([str(ROOT / "scripts" / "bringup.sh"), str(ROOM), "--log-dir", str(tmp_path / "logs")],
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.splitlines() == [
        f"bringup.sh: python3 on PATH ({bin_dir / 'python3'}) cannot import llm_nar_ros: ModuleNotFoundError: No "
        "module named 'yaml' (source scripts/env.sh, or install the package and its requirements)"]
    assert not (tmp_path / "logs").exists()      # nothing was started


def copy_without_venv(dest: Path) -> Path:
    """The repository's files (tracked and untracked, not ignored) and its built install space, no ``.venv``."""
    listed = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                            capture_output=True, check=True).stdout.decode().split("\0")
    for name in filter(None, listed):
        src = ROOT / name
        if src.is_file() and not name.startswith(".venv"):
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name, follow_symlinks=False)
    shutil.copytree(ROOT / "install", dest / "install", symlinks=True)
    assert not (dest / ".venv").exists()
    return dest


@pytest.mark.slow
def test_bringup_from_a_copy_without_the_venv_finishes_an_expert_episode(tmp_path):
    copy = copy_without_venv(tmp_path / "repo")
    bin_dir = interpreter_dir(tmp_path)
    # ros2: the stand-in of scripts/bin, in the place of /opt/ros/jazzy/bin/ros2.
    (bin_dir / "ros2").symlink_to(copy / "scripts" / "bin" / "ros2")
    venv = (ROOT / ".venv").resolve()
    env = bare_env(bin_dir, AMENT_PREFIX_PATH=str(venv))
    found = subprocess.run([str(bin_dir / "python3"), "-c", "import sys, rclpy, yaml; print(sys.prefix)"],
                           capture_output=True, text=True, env=env, timeout=120)
    assert found.returncode == 0 and Path(found.stdout.strip()).resolve() == venv, found.stderr
    logs = tmp_path / "logs"
    # As a user does: source the workspace's install/setup.bash, then run the script.
    script = ('source "$1/install/setup.bash" && printf "%s\\n" "$PATH" "$AMENT_PREFIX_PATH" > "$2/paths" && '
              'command -v python3 > "$2/python3" && exec "$1/scripts/bringup.sh" "$1/params/room-5x4_agents-4.yaml" '
              '--planner expert --speedup 4 --no-view --no-picture --timeout 240 --domain "$3" --log-dir "$2/logs"')
    proc = subprocess.run(["bash", "-c", script, "bash", str(copy), str(tmp_path), str(scripts_domain(0))],
                          capture_output=True, text=True, env=env, timeout=300, cwd=copy)
    path, prefixes = (tmp_path / "paths").read_text().splitlines()
    assert ".venv" not in path, path
    assert (tmp_path / "python3").read_text().strip() == str(bin_dir / "python3")
    # `ros2 run` takes the nodes from the first prefix that has the package: the copy's install space.
    assert prefixes.split(":")[0] == str(copy / "install" / "llm_nar_ros"), prefixes
    why = diagnosis(proc, logs)
    assert proc.returncode == 0, why
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["finished"] is True and result["ok"] is True and result["reason"] == "all_at_goal", why
    assert result["success_rate"] == 1.0 and result["executed_collisions"] == 0 and result["steps"] >= 1
    assert "picture" not in result and not (logs / "pids").exists()


@pytest.mark.slow
def test_bringup_exits_3_when_no_episode_starts_within_its_timeout(tmp_path):
    doc, _ = read_params(ROOM)
    doc["/**/grid_state"]["ros__parameters"]["start_delay_s"] = 600.0   # state 0 held back past --timeout
    params = write_params(tmp_path / "late-start.yaml", doc)
    # --execution and --delays ride along: written into every node's overrides, which every node accepts
    result, proc = bringup(str(params), scripts_domain(1), tmp_path, 4.0, "expert", "--timeout", "5", "--no-view",
                           "--no-picture", "--execution", "tpg", "--delays", "0.05,1,3")
    why = diagnosis(proc, tmp_path / "logs")
    assert proc.returncode == 3, why
    assert "bring-up: no episode started within 5 s" in proc.stderr, why
    assert result["finished"] is False and result["ok"] is False and result["reason"] == "no_episode", result
    overrides = {f.stem: f.read_text() for f in (tmp_path / "logs" / "params").glob("*.yaml")}
    assert set(overrides) >= {"kinematic_sim", "mocap", "grid_state", "dispatcher", "expert", "episode_monitor"}
    assert all("    execution: tpg\n" in text for text in overrides.values()), overrides
    assert all(f"    {key}: {value}\n" in overrides["kinematic_sim"]
               for key, value in (("delay_rate", "0.050"), ("delay_min_s", "1.0"), ("delay_max_s", "3.0")))
    assert not [f.name for f in (tmp_path / "logs").glob("*.log") if "error:" in f.read_text()], why


@pytest.mark.slow
def test_bringup_exits_2_when_the_episode_monitor_stops_at_start_up(tmp_path):
    doc, _ = read_params(ROOM)
    doc["/**/episode_monitor"] = {"ros__parameters": {"timeout_sec": 60.0}}   # a typo of its timeout_s
    params = write_params(tmp_path / "monitor-typo.yaml", doc)
    env = dict(os.environ)
    env.pop("ROS_DOMAIN_ID", None)
    proc = subprocess.run([str(ROOT / "scripts" / "bringup.sh"), str(params), "--planner", "expert",
                           "--domain", str(scripts_domain(1)), "--speedup", "4", "--no-view", "--no-picture",
                           "--log-dir", str(tmp_path / "logs")],
                          capture_output=True, text=True, timeout=300, env=env)
    why = diagnosis(proc, tmp_path / "logs")
    assert proc.returncode == 2, why
    assert "bringup.sh: episode_monitor stopped before the episode finished" in proc.stderr, why
    assert (f"error: {params}: parameter 'timeout_sec' in section '/**/episode_monitor' is not a parameter of node "
            "'episode_monitor' (a typo?)") in proc.stderr, why
    assert not any(line.startswith("{") for line in proc.stdout.splitlines()), proc.stdout  # no episode's metrics


@pytest.mark.parametrize("args,message", [
    (["--steps", "5"], "--tasks, --steps and --duration go with --lifelong"),
    (["--lifelong", "--steps", "5", "--duration", "9"], "give --steps or --duration, not both"),
    (["--lifelong", "--steps", "five"], "--steps and --seed take a whole number, got 'five'"),
    (["--lifelong", "--planner", "astar"], "unknown lifelong planner 'astar'"),
    (["--lifelong", "--tasks", "/nonexistent.json"], "tasks file '/nonexistent.json' not found"),
    (["--max-bag-size", "5"], "--max-bag-size and --max-bag-duration go with --record"),
    (["--execution", "async"], "unknown execution 'async' (known: lockstep, tpg)"),
    (["--delays", "0.02,2"], "--delays '0.02,2': delays: expected 'P,LO,HI'"),
    (["--delays", "often,2,10"], "--delays 'often,2,10': delays: rate must be a number, got 'often'"),
    (["--delays", "0.02,0,10"], "delays: lo must be > 0 when rate > 0"),
    (["--delays", "0.02,5,2"], "delays: hi must be >= lo"),
])
def test_bringup_refuses_bad_lifelong_options_before_starting_anything(tmp_path, args, message):
    proc = subprocess.run([str(ROOT / "scripts" / "bringup.sh"), str(ROOM), *args, "--log-dir", str(tmp_path / "logs")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr, proc.stderr
    assert not (tmp_path / "logs").exists()      # nothing was started
