"""llm_prompter node over real DDS with the HTTP backend against the scripted loopback OpenAI server.

The server (``support.openai_server``) runs in the test process; the node, in its own process, talks to it
over 127.0.0.1. An empty script answers 500, so a request nobody scripted shows up as a fallback.
"""

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rcl_interfaces.srv import GetParameters
from rclpy.duration import Duration
from rclpy.qos import QoSProfile
from std_msgs.msg import Float32MultiArray, String

from llm_nar_ros.core.messages import validate
from llm_nar_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS
from llm_nar_ros.nodes.feature_array import decode
from support.fleet_inputs import state_message
from support.openai_server import ChatServer, closed_port

ROOT = Path(__file__).resolve().parents[2]
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"
ROOM_STARTS = [(0, 0), (4, 0), (0, 3), (4, 3)]
KEY = "sk-llm-prompter-9f8e7d6c5b4a"
GOOD = "Agent 1: up\nAgent 2: left\nAgent 3: right\nAgent 4: down"   # all legal from ROOM_STARTS
GOOD_ACTIONS = [1, 3, 4, 2]
WAIT = 60.0        # s: deadline of every wait, reached only when something is broken
# The answers' reader: transient local like the publisher, but deeper than its depth 1. Two answers published
# back to back (step 0's held reply, then step 2's) would leave a depth-1 reader only the second if this process
# had not taken the first yet (seen once in CI: "timed out waiting for the answers to steps 0 and 2").
ANSWERS_QOS = QoSProfile(depth=10, reliability=LATCHED_QOS.reliability, history=LATCHED_QOS.history,
                         durability=LATCHED_QOS.durability)
BUDGET = 10.0      # s: the node's timeout_s where a test needs one to run out (against a server that never
                   # answers); far above what the loopback server takes to answer or refuse, on a busy machine too


def start(launch, probe, ros_env, url, timeout_s=WAIT, *extra):
    ros_env["OPENAI_API_KEY"] = KEY
    # Node-targeted overrides: the params file's llm_prompter section would win over a plain -p.
    node = launch("llm_prompter", "-p", "llm_prompter:backend:=http", "-p", f"llm_prompter:base_url:={url}",
                  "-p", "llm_prompter:model:=test-model", "-p", f"llm_prompter:timeout_s:={timeout_s}", *extra,
                  params=ROOM)
    box = {"actions": probe.collect(String, "mapf/llm/actions", ANSWERS_QOS),
           "theta": probe.collect(Float32MultiArray, "mapf/llm/theta", ANSWERS_QOS),
           "events": probe.collect(String, "mapf/events", RELIABLE_QOS)}
    pub = probe.node.create_publisher(String, "mapf/state", LATCHED_QOS)
    probe.wait_for_subscriber(pub, WAIT)
    for topic in ("mapf/llm/actions", "mapf/llm/theta", "mapf/events"):
        probe.wait_for_publisher(topic, WAIT)
    return node, pub, box


def answers(box):
    return [validate("llm_actions", json.loads(m.data)) for m in box["actions"]]


def fallbacks(box):
    events = [validate("events", json.loads(m.data)) for m in box["events"]]
    return [e for e in events if e["event"] == "llm_fallback"]


def no_secret(node, box):
    published = [m.data for m in box["actions"] + box["events"]]
    return KEY not in node.output() and all(KEY not in text for text in published)


