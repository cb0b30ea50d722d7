"""dispatcher over real DDS: the probe plays grid_state (latched state), the planner and mocap."""

from __future__ import annotations

import json
import time

from geometry_msgs.msg import PoseStamped, Twist
from std_msgs.msg import String

from llm_nar_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS

CELL = 0.5


def write_params(path, starts, max_speed="0.3"):
    path.write_text(f"""/**:
  ros__parameters:
    map_rows: [".....", ".....", ".....", "....."]
    cell_size: {CELL}
    map_origin: [0.0, 0.0]
    robots: [limo1, limo2]
    starts: {list(starts)}
    goals: [4, 3, 0, 3]
    t_max: 0
dispatcher:
  ros__parameters:
    max_speed: {max_speed}
    stale_timeout_s: 0.5
""")
    return path


def centre(cell):
    return ((cell[0] + 0.5) * CELL, (cell[1] + 0.5) * CELL)


class World:
    """State publisher (latched), joint-action publisher, pose feeder at ~50 Hz, twist and event logs."""

    def __init__(self, probe, positions):
        self.probe = probe
        self.state = {"episode": "ep-t", "step": 0, "stamp": 0.0, "robots": ["limo1", "limo2"],
                      "positions": [list(p) for p in positions], "goals": [[4, 3], [0, 3]], "t_max": 15,
                      "done": False}
        node = probe.node
        self.pub_state = node.create_publisher(String, "mapf/state", LATCHED_QOS)
        self.pub_action = node.create_publisher(String, "mapf/joint_action", LATCHED_QOS)
        self.pub_pose = [node.create_publisher(PoseStamped, f"mocap/{r}/pose", SENSOR_QOS) for r in ("limo1", "limo2")]
        self.twists = {r: [] for r in ("limo1", "limo2")}
        for r in self.twists:
            node.create_subscription(Twist, f"{r}/cmd_vel", self.twists[r].append, RELIABLE_QOS)
        self.events = []
        node.create_subscription(String, "mapf/events", lambda m: self.events.append(json.loads(m.data)),
                                 RELIABLE_QOS)
        self.points = [centre(p) for p in positions]
        self.feeding = True
        self.actions = None
        self.last_pose = self.last_action = 0.0

    def start(self, actions):
        self.probe.wait_for_subscriber(self.pub_action, timeout=10.0)
        self.probe.wait_for_subscriber(self.pub_state, timeout=10.0)
        self.probe.spin_until(lambda: all(self.twists.values()), 10.0, "cmd_vel of both robots")
        self.pub_state.publish(String(data=json.dumps(self.state)))
        self.actions = actions

    def spin_until(self, predicate, timeout=8.0, what="condition"):
        def step():
            now = time.monotonic()
            if self.feeding and now - self.last_pose >= 0.02:
                self.last_pose = now
                for pub, (x, y) in zip(self.pub_pose, self.points):
                    msg = PoseStamped()
                    msg.pose.position.x, msg.pose.position.y = x, y
                    msg.pose.orientation.w = 1.0
                    pub.publish(msg)
            # Re-sent until answered: DDS does not order the state and the action across topics.
            if self.actions is not None and now - self.last_action >= 0.5:
                self.last_action = now
                self.pub_action.publish(String(data=json.dumps(
                    {"episode": "ep-t", "step": 0, "actions": self.actions, "planner": "test"})))
            return predicate()
        self.probe.spin_until(step, timeout, what)


def is_zero(t: Twist) -> bool:
    return (t.linear.x, t.linear.y, t.linear.z, t.angular.z) == (0.0, 0.0, 0.0, 0.0)


def test_moves_limo1_right_and_stops_at_the_target(probe, launch, tmp_path):
    launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 4, 3]))
    w = World(probe, [(0, 0), (4, 3)])
    w.start([4, 0])
    w.spin_until(lambda: w.twists["limo1"] and w.twists["limo1"][-1].linear.x > 0.0, what="limo1 moving right")
    t = w.twists["limo1"][-1]
    assert abs(t.linear.y) < 1e-9 and 0.0 < t.linear.x <= 0.3
    assert is_zero(w.twists["limo2"][-1])            # limo2 stays: it is on its cell centre
    w.points[0] = centre((1, 0))
    n = len(w.twists["limo1"])
    w.spin_until(lambda: len(w.twists["limo1"]) > n + 10 and all(map(is_zero, w.twists["limo1"][-5:])),
                 what="zero twist at the target")


def test_conflicting_joint_action_moves_neither(probe, launch, tmp_path):
    launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 2, 0]))
    w = World(probe, [(0, 0), (2, 0)])
    w.start([4, 3])                                   # both into (1, 0): a vertex conflict
    w.spin_until(lambda: any(e["source"] == "dispatcher" and "revert" in e.get("detail", "") for e in w.events),
                 what="the dispatcher's re-check event")
    ev = next(e for e in w.events if "revert" in e.get("detail", ""))
    assert "limo1" in ev["detail"] and "limo2" in ev["detail"] and ev["step"] == 0
    n1, n2 = len(w.twists["limo1"]), len(w.twists["limo2"])
    w.spin_until(lambda: len(w.twists["limo1"]) > n1 + 10 and len(w.twists["limo2"]) > n2 + 10,
                 what="more twists")
    assert all(map(is_zero, w.twists["limo1"][n1:])) and all(map(is_zero, w.twists["limo2"][n2:]))


def test_stale_mocap_gives_zero_twist(probe, launch, tmp_path):
    launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 4, 3]))
    w = World(probe, [(0, 0), (4, 3)])
    w.start([4, 0])
    w.spin_until(lambda: w.twists["limo1"] and w.twists["limo1"][-1].linear.x > 0.0, what="limo1 moving right")
    w.feeding = False                                 # mocap goes quiet, the plan stays
    w.spin_until(lambda: is_zero(w.twists["limo1"][-1]) and any(e["event"] == "stale" for e in w.events),
                 what="zero twist and a stale event")


def test_bad_parameter_exits_2(launch, tmp_path):
    node = launch("dispatcher", params=write_params(tmp_path / "bad.yaml", [0, 0, 4, 3], max_speed="-1.0"))
    assert node.proc.wait(timeout=15) == 2
    out = node.output()
    assert "max_speed" in out and "bad.yaml" in out


def test_a_joint_action_that_arrives_before_its_state_is_held_and_driven(probe, launch, tmp_path):
    """On a loaded machine the planner's answer to step k can overtake grid_state's state of step k (two
    publishers): the dispatcher keeps it and drives it once the state arrives (seen in a CI run)."""
    launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 4, 3]))
    w = World(probe, [(0, 0), (4, 3)])
    w.probe.wait_for_subscriber(w.pub_action, timeout=10.0)
    w.probe.wait_for_subscriber(w.pub_state, timeout=10.0)
    w.spin_until(lambda: all(w.twists.values()), 10.0, "cmd_vel of both robots")
    # The action of step 0 first (published once: no re-sending), then, a moment later, its state.
    w.pub_action.publish(String(data=json.dumps({"episode": "ep-t", "step": 0, "actions": [4, 0],
                                                 "planner": "test"})))
    t0 = time.monotonic()
    w.spin_until(lambda: time.monotonic() - t0 > 0.5, what="a pause")
    assert all(map(is_zero, w.twists["limo1"][-5:]))  # nothing to drive yet
    w.pub_state.publish(String(data=json.dumps(w.state)))
    w.spin_until(lambda: w.twists["limo1"][-1].linear.x > 0.0, what="limo1 moving right after its state")
