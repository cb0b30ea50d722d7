"""Node tests run real rclpy over Fast DDS on localhost, each test in its own ROS_DOMAIN_ID (the tests-nodes
block in turn; under pytest-xdist each worker has its own share of it: ``support.workers``).

Fixtures:
- ``ros_env``: environment for child processes (domain, localhost discovery, install space on the path);
  the test process itself joins the same domain.
- ``launch``: start an installed node as ``ros2 run llm_nar_ros <exe> --ros-args ...`` in its own process;
  every process is stopped (SIGINT, then SIGKILL) and its log attached on failure.
- ``probe``: an rclpy node in the test process, with helpers that wait for matching and for messages
  (never a fixed sleep).

Helpers the tests share (test/support): ``support.fleet_inputs`` builds the mapf/state message
(``state_message`` / ``state_payload``) and feeds the mocap poses (``PoseFeeder``); ``support.ros_env`` is the
environment of any other process a test starts (``node_env``, ``isolated_env``: per-run domain, localhost).
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from support.probe import Probe
from support.ros_env import PREFIX, ROOT, node_env
from support.workers import next_domain


@pytest.fixture
def ros_env(monkeypatch):
    if not (PREFIX / "share/ament_index/resource_index/packages/llm_nar_ros").is_file():
        pytest.fail("install/ is missing: run `make build` first")
    env = node_env(next_domain("tests-nodes"))
    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR"):
        monkeypatch.setenv(key, env[key])
    return env


class Launched:
    def __init__(self, proc: subprocess.Popen, log: Path):
        self.proc, self.log = proc, log

    def output(self) -> str:
        return self.log.read_text() if self.log.exists() else ""


@pytest.fixture
def launch(ros_env, tmp_path, request):
    started: list[Launched] = []

    def _launch(exe: str, *ros_args: str, params: str | Path | None = None, name: str | None = None) -> Launched:
        log = tmp_path / f"{name or exe}.log"
        cmd = [str(ROOT / "scripts/bin/ros2"), "run", "llm_nar_ros", exe, "--ros-args"]
        if params is not None:
            cmd += ["--params-file", str(params)]
        cmd += list(ros_args)
        fh = log.open("w")
        proc = subprocess.Popen(cmd, env=ros_env, stdout=fh, stderr=subprocess.STDOUT, cwd=tmp_path,
                                start_new_session=True)
        item = Launched(proc, log)
        started.append(item)
        return item

    yield _launch
    for item in started:
        if item.proc.poll() is None:
            item.proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + 10
    for item in started:
        try:
            item.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            os.killpg(item.proc.pid, signal.SIGKILL)
            item.proc.wait()
    if request.node.rep_call_failed if hasattr(request.node, "rep_call_failed") else False:
        for item in started:
            print(f"--- {item.log.name} ---\n{item.output()}")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if rep.when == "call":
        item.rep_call_failed = rep.failed


@pytest.fixture
def probe(ros_env, request):
    p = Probe("test_probe_" + request.node.name.replace("[", "_").replace("]", "_").replace("-", "_")[:40])
    yield p
    p.close()