def test_a_state_is_answered_with_the_scripted_actions_and_theta(launch, probe, ros_env, chat_server, tmp_path):
    node, pub, box = start(launch, probe, ros_env, chat_server.url, WAIT,
                           "-p", f"llm_prompter:transcript_dir:={tmp_path / 'transcripts'}")
    chat_server.push_completion(GOOD + "\nI moved everyone towards the goals.")
    pub.publish(state_message(ROOM, 0))
    probe.spin_until(lambda: box["actions"] and box["theta"], WAIT, "actions and theta of step 0")
    [a] = answers(box)
    assert (a["episode"], a["step"], a["planner"], a["backend"]) == ("ep-1", 0, "llm", "http")
    assert a["actions"] == GOOD_ACTIONS and a["valid"] == [True] * 4 and a["invalid"] == 0
    assert a["reply"] == GOOD                     # cut after the last agent's line by the backend
    assert not a["fallback"] and a["error"] == "" and a["round"] == 1 and not a["reset_before"]
    assert a["model"] == "served-model" and a["latency_ms"] > 0
    t = decode(box["theta"][0])
    assert (t.episode, t.step, t.x.shape) == ("ep-1", 0, (4, 6))
    expected = np.zeros((4, 6), np.float32)
    expected[np.arange(4), GOOD_ACTIONS] = 1.0
    expected[:, 5] = 1.0
    assert np.array_equal(t.x, expected)
    [request] = chat_server.requests
    assert request.path == "/v1/chat/completions" and request.body["model"] == "test-model"
    assert request.body["seed"] == 0
    assert request.headers["authorization"] == f"Bearer {KEY}"       # the key from the environment is used
    assert [m["role"] for m in request.body["messages"]] == ["system", "user"]
    assert "Step 0" in request.body["messages"][1]["content"]

    # A garbage reply: every robot stays, all four answers counted invalid; no fallback (the backend answered).
    chat_server.push_completion("I am a teapot.")
    moved = [(0, 1), (3, 0), (1, 3), (4, 2)]
    pub.publish(state_message(ROOM, 1, moved))
    probe.spin_until(lambda: len(box["actions"]) > 1 and len(box["theta"]) > 1, WAIT,
                     "the answer to step 1")
    b = answers(box)[1]
    assert (b["episode"], b["step"]) == ("ep-1", 1)
    assert b["actions"] == [0] * 4 and b["valid"] == [False] * 4 and b["invalid"] == 4
    assert all(b["reasons"]) and not b["fallback"] and b["reply"] == "I am a teapot."
    t = decode(box["theta"][1])
    assert t.step == 1 and np.array_equal(t.x[:, 0], np.ones(4)) and not t.x[:, 1:].any()
    assert [m["role"] for m in chat_server.requests[1].body["messages"]] == ["system", "user", "assistant", "user"]

    # A repeated step and a done state are not asked. The node answering its parameter service after they
    # were sent shows it has read them; the next episode's first state is then the third request.
    pub.publish(state_message(ROOM, 1, moved))
    pub.publish(state_message(ROOM, 2, moved, done=True))
    assert probe.get_parameters("/llm_prompter", "backend") == ["http"]
    chat_server.push_completion(GOOD)
    pub.publish(state_message(ROOM, 0, episode="ep-2"))
    probe.spin_until(lambda: len(box["actions"]) > 2, WAIT, "the answer to the next episode's first state")
    assert [(m["episode"], m["step"]) for m in answers(box)] == [("ep-1", 0), ("ep-1", 1), ("ep-2", 0)]
    assert len(chat_server.requests) == 3 and [m["role"] for m in chat_server.requests[2].body["messages"]] == \
        ["system", "user"]                        # a new episode, a new conversation
    assert not fallbacks(box) and node.proc.poll() is None
    assert "llm_prompter ready" in node.output() and no_secret(node, box)
    rounds = [json.loads(line) for line in (tmp_path / "transcripts" / "ep-1.jsonl").read_text().splitlines()]
    assert [(r["episode"], r["step"], r["reply"]) for r in rounds] == [("ep-1", 0, GOOD), ("ep-1", 1, "I am a teapot.")]


