"""A real OpenAI-compatible server end to end: ``scripts/llm_server.sh`` starts ``transformers serve`` on
loopback with the local SmolLM2 directory (no model hub), and the LLM leg talks to it over HTTP.

- ``llm-nar solve --planner llm_nar --backend http``: an episode whose every round the server answered
  (answers > 0, the fallbacks counted and reported);
- ``llm_prompter`` with ``backend: http`` in the graph: a state is answered by the server (not a fallback),
  with the reply the server wrote.

What the 135M model says is not judged (it rarely follows the answer format); that it answers is.
"""

from __future__ import annotations

import json
import socket
import subprocess
from pathlib import Path

import pytest
from std_msgs.msg import String

from llm_nar_ros.core.messages import validate
from llm_nar_ros.nodes.common import LATCHED_QOS
from support.fleet_inputs import state_message

ROOT = Path(__file__).resolve().parents[2]
SERVER = ROOT / "scripts" / "llm_server.sh"
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"
LLM_NAR = ROOT / "install" / "llm_nar_ros" / "bin" / "llm-nar"
WAIT = 300.0        # s: one round of the real model on a busy machine takes seconds to tens of seconds

pytestmark = pytest.mark.slow


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("llm_server")
    proc = subprocess.run([str(SERVER), "start", "--port", str(free_port()), "--dir", str(run_dir)],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    got = dict(line.split(" ", 1) for line in proc.stdout.splitlines() if " " in line)
    assert got["base_url"].startswith("http://127.0.0.1:") and Path(got["model"], "config.json").is_file()
    yield got
    stop = subprocess.run([str(SERVER), "stop", "--dir", str(run_dir)], capture_output=True, text=True, timeout=60)
    assert stop.returncode == 0, stop.stdout + stop.stderr
    status = subprocess.run([str(SERVER), "status", "--dir", str(run_dir)], capture_output=True, text=True)
    assert status.returncode == 1 and "not running" in status.stdout


def test_an_llm_nar_episode_is_answered_by_the_real_server(server, tmp_path):
    # A short episode (one or two steps, so as many rounds): each round of the real model costs seconds.
    proc = subprocess.run([str(LLM_NAR), "solve", "--random", "5", "--agents", "2", "--planner", "llm_nar",
                           "--backend", "http", "--base-url", server["base_url"], "--model", server["model"],
                           "--llm-timeout", str(WAIT), "--seed", "4", "--json",
                           "--transcript-dir", str(tmp_path / "transcripts")],
                          capture_output=True, text=True, timeout=1200, cwd=tmp_path)
    assert proc.returncode in (0, 1), proc.stderr            # 1: not every robot home, a result all the same
    out = json.loads(proc.stdout.splitlines()[-1])
    llm = out["llm"]
    assert llm["rounds"] >= 1 and llm["fallbacks"] == 0, (llm, proc.stderr)
    assert llm["answers"] == 2 * llm["rounds"] and out["executed_collisions"] == 0
    [transcript] = (tmp_path / "transcripts").glob("*.jsonl")
    rounds = [json.loads(line) for line in transcript.read_text().splitlines()]
    assert len(rounds) == llm["rounds"] and all(r["reply"] and not r["fallback"] for r in rounds)


def test_llm_prompter_with_backend_http_is_answered_by_the_real_server(server, launch, probe):
    node = launch("llm_prompter", "-p", "llm_prompter:backend:=http", "-p",
                  f"llm_prompter:base_url:={server['base_url']}", "-p", f"llm_prompter:model:={server['model']}",
                  "-p", f"llm_prompter:timeout_s:={WAIT}", params=ROOM)
    actions = probe.collect(String, "mapf/llm/actions", LATCHED_QOS)
    pub = probe.node.create_publisher(String, "mapf/state", LATCHED_QOS)
    probe.wait_for_subscriber(pub, 60.0)
    pub.publish(state_message(ROOM, 0))
    probe.spin_until(lambda: actions, WAIT + 60.0, "the server's answer to step 0")
    a = validate("llm_actions", json.loads(actions[0].data))
    assert (a["episode"], a["step"], a["backend"]) == ("ep-1", 0, "http")
    assert not a["fallback"] and a["error"] == "" and a["reply"], a
    assert a["model"] and len(a["actions"]) == 4 and node.proc.poll() is None
