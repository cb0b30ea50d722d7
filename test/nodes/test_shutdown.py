"""How every node ends: exit 0 on SIGINT and on SIGTERM (no abort, no traceback), exit 2 on a bad params file.

Each node executable of setup.py runs as a real process (``ros2 run`` via the ``launch`` fixture) with the
room params (the fleet's nodes), is waited for until it is ready (its start-up log line or its subscription
in the ROS graph, then an answered parameter call: it spins), then gets one signal. The LLM node runs the
embedded model and is signalled while it answers a state: the reply in flight must be cancelled, not left
running in torch while the interpreter exits (that aborted the process: "terminate called without an active
exception").
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
from rcl_interfaces.srv import ListParameters
from std_msgs.msg import String

from llm_nar_ros.nodes.common import LATCHED_QOS
from support.fleet_inputs import state_message

ROOT = Path(__file__).resolve().parents[2]
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"
BAG = ROOT / "test" / "data" / "bags" / "room-5x4_agents-4"
BAD_OUTPUT = ("terminate called", "Traceback", "Aborted", "core dumped", "Segmentation fault")
SIGNALS = {"SIGINT": signal.SIGINT, "SIGTERM": signal.SIGTERM}


def log_says(text: str):
    return lambda node, probe: text in node.output()


def subscribed(topic: str):
    return lambda node, probe: probe.node.count_subscribers(topic) > 0


# executable -> (extra ROS arguments (tmp is the test's tmp_path), ready condition, what it waits for).
# bag_play and fleet_probe declare no fleet parameters, so the room params file is not theirs (its '/**' keys
# would be refused as undeclared): they run on their own parameters, as in scripts/bringup.sh.
NO_FLEET = {"bag_play", "fleet_probe"}
# Ready also means spinning (a signal between the ready log and the executor's start is another case): every
# node but bag_play, whose body plays instead of spinning, is asked for its parameter list first.
NOT_SPINNING = {"bag_play"}
CASES = {
    "kinematic_sim": (lambda tmp: [], log_says("simulating 4 robots"), "its start-up log"),
    "mocap": (lambda tmp: [], log_says("mocap for 4 robots"), "its start-up log"),
    "grid_state": (lambda tmp: [], log_says("grid_state ready"), "its ready log"),
    "dispatcher": (lambda tmp: [], log_says("dispatcher ready"), "its ready log"),
    "expert": (lambda tmp: [], log_says("expert ready"), "its ready log"),
    "gnn_nar": (lambda tmp: [], log_says("gnn_nar ready"), "its ready log"),
    "fusion": (lambda tmp: [], log_says("fusion ready"), "its ready log"),
    "fleet_view": (lambda tmp: [], log_says("fleet_view ready"), "its ready log"),
    # the room's fleet in lifelong mode, with a journal (written at start-up)
    "task_manager": (lambda tmp: ["-p", "mode:=lifelong", "-p", f"journal:={tmp / 'tasks.json'}"],
                     log_says("task_manager ready"), "its ready log"),
    "lifelong_planner": (lambda tmp: ["-p", "mode:=lifelong"], log_says("lifelong_planner ready"), "its ready log"),
    "episode_monitor": (lambda tmp: [], subscribed("mapf/events"), "its mapf/events subscription"),
    "bag_record": (lambda tmp: ["-p", f"output:={tmp / 'rec'}"], log_says("recording"), "its recording log"),
    "bag_play": (lambda tmp: ["-p", f"bag:={BAG}", "-p", "loop:=true"], log_says("playing"), "its playing log"),
    "fleet_probe": (lambda tmp: ["-p", "probe_s:=60.0", "-p", "names:=[nobody_here]"], subscribed("mapf/heartbeat"),
                    "its mapf/heartbeat subscription"),
}
LLM = "llm_prompter"   # its own test below: signalled while it answers


def spinning(probe, name: str) -> None:
    """Wait until node ``name`` answers a parameter service call: its executor is spinning.

    The call is sent again every 5 s until one is answered: a ready service only means this client has found
    the server; the server may not have found the client's reply reader yet, and Fast DDS then drops the reply
    ("failed to send response (timeout)", seen on a busy machine)."""
    client = probe.node.create_client(ListParameters, f"/{name}/list_parameters")
    probe.spin_until(client.service_is_ready, 60, f"{name}'s parameter services")
    futures: list = []
    last = {"sent": 0.0}

    def answered() -> bool:
        if time.monotonic() - last["sent"] >= 5.0:
            last["sent"] = time.monotonic()
            futures.append(client.call_async(ListParameters.Request()))
        return any(f.done() for f in futures)

    probe.spin_until(answered, 60, f"{name} to answer list_parameters (spinning)")
    probe.node.destroy_client(client)


def node_executables() -> set[str]:
    text = (ROOT / "setup.py").read_text()
    return set(re.findall(r'"(\w+) = llm_nar_ros\.nodes\.\w+:main"', text))


def assert_clean_exit(node, sig_name: str) -> str:
    try:
        code = node.proc.wait(timeout=120)     # a bound for a hung process only; a clean exit takes seconds
    except subprocess.TimeoutExpired:
        pytest.fail(f"still running 120 s after {sig_name}:\n{node.output()[-3000:]}")
    out = node.output()
    assert code == 0, f"exit code {code} after {sig_name}:\n{out[-3000:]}"
    bad = [b for b in BAD_OUTPUT if b in out]
    assert not bad, f"{bad} in the output after {sig_name}:\n{out[-3000:]}"
    return out


def test_every_node_executable_has_a_shutdown_case():
    assert node_executables() == set(CASES) | {LLM}


@pytest.mark.parametrize("sig_name", list(SIGNALS))
@pytest.mark.parametrize("exe", list(CASES))
def test_node_exits_0_on_signal(launch, probe, tmp_path, exe, sig_name):
    extra, ready, what = CASES[exe]
    node = launch(exe, *extra(tmp_path), params=None if exe in NO_FLEET else ROOM)
    probe.spin_until(lambda: ready(node, probe) or node.proc.poll() is not None, 120, f"{exe}: {what}")
    assert node.proc.poll() is None, f"{exe} ended before the signal:\n{node.output()[-3000:]}"
    if exe not in NOT_SPINNING:
        spinning(probe, exe)
    os.killpg(node.proc.pid, SIGNALS[sig_name])
    out = assert_clean_exit(node, sig_name)
    if exe == "bag_record":
        assert "closed" in out          # the bag was finished, not cut off


@pytest.mark.slow
@pytest.mark.parametrize("sig_name", list(SIGNALS))
def test_llm_prompter_exits_0_on_signal_while_answering(launch, probe, tmp_path, sig_name):
    transcripts = tmp_path / "transcripts"
    node = launch(LLM, "-p", f"llm_prompter:transcript_dir:={transcripts}", params=ROOM)   # embedded model
    pub = probe.node.create_publisher(String, "mapf/state", LATCHED_QOS)
    # The first load of the embedded model dequantises it (about 20 s here); later loads read a cache.
    probe.spin_until(lambda: "llm_prompter ready" in node.output() or node.proc.poll() is not None, 300,
                     "llm_prompter ready")
    assert node.proc.poll() is None, node.output()[-3000:]
    probe.wait_for_subscriber(pub, 60)
    pub.publish(state_message(ROOM, 0, episode="shutdown"))
    # The worker opens the episode's transcript right before it asks the model: from then on it is answering,
    # and its first (cold) answer takes far longer than the signal takes to arrive.
    transcript = transcripts / "shutdown.jsonl"
    probe.spin_until(lambda: transcript.exists() or node.proc.poll() is not None, 60, "the answer to begin")
    os.killpg(node.proc.pid, SIGNALS[sig_name])
    out = assert_clean_exit(node, sig_name)
    # The reply in flight was cancelled at shutdown (the session logs that round as a failed one) and its
    # fallback was not published.
    [record] = [json.loads(ln) for ln in transcript.read_text().splitlines()]
    assert record["step"] == 0 and record["fallback"] and "shutting down" in record["error"], record
    assert "LLM fallback" not in out


# -- bad params files: one `error:` line naming the file and the line, exit 2, before rclpy starts ----------

def bad_files(tmp: Path) -> dict[str, tuple[Path, int]]:
    binary = tmp / "binary.yaml"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))        # a picture given by mistake
    syntax = tmp / "syntax.yaml"
    syntax.write_text("/**:\n  ros__parameters:\n    robots: [limo1, limo2\n    t_max: 0\n")
    mixed = tmp / "mixed.yaml"
    text = ROOM.read_text().replace("map_origin: [0.0, 0.0]", "map_origin: [0, 0.5]")
    mixed.write_text(text)
    line = next(i for i, ln in enumerate(text.splitlines(), 1) if "map_origin" in ln)
    return {"binary": (binary, 1), "syntax": (syntax, 4), "mixed": (mixed, line)}


@pytest.mark.parametrize("exe, kind", [("expert", "syntax"), ("dispatcher", "binary"), ("grid_state", "mixed")])
def test_node_with_a_bad_params_file_exits_2_with_one_error_line(launch, tmp_path, exe, kind):
    path, line = bad_files(tmp_path)[kind]
    node = launch(exe, params=path)
    try:
        code = node.proc.wait(timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{exe} still running with a bad params file:\n{node.output()[-3000:]}")
    lines = [ln for ln in node.output().splitlines() if ln.strip()]
    assert code == 2, node.output()
    assert len(lines) == 1 and lines[0].startswith(f"error: {path}:{line}: "), lines
    assert "RCLError" not in lines[0]


def test_bringup_checks_the_params_file_before_starting_anything(tmp_path, ros_env):
    path, line = bad_files(tmp_path)["mixed"]
    proc = subprocess.run([str(ROOT / "scripts" / "bringup.sh"), str(path), "--log-dir", str(tmp_path / "logs")],
                          capture_output=True, text=True, env=ros_env, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.splitlines() == [f"error: {path}:{line}: section '/**', parameter 'map_origin': list mixes "
                                        "integer and double values ('0.5' is double): a ROS list holds one type "
                                        "(write 1.0, not 1, in a list of doubles)"]
    assert not (tmp_path / "logs").exists()      # nothing was started


def test_a_parameter_refused_at_start_up_is_logged_by_the_node_too(launch):
    """The same `error:` line on stderr and through the node's logger (its ROS log file and /rosout)."""
    node = launch("dispatcher", "-p", "geofence_margin:=-1.0", params=ROOM)
    assert node.proc.wait(timeout=120) == 2, node.output()
    errors = [ln for ln in node.output().splitlines() if ln.startswith("error: ")]
    assert len(errors) == 1 and "geofence_margin" in errors[0], node.output()
    logs = list(Path(os.environ["ROS_LOG_DIR"]).glob(f"*_{node.proc.pid}_*.log"))
    assert len(logs) == 1, f"no ROS log file of pid {node.proc.pid}"
    assert errors[0] in logs[0].read_text()
