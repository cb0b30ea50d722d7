"""execution: tpg end to end: scripts/bringup.sh --execution tpg on the small room over real DDS, one robot held
by hand in kinematic_sim (its `hold_robot` parameter, the way an operator would set it). While it is held the
others keep moving (their progress on mapf/progress grows) and none is sent into its cell; the episode ends with
every robot on its goal, no executed collision, no refusal, exit 0. Every wait is for a condition on the graph's
own messages."""

from __future__ import annotations

import json
import os
import signal
import subprocess
from pathlib import Path

import pytest

from llm_nar_ros.domains import domain
from support.probe import Probe
from support.ros_env import isolated_env

ROOT = Path(__file__).resolve().parents[1]
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"


@pytest.mark.slow
def test_a_held_robot_holds_only_the_robots_that_need_its_cell(tmp_path, monkeypatch):
    from std_msgs.msg import String

    from llm_nar_ros.core.messages import parse
    from llm_nar_ros.qos import LATCHED_QOS, RELIABLE_QOS

    dom = domain("tests-graph", 3)   # test_graph.py takes 0, 2, 4-7, 11; lifelong 1; readme 10
    logs = tmp_path / "logs"
    env = isolated_env(None)
    proc = subprocess.Popen([str(ROOT / "scripts/bringup.sh"), str(ROOM), "--execution", "tpg", "--domain", str(dom),
                             "--speedup", "2", "--timeout", "240", "--log-dir", str(logs), "--no-picture"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(dom))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    probe = None
    try:
        probe = Probe("test_tpg_operator")
        progress = probe.collect(String, "mapf/progress", LATCHED_QOS)
        events = probe.collect(String, "mapf/events", RELIABLE_QOS)

        def newest():
            return parse("progress", progress[-1].data) if progress else None

        def ended() -> bool:
            return proc.poll() is not None

        probe.spin_until(lambda: ended() or (newest() is not None and any(newest()["targets"])), 180,
                         "the first targets on mapf/progress")
        assert not ended(), proc.communicate()
        first = newest()
        # Hold the robot that moves last in the room's plan: limo3, for 6 graph seconds.
        held = "limo3"
        hi = first["robots"].index(held)
        (result,) = probe.set_parameters("/kinematic_sim", hold_robot=f"{held}:6.0")
        assert result.successful, result.reason
        delayed = []
        probe.spin_until(lambda: ended() or [e for e in map(lambda m: json.loads(m.data), events)
                                             if e["event"] == "robot_delayed" and e.get("robot") == held
                                             and not delayed.append(e)], 60, "robot_delayed")
        assert delayed, "no robot_delayed event"
        start = delayed[0]["stamp"]
        probe.spin_until(lambda: ended() or [e for e in map(lambda m: json.loads(m.data), events)
                                             if e["event"] == "robot_released" and e.get("robot") == held], 60,
                         "robot_released")
        during = [p for p in map(lambda m: parse("progress", m.data), progress)
                  if start <= p["stamp"] <= start + 6.0]
        assert during, "no progress while the robot was held"
        others = [i for i in range(len(first["robots"])) if i != hi]
        # The others went on while it was held ...
        assert sum(during[-1]["progress"][i] for i in others) > sum(during[0]["progress"][i] for i in others) \
            or during[-1]["step"] > during[0]["step"], (during[0], during[-1])
        # ... and nobody was sent into the cell it stood in.
        held_cells = {tuple(p["cells"][hi]) for p in during} | {tuple(p["targets"][hi]) for p in during
                                                                if p["targets"][hi] is not None}
        intruders = [(p["seq"], first["robots"][i]) for p in during for i in others
                     if p["targets"][i] is not None and tuple(p["targets"][i]) in held_cells
                     and tuple(p["targets"][i]) == tuple(p["cells"][hi])]
        assert not intruders, intruders
        out, err = proc.communicate(timeout=240)
    finally:
        if probe is not None:
            probe.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            proc.communicate(timeout=60)
    assert proc.returncode == 0, err[-3000:]
    result = json.loads(out.strip().splitlines()[-1])
    assert result["ok"] is True and result["reason"] == "all_at_goal" and result["executed_collisions"] == 0
    assert result["execution"] == "tpg" and result["tpg_refusals"] == 0, result
    assert result["events"].get("refused", 0) == 0, result
    assert result["moves"] >= 4