def test_failures_fall_back_with_an_event_and_the_node_recovers(launch, probe, ros_env):
    # Each failure is told by its error, not by how fast the fallback came: the budget is far above what a
    # refused connection, a 500 or a 401 takes on any machine, and the slow server never answers within it.
    timeout_s = BUDGET
    port = closed_port()
    first = ChatServer(port)                      # up at start: the node's start-up check finds it
    try:
        node, pub, box = start(launch, probe, ros_env, f"http://127.0.0.1:{port}/v1", timeout_s)
    finally:
        first.shutdown()                          # then it dies: nothing listens on the node's address
    assert first.gets and first.gets[0].path == "/v1/models" and not first.requests

    def ask(step, what):
        before = len(box["actions"])
        pub.publish(state_message(ROOM, step))
        probe.spin_until(lambda: len(box["actions"]) > before and len(fallbacks(box)) > before, WAIT, what)
        return answers(box)[-1], fallbacks(box)[-1]

    a, event = ask(0, "the fallback for a dead server")
    assert a["fallback"] and a["actions"] == [0] * 4 and a["invalid"] == 4 and a["reply"] is None
    assert "connection failed" in a["error"] and event["step"] == 0 and event["source"] == "llm_prompter"
    assert event["detail"] == a["error"]
    assert decode(box["theta"][-1]).step == 0

    server = ChatServer(port)                     # the server comes up on the node's address
    try:
        a, event = ask(1, "the fallback for 500s")   # nothing scripted: every request gets a 500
        assert a["fallback"] and "HTTP 500" in a["error"]

        server.push(401, {"error": {"message": f"Incorrect API key provided: {KEY}"}})   # echoes the key
        a, event = ask(2, "the fallback for a 401")
        assert a["fallback"] and "HTTP 401" in a["error"] and "***" in a["error"] and KEY not in a["error"]

        server.push_completion(GOOD, delay_s=3600.0)            # never within timeout_s (ends at shutdown)
        a, event = ask(3, "the fallback for a slow server")
        # The round's own latency (the node's clock) is a lower bound on any machine: not before the budget.
        assert a["fallback"] and "no complete reply" in a["error"], a
        assert a["latency_ms"] >= (timeout_s - 0.1) * 1e3, a

        server.push_completion(GOOD)
        before = len(box["actions"])
        pub.publish(state_message(ROOM, 4))
        probe.spin_until(lambda: len(box["actions"]) > before, WAIT, "the answer once the server recovered")
        a = answers(box)[-1]
        assert a["step"] == 4 and not a["fallback"] and a["actions"] == GOOD_ACTIONS
    finally:
        server.shutdown()
    assert [e["step"] for e in fallbacks(box)] == [0, 1, 2, 3]
    assert [m["step"] for m in answers(box)] == [0, 1, 2, 3, 4]
    assert node.proc.poll() is None and no_secret(node, box)
    assert "LLM fallback" in node.output()


def test_the_node_stays_responsive_while_a_slow_reply_is_pending(launch, probe, ros_env, chat_server):
    # The reply of step 0 is held by the server until this test lets it go (not a delay that a busy machine
    # could outlast or fall short of): everything below happens while it is pending, by construction.
    node, pub, box = start(launch, probe, ros_env, chat_server.url, WAIT)
    client = probe.node.create_client(GetParameters, "/llm_prompter/get_parameters")
    probe.spin_until(client.service_is_ready, WAIT, "the parameter service")
    release = threading.Event()
    chat_server.push_completion(GOOD, hold=release)
    chat_server.push_completion(GOOD)
    pub.publish(state_message(ROOM, 0))
    probe.spin_until(lambda: len(chat_server.requests) == 1, WAIT, "the request of step 0")

    def get_parameters():
        # Sent again every 5 s until one is answered: a ready service only means this client has found the
        # server, which may not have found the client's reply reader yet (Fast DDS then drops the reply).
        futures: list = []
        last = {"sent": 0.0}

        def answered() -> bool:
            if time.monotonic() - last["sent"] >= 5.0:
                last["sent"] = time.monotonic()
                futures.append(client.call_async(GetParameters.Request(names=["timeout_s", "backend"])))
            return any(f.done() for f in futures)

        probe.spin_until(answered, WAIT, "the parameter service's answer")
        return next(f for f in futures if f.done()).result()

    try:
        # While the model is busy: the parameter service answers...
        result = get_parameters()
        assert [v.double_value for v in result.values][:1] == [WAIT]
        assert result.values[1].string_value == "http"
        assert not box["actions"]
        # ...and newer states are taken: step 2 replaces the pending step 1, which is never asked. Each state
        # is in the node's reader (acknowledged) before the service is asked once more, and its executor takes
        # a ready subscription before a ready service: the answer shows the node has read that state. So step 1
        # was pending when step 2 came (not overwritten unread in the reader's depth-1 queue).
        for step in (1, 2):
            pub.publish(state_message(ROOM, step))
            assert pub.wait_for_all_acked(Duration(seconds=WAIT)), f"state {step} not acknowledged"
            get_parameters()
        assert not box["actions"] and len(chat_server.requests) == 1
    finally:
        release.set()
    # Answers come in the order of their states: step 2's answer second means step 1 was never asked before it,
    # and nothing newer than step 2 is left to ask.
    probe.spin_until(lambda: len(box["actions"]) >= 2, WAIT, "the answers to steps 0 and 2")
    steps = [a["step"] for a in answers(box)]
    assert steps == [0, 2] and len(chat_server.requests) == 2
    assert "Step 2" in chat_server.requests[1].body["messages"][-1]["content"]
    assert answers(box)[1]["superseded"] == 1        # step 1, replaced while it was pending
    assert not any(a["fallback"] for a in answers(box)) and node.proc.poll() is None


