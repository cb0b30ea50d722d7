"""The fleet as a service, end to end: scripts/bringup.sh --lifelong on the small room with the generator, over real
DDS, with an operator's hands on it (a goal clicked in RViz2, a robot taken out and back, task_manager killed and
restarted, Ctrl-C). Every wait is for a condition on the graph's own messages, never a fixed sleep."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from collections import Counter
from pathlib import Path

import pytest

from llm_nar_ros.domains import domain
from llm_nar_ros.eval.lifelong_graph import heard_once
from support.probe import Probe
from support.ros_env import isolated_env

ROOT = Path(__file__).resolve().parents[1]
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"


class EventLog:
    """The monitor's events.jsonl, re-read on demand."""

    def __init__(self, path: Path):
        self.path = path

    def rows(self) -> list[dict]:
        if not self.path.is_file():
            return []
        return [json.loads(line) for line in self.path.read_text().splitlines() if line.strip()]

    def named(self, *names: str) -> list[dict]:
        return [e for e in heard_once(self.rows()) if e["event"] in names]


def wait_for(predicate, timeout: float, what: str, proc: subprocess.Popen, logs: Path):
    deadline = time.monotonic() + timeout
    while True:
        got = predicate()
        if got:
            return got
        if proc.poll() is not None:
            pytest.fail(f"bring-up ended (exit {proc.returncode}) while waiting for {what}:\n{tails(logs)}")
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for {what}:\n{tails(logs)}")
        time.sleep(0.2)


def tails(logs: Path) -> str:
    return "".join(f"\n--- {f.name} ---\n" + "\n".join(f.read_text().splitlines()[-12:])
                   for f in sorted(logs.glob("*.log")))


@pytest.mark.slow
def test_a_lifelong_room_serves_a_clicked_goal_survives_a_robot_out_and_a_task_manager_restart(tmp_path, monkeypatch):
    dom = domain("tests-graph", 1)
    logs = tmp_path / "logs"
    env = isolated_env(None)
    proc = subprocess.Popen([str(ROOT / "scripts/bringup.sh"), str(ROOM), "--lifelong", "--seed", "3",
                             "--domain", str(dom), "--speedup", "4", "--timeout", "240", "--log-dir", str(logs),
                             "--no-picture"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    events = EventLog(logs / "events.jsonl")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(dom))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    probe = None
    try:
        wait_for(lambda: events.named("task_done"), 240, "a first task done (the generator's)", proc, logs)
        from geometry_msgs.msg import PoseStamped
        from std_msgs.msg import String

        from llm_nar_ros.qos import RELIABLE_QOS

        probe = Probe("test_lifelong_operator")
        goal_pub = probe.node.create_publisher(PoseStamped, "goal_pose", 5)
        fleet_pub = probe.node.create_publisher(String, "mapf/fleet", RELIABLE_QOS)
        probe.wait_for_subscriber(goal_pub, 60)
        probe.wait_for_subscriber(fleet_pub, 60)

        # 1. RViz2's 2D Goal Pose: cell (2, 3) of the 0.6 m room, clicked a little off its centre.
        pose = PoseStamped()
        pose.header.frame_id = "map"
        pose.pose.position.x, pose.pose.position.y = 2 * 0.6 + 0.2, 3 * 0.6 + 0.41
        pose.pose.orientation.w = 1.0
        goal_pub.publish(pose)
        added = wait_for(lambda: [e for e in events.named("task_added") if e["task"]["source"] == "goal_pose"], 60,
                         "the clicked goal added", proc, logs)
        goal_id = added[0]["task"]["id"]
        assert added[0]["task"]["errands"] == [[2, 3]]
        wait_for(lambda: [e for e in events.named("task_done") if e["task"]["id"] == goal_id], 180,
                 f"the clicked goal {goal_id} served", proc, logs)

        # 2. A robot taken out by hand: offline, the others keep finishing errands, then back.
        fleet_pub.publish(String(data=json.dumps({"robot": "limo2", "command": "offline"})))
        # (on a busy host limo2 may have been out once already, stuck behind stale mocap: that one is not ours)
        off = wait_for(lambda: [e for e in events.named("robot_offline")
                                if e["robot"] == "limo2" and e["cause"] == "command"], 60,
                       "limo2 offline by the command", proc, logs)
        off_at = off[0]["stamp"]
        wait_for(lambda: len([e for e in events.named("errand_done") if e["stamp"] > off_at
                              and e["task"]["robot"] != "limo2"]) >= 2, 180,
                 "two errands done by the others while limo2 is out", proc, logs)
        fleet_pub.publish(String(data=json.dumps({"robot": "limo2", "command": "online"})))
        back = wait_for(lambda: [e for e in events.named("robot_online")
                                 if e["robot"] == "limo2" and e["stamp"] > off_at], 60, "limo2 back", proc, logs)
        on_at = back[0]["stamp"]
        assert not [e for e in events.named("errand_done")
                    if off_at < e["stamp"] < on_at and e["task"]["robot"] == "limo2"]   # it did nothing while out

        # 3. task_manager killed (SIGKILL) and restarted from its journal.
        done_before = len(events.named("task_done"))
        pid = int([line.split()[0] for line in (logs / "pids").read_text().splitlines()
                   if line.split()[1] == "task_manager"][-1])
        os.killpg(pid, signal.SIGKILL)
        subprocess.run([str(ROOT / "scripts/restart_node.sh"), str(logs), "task_manager"], check=True, env=env,
                       capture_output=True)
        wait_for(lambda: len(events.named("task_done")) >= done_before + 3, 240,
                 "three more tasks done after the restart", proc, logs)
    finally:
        if probe is not None:
            probe.close()
        # 4. Ctrl-C: the run ends cleanly with its metrics.
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err + tails(logs)
    result = json.loads(out.strip().splitlines()[-1])
    assert result["ok"] is True and result["reason"] == "stopped" and result["executed_collisions"] == 0
    # The journal is exact: every task done once, in the journal as in the events, none lost.
    journal = json.loads((logs / "task_journal.json").read_text())
    status = {str(t["id"]): t["status"] for t in journal["tasks"]}
    done = Counter(e["task"]["id"] for e in events.named("task_done"))
    assert done and max(done.values()) == 1, done
    assert {i for i, s in status.items() if s == "done"} == set(done)
    assert {e["task"]["id"] for e in events.named("task_added")} <= set(status)
    assert result["tasks_done"] == len(done) and result["tasks_done_twice"] == 0
    assert not (logs / "pids").exists()
