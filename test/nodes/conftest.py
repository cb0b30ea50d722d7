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


class Probe:
    """An rclpy node inside the test, with waits that poll the executor instead of sleeping."""

    def __init__(self, name: str):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.rclpy = rclpy
        rclpy.init()
        self.node = Node(name)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout: float = 20.0, what: str = "condition") -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.02)

    def collect(self, msg_type, topic: str, qos=10) -> list:
        box: list = []
        self.node.create_subscription(msg_type, topic, box.append, qos)
        return box

    def wait_for_publisher(self, topic: str, timeout: float = 20.0) -> None:
        self.spin_until(lambda: self.node.count_publishers(topic) > 0, timeout, f"a publisher on {topic}")

    def wait_for_subscriber(self, publisher, timeout: float = 20.0) -> None:
        self.spin_until(lambda: publisher.get_subscription_count() > 0, timeout,
                        f"a subscriber on {publisher.topic_name}")

    def get_parameters(self, node: str, *names: str, timeout: float = 60.0) -> list:
        """The values of ``names`` of ``node`` (fully qualified) through its get_parameters service, as
        ``ros2 param get`` reads them (rclpy Parameter values; None for a parameter the node does not have)."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        client = self.node.create_client(GetParameters, f"{node}/get_parameters")
        try:
            self.spin_until(client.service_is_ready, timeout, f"the service {node}/get_parameters")
            future = self._call(client, GetParameters.Request(names=list(names)), timeout, f"{node}/get_parameters")
            return [parameter_value_to_python(v) for v in future.result().values]
        finally:
            self.node.destroy_client(client)

    def _call(self, client, request, timeout: float, what: str):
        """The first answered of ``request``, sent again every 5 s until one is answered: a ready service only
        means this client has found the server, which may not have found the client's reply reader yet (Fast
        DDS then drops the reply). The requests used here change nothing more when repeated."""
        futures: list = []
        last = [-1e9]

        def answered() -> bool:
            if time.monotonic() - last[0] >= 5.0:
                last[0] = time.monotonic()
                futures.append(client.call_async(request))
            return any(f.done() for f in futures)

        self.spin_until(answered, timeout, f"the answer of {what}")
        return next(f for f in futures if f.done())

    def set_parameters(self, node: str, timeout: float = 60.0, **values) -> list:
        """Set parameters of ``node`` (fully qualified) through its set_parameters service, as
        ``ros2 param set`` does; the results (``successful``, ``reason``), one per parameter."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        client = self.node.create_client(SetParameters, f"{node}/set_parameters")
        try:
            self.spin_until(client.service_is_ready, timeout, f"the service {node}/set_parameters")
            request = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                        for k, v in values.items()])
            return list(self._call(client, request, timeout, f"{node}/set_parameters").result().results)
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()


@pytest.fixture
def probe(ros_env, request):
    p = Probe("test_probe_" + request.node.name.replace("[", "_").replace("]", "_").replace("-", "_")[:40])
    yield p
    p.close()