def test_timeout_s_changes_while_running_and_fixed_parameters_are_refused(launch, probe, ros_env, chat_server):
    """`ros2 param set /llm_prompter timeout_s 1.0` (the SetParameters service) gives the next round the new
    budget. The node starts with 60 s and the server holds its reply until the test ends, so a fallback within
    the 1 s budget can only come from the new value. A bad value and a read-only parameter are refused."""
    node, pub, box = start(launch, probe, ros_env, chat_server.url, WAIT)
    for bad in ({"timeout_s": 0.0}, {"timeout_s": "soon"}):
        [result] = probe.set_parameters("/llm_prompter", **bad)
        assert not result.successful and result.reason, bad
    for fixed in ({"backend": "embedded"}, {"base_url": "http://127.0.0.1:9/v1"}, {"rounds_per_session": 2}):
        [result] = probe.set_parameters("/llm_prompter", **fixed)
        assert not result.successful and "read-only" in result.reason, (fixed, result.reason)
    [result] = probe.set_parameters("/llm_prompter", timeout_s=1.0)
    assert result.successful, result.reason
    release = threading.Event()
    chat_server.push_completion(GOOD, hold=release)
    try:
        pub.publish(state_message(ROOM, 0))
        probe.spin_until(lambda: fallbacks(box), WAIT, "the fallback of step 0")
    finally:
        release.set()
    assert "within 1 s" in fallbacks(box)[0]["detail"], fallbacks(box)
    assert f"/llm_prompter: parameter timeout_s: {WAIT!r} -> 1.0" in node.output()
    assert no_secret(node, box) and node.proc.poll() is None


@pytest.mark.parametrize("args,name", [
    (["-p", "llm_prompter:backend:=grpc"], "backend"),
    (["-p", "llm_prompter:backend:=http", "-p", "llm_prompter:model:=m"], "base_url"),
    (["-p", "llm_prompter:backend:=http", "-p", "llm_prompter:base_url:=http://127.0.0.1:9/v1",
      "-p", "llm_prompter:model:=m", "-p", "llm_prompter:theta:=hidden"], "theta"),
    (["-p", "llm_prompter:backend:=http", "-p", "llm_prompter:base_url:=http://127.0.0.1:9/v1",
      "-p", "llm_prompter:model:=m", "-p", f"llm_prompter:api_key_env:={KEY}"], "api_key_env"),
    (["-p", "llm_prompter:model_path:=/nonexistent/model.gguf"], "model_path"),
    (["-p", "llm_prompter:adapter:=/nonexistent/lora"], "adapter"),
    (["-p", "llm_prompter:backend:=http", "-p", "llm_prompter:base_url:=http://127.0.0.1:9/v1",
      "-p", "llm_prompter:model:=m", "-p", "llm_prompter:prompt:=local"], "prompt"),
    (["-p", "llm_prompter:unstick:=2"], "unstick"),           # prompt auto: not the local prompts' scoring
    # nothing answers at the URL (the discard port): stopped at start, not a fallback at every step
    (["-p", "llm_prompter:backend:=http", "-p", "llm_prompter:base_url:=http://127.0.0.1:9/v1",
      "-p", "llm_prompter:model:=m"], "base_url"),
])
def test_a_bad_configuration_stops_the_node_naming_the_parameter(launch, ros_env, args, name):
    node = launch("llm_prompter", *args, params=ROOM)
    assert node.proc.wait(timeout=WAIT) == 2
    out = node.output()
    assert f"error: {ROOM}: parameter '{name}'" in out, out
    if name == "base_url" and "127.0.0.1:9/" in " ".join(args):
        assert "GET http://127.0.0.1:9/v1/models: nothing answers" in out, out
    assert KEY not in out                         # a key put where its variable's name belongs is not echoed
