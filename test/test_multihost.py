"""Multi-host fleet: the fleet side and the planning side in two network namespaces joined by a veth pair.

Fleet host A runs kinematic_sim, mocap and dispatcher; planning host B runs grid_state, expert and the
episode monitor. DDS goes over the veth only: UDPv4 transport (no shared memory, which would bypass the
network on one machine), discovery by static peers. Needs root and `ip netns` (marker ``netns``, part of the
default run: without root the test fails saying so; ``-m "not netns and not paper_source"`` leaves it out).
Nothing touches the network at collection: the ``two_hosts`` fixture makes the namespaces (and with them the
veth pair) when the test runs and removes them after it.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import sys

import pytest

from llm_nar_ros.domains import domain as project_domain

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "params" / "room-5x4_agents-4.yaml"


def node_env(domain: int) -> dict:
    prefix = ROOT / "install" / "llm_nar_ros"
    site = prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), AMENT_PREFIX_PATH=str(prefix), PYTHONPATH=str(site),
                ROS_LOG_DIR=str(ROOT / "log" / "ros"), PYTHONUNBUFFERED="1")


def _sh(*cmd: str) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=30)


@pytest.fixture
def two_hosts():
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.fail("test/test_multihost.py needs root and `ip` (iproute2) for its network namespaces: run it as "
                    "root, or leave it out with -m \"not netns and not paper_source\"")
    tag = os.getpid() % 10000
    ns_a, ns_b = f"llmnar-a-{tag}", f"llmnar-b-{tag}"
    veth_a, veth_b = f"lnA{tag}", f"lnB{tag}"
    ip_a, ip_b = "10.213.7.1", "10.213.7.2"
    steps = [
        ("ip", "netns", "add", ns_a), ("ip", "netns", "add", ns_b),
        ("ip", "link", "add", veth_a, "type", "veth", "peer", "name", veth_b),
        ("ip", "link", "set", veth_a, "netns", ns_a), ("ip", "link", "set", veth_b, "netns", ns_b),
        ("ip", "-n", ns_a, "addr", "add", f"{ip_a}/24", "dev", veth_a),
        ("ip", "-n", ns_b, "addr", "add", f"{ip_b}/24", "dev", veth_b),
        ("ip", "-n", ns_a, "link", "set", "lo", "up"), ("ip", "-n", ns_b, "link", "set", "lo", "up"),
        ("ip", "-n", ns_a, "link", "set", veth_a, "up"), ("ip", "-n", ns_b, "link", "set", veth_b, "up"),
    ]
    try:
        for cmd in steps:
            res = _sh(*cmd)
            assert res.returncode == 0, f"{' '.join(cmd)}: {res.stderr}"
        yield (ns_a, ip_a), (ns_b, ip_b)
    finally:
        for ns in (ns_a, ns_b):
            _sh("ip", "netns", "del", ns)  # also removes the veth end inside it
        _sh("ip", "link", "del", veth_a)  # in case it never moved into its namespace
        assert _sh("ip", "netns", "list").stdout.count(f"-{tag}") == 0


def test_collecting_this_file_runs_no_ip_command(tmp_path):
    # pytest collects this file on every run, selected or not: the namespaces belong in the fixture. An `ip` first
    # on PATH that only writes down its arguments shows whether collecting ran one.
    calls = tmp_path / "ip-calls"
    stub = tmp_path / "bin" / "ip"
    stub.parent.mkdir()
    stub.write_text(f'#!/bin/sh\necho "$@" >> {calls}\nexit 1\n')
    stub.chmod(0o755)
    env = dict(os.environ, PATH=f"{stub.parent}{os.pathsep}{os.environ['PATH']}")
    res = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", "-n", "0",
                          "-m", "netns", __file__], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and "test_episode_across_two_network_namespaces" in res.stdout, res.stdout + res.stderr
    assert not calls.exists(), f"collecting {Path(__file__).name} ran ip {calls.read_text()}"


@pytest.mark.slow
@pytest.mark.netns
def test_episode_across_two_network_namespaces(two_hosts, tmp_path):
    (ns_a, ip_a), (ns_b, ip_b) = two_hosts
    domain = project_domain("tests-multihost")
    procs = []

    def start(ns: str, peer: str, exe: str, *extra: str) -> subprocess.Popen:
        env = node_env(domain)
        env.update({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_STATIC_PEERS": peer,
                    "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"})
        log = (tmp_path / f"{exe}.log").open("w")
        p = subprocess.Popen(["ip", "netns", "exec", ns, str(ROOT / "scripts/bin/ros2"), "run", "llm_nar_ros", exe,
                              "--ros-args", "--params-file", str(PARAMS), *extra],
                             env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        procs.append(p)
        return p

    try:
        for exe in ("kinematic_sim", "mocap", "dispatcher"):
            start(ns_a, ip_b, exe)
        for exe in ("grid_state", "expert"):
            start(ns_b, ip_a, exe)
        monitor = start(ns_b, ip_a, "episode_monitor", "-p", "episode_monitor:timeout_s:=180.0")
        monitor.wait(timeout=240)
        out = (tmp_path / "episode_monitor.log").read_text()
        result = json.loads(out.strip().splitlines()[-1])
        assert monitor.returncode == 0, out
        assert result["finished"] and result["success_rate"] == 1.0
        assert result["executed_collisions"] == 0
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        deadline = time.monotonic() + 10
        for p in procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
