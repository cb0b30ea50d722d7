"""dispatcher over real DDS: the probe plays grid_state (latched state), the planner and mocap."""

from __future__ import annotations

import json
import time

from geometry_msgs.msg import PoseStamped, Twist
from std_msgs.msg import String

from llm_nar_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS

CELL = 0.5
WAIT = 60.0  # s: deadline of every wait, reached only when something is broken, not on a busy machine


def write_params(path, starts, max_speed="0.3", stale_timeout="0.5"):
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
    stale_timeout_s: {stale_timeout}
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
        self.stamp_age = None   # seconds: stamp poses this far in the past (wall clock); None: no stamp
        self.actions = None
        self.last_pose = self.last_action = 0.0

    def start(self, actions):
        self.probe.wait_for_subscriber(self.pub_action, timeout=WAIT)
        self.probe.wait_for_subscriber(self.pub_state, timeout=WAIT)
        self.probe.spin_until(lambda: all(self.twists.values()), WAIT, "cmd_vel of both robots")
        self.pub_state.publish(String(data=json.dumps(self.state)))
        self.actions = actions

    def spin_until(self, predicate, timeout=WAIT, what="condition"):
        def step():
            now = time.monotonic()
            if self.feeding and now - self.last_pose >= 0.02:
                self.last_pose = now
                for pub, (x, y) in zip(self.pub_pose, self.points):
                    msg = PoseStamped()
                    msg.pose.position.x, msg.pose.position.y = x, y
                    msg.pose.orientation.w = 1.0
                    if self.stamp_age is not None:
                        t = time.time() - self.stamp_age
                        msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), int((t % 1) * 1e9)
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


def test_the_same_joint_action_again_keeps_the_robot_at_speed(probe, launch, tmp_path):
    """The World re-sends its joint action every 0.5 s (as a latched copy or a re-publishing planner would):
    a copy must not reset the speed ramp, which dropped the command from 0.3 to 0.016 m/s at every copy.
    (stale_timeout_s 5: a stall of this test process must not slow the robot by the pose age instead.)"""
    launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 4, 3], stale_timeout="5.0"))
    w = World(probe, [(0, 0), (4, 3)])
    w.start([4, 0])
    w.spin_until(lambda: w.twists["limo1"] and w.twists["limo1"][-1].linear.x > 0.29, what="limo1 at 0.3 m/s")
    n, resent = len(w.twists["limo1"]), w.last_action
    # two more copies of the action, and the twists after them
    w.spin_until(lambda: w.last_action > resent + 0.9 and len(w.twists["limo1"]) > n + 20, what="two copies")
    after = [t.linear.x for t in w.twists["limo1"][n:]]
    assert min(after) > 0.29, after


def test_conflicting_joint_action_moves_neither(probe, launch, tmp_path):
    launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 2, 0]))
    w = World(probe, [(0, 0), (2, 0)])
    w.start([4, 3])                                   # both into (1, 0): a vertex conflict
    w.spin_until(lambda: any(e["source"] == "dispatcher" and "conflict" in e.get("detail", "") for e in w.events),
                 what="the dispatcher's re-check event")
    ev = next(e for e in w.events if "conflict" in e.get("detail", ""))
    assert ev["event"] == "refused" and ev["robots"] == ["limo1", "limo2"]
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
    assert node.proc.wait(timeout=WAIT) == 2
    out = node.output()
    assert "max_speed" in out and "bad.yaml" in out


def test_a_joint_action_that_arrives_before_its_state_is_held_and_driven(probe, launch, tmp_path):
    """On a loaded machine the planner's answer to step k can overtake grid_state's state of step k (two
    publishers): the dispatcher keeps it and drives it once the state arrives (seen in a CI run)."""
    launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 4, 3]))
    w = World(probe, [(0, 0), (4, 3)])
    w.probe.wait_for_subscriber(w.pub_action, timeout=WAIT)
    w.probe.wait_for_subscriber(w.pub_state, timeout=WAIT)
    w.spin_until(lambda: all(w.twists.values()), WAIT, "cmd_vel of both robots")
    # The action of step 0 first (published once: no re-sending), then, a moment later, its state.
    w.pub_action.publish(String(data=json.dumps({"episode": "ep-t", "step": 0, "actions": [4, 0],
                                                 "planner": "test"})))
    # A pause counted in the dispatcher's own output, not timed here: 10 more twists of limo1 (a held robot gets
    # a zero twist every ZERO_EVERY control periods) span at least 10 of its control periods, however late this
    # process reads them.
    n = len(w.twists["limo1"])
    w.spin_until(lambda: len(w.twists["limo1"]) >= n + 10, WAIT, "10 more twists of limo1")
    assert all(map(is_zero, w.twists["limo1"][n:]))  # nothing to drive yet
    w.pub_state.publish(String(data=json.dumps(w.state)))
    w.spin_until(lambda: w.twists["limo1"][-1].linear.x > 0.0, what="limo1 moving right after its state")


def _events(w, name):
    return [e for e in w.events if e["event"] == name and e["source"] == "dispatcher"]


def test_a_forged_far_state_is_refused_and_the_robot_holds(probe, launch, tmp_path):
    """The state says limo1 is on (3, 2); its own mocap has it on (0, 0): 'right' is refused, not driven."""
    launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 4, 3]))
    w = World(probe, [(0, 0), (4, 3)])
    w.state["positions"] = [[3, 2], [4, 3]]
    w.start([4, 0])
    w.spin_until(lambda: _events(w, "refused"), what="a refused event")
    ev = _events(w, "refused")[0]
    # Refused as a state (poses came first) or as its action's target (the state came first): either names
    # limo1, where the state puts it and where its mocap has it.
    assert "limo1" in ev["detail"] and "[3, 2]" in ev["detail"] and "[0, 0]" in ev["detail"], ev
    n = len(w.twists["limo1"])
    w.spin_until(lambda: len(w.twists["limo1"]) > n + 20, what="more twists")
    assert all(map(is_zero, w.twists["limo1"][n:]))


def test_a_state_off_the_map_is_refused(probe, launch, tmp_path):
    launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 4, 3]))
    w = World(probe, [(0, 0), (4, 3)])
    w.state["positions"] = [[99, 99], [4, 3]]
    w.start([4, 0])
    w.spin_until(lambda: _events(w, "refused"), what="a refused event")
    assert "limo1 at [99, 99]" in _events(w, "refused")[0]["detail"]
    n = len(w.twists["limo1"])
    w.spin_until(lambda: len(w.twists["limo1"]) > n + 20, what="more twists")
    assert all(map(is_zero, w.twists["limo1"][n:]))


def test_the_geofence_stops_every_robot_whatever_the_plan(probe, launch, tmp_path):
    launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 4, 3]))
    w = World(probe, [(0, 0), (4, 3)])
    w.start([4, 0])
    w.spin_until(lambda: w.twists["limo1"] and w.twists["limo1"][-1].linear.x > 0.0, what="limo1 moving right")
    w.points[1] = (2.5 + 0.6, 1.75)                 # limo2 0.6 m east of the map: beyond the 0.25 m margin
    w.spin_until(lambda: _events(w, "geofence"), what="a geofence event")
    assert _events(w, "geofence")[0]["robots"] == ["limo2"]
    n = len(w.twists["limo1"])
    w.spin_until(lambda: len(w.twists["limo1"]) > n + 10, what="more twists")
    assert all(map(is_zero, w.twists["limo1"][n + 2:])) and all(map(is_zero, w.twists["limo2"][n + 2:]))


def test_poses_old_by_their_stamps_stop_the_robots(probe, launch, tmp_path):
    """Staleness is judged from the header stamp (capture time), not from when a pose arrived."""
    launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 4, 3]))
    w = World(probe, [(0, 0), (4, 3)])
    w.stamp_age = 0.0
    w.start([4, 0])
    w.spin_until(lambda: w.twists["limo1"] and w.twists["limo1"][-1].linear.x > 0.0, what="limo1 moving right")
    w.stamp_age = 2.0                               # still arriving at 50 Hz, but captured 2 s ago
    w.spin_until(lambda: _events(w, "stale"), what="a stale event")
    assert "limo1" in _events(w, "stale")[0]["detail"] or "limo2" in _events(w, "stale")[0]["detail"]
    n = len(w.twists["limo1"])
    w.spin_until(lambda: len(w.twists["limo1"]) > n + 10, what="more twists")
    assert all(map(is_zero, w.twists["limo1"][n + 2:]))


def test_a_finish_stops_the_fleet_but_another_episodes_finish_does_not(probe, launch, tmp_path):
    launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 4, 3]))
    w = World(probe, [(0, 0), (4, 3)])
    pub = probe.node.create_publisher(String, "mapf/events", RELIABLE_QOS)
    w.start([4, 0])
    w.spin_until(lambda: w.twists["limo1"] and w.twists["limo1"][-1].linear.x > 0.0, what="limo1 moving right")
    probe.wait_for_subscriber(pub, WAIT)
    metrics = {"success_rate": 1.0, "average_step": 0.1, "csr": True, "steps": 1, "executed_collisions": 0}
    pub.publish(String(data=json.dumps({"event": "episode_finish", "episode": "forged", "step": 0, "stamp": 0.0,
                                        "source": "grid_state", "metrics": metrics})))
    pub.publish(String(data=json.dumps({"event": "episode_finish", "episode": "ep-t", "step": 0, "stamp": 0.0,
                                        "source": "grid_state", "metrics": metrics, "fleet": "another"})))
    n = len(w.twists["limo1"])
    # Neither is this fleet's current episode: it still drives (a moving twist after them; the last one alone
    # could be a stale-pose stop if this busy test process fed its poses late).
    w.spin_until(lambda: any(t.linear.x > 0.0 for t in w.twists["limo1"][n + 5:]), what="still driving")
    pub.publish(String(data=json.dumps({"event": "episode_finish", "episode": "ep-t", "step": 0, "stamp": 0.0,
                                        "source": "grid_state", "metrics": metrics})))
    w.spin_until(lambda: is_zero(w.twists["limo1"][-1]), what="a stop on this episode's finish")
    w.actions = None


def test_sigterm_sends_zero_twists_and_exits_0(probe, launch, tmp_path):
    import signal

    node = launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 4, 3]))
    w = World(probe, [(0, 0), (4, 3)])
    w.start([4, 0])
    w.spin_until(lambda: w.twists["limo1"] and w.twists["limo1"][-1].linear.x > 0.0, what="limo1 moving right")
    node.proc.send_signal(signal.SIGTERM)
    w.spin_until(lambda: node.proc.poll() is not None, WAIT, "the dispatcher to exit")
    w.spin_until(lambda: True, 0.1)
    assert node.proc.returncode == 0, node.output()
    assert is_zero(w.twists["limo1"][-1]) and "zero twists sent" in node.output()


def test_max_speed_and_stale_timeout_change_while_running(probe, launch, tmp_path):
    """Live parameters through the SetParameters service: a lower max_speed caps the very next commands of a
    robot being driven; a bad value or a read-only parameter is refused with a reason and changes nothing."""
    node = launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 4, 3]))
    w = World(probe, [(0, 0), (4, 3)])
    w.start([4, 0])
    # The pose stays put 0.5 m from the target: k_p 2 saturates, the command ramps up to max_speed 0.3.
    w.spin_until(lambda: w.twists["limo1"] and w.twists["limo1"][-1].linear.x > 0.29, what="limo1 at 0.3 m/s")
    [result] = probe.set_parameters("/dispatcher", max_speed=0.1)
    assert result.successful, result.reason
    # The command comes down to the new limit at max_accel (no jump), then never goes above it.
    n = len(w.twists["limo1"])
    w.spin_until(lambda: any(0.09 < t.linear.x <= 0.1 + 1e-9 for t in w.twists["limo1"][n:]), what="0.1 m/s")
    first = next(i for i in range(n, len(w.twists["limo1"])) if w.twists["limo1"][i].linear.x <= 0.1 + 1e-9)
    w.spin_until(lambda: len(w.twists["limo1"]) > first + 30, what="more twists at the new limit")
    after = [t.linear.x for t in w.twists["limo1"][first:]]
    assert max(after) <= 0.1 + 1e-9, after
    assert "/dispatcher: parameter max_speed: 0.3 -> 0.1" in node.output()

    for bad in ({"max_speed": 0.0}, {"k_p": -1.0}, {"stale_timeout_s": "long"}):
        [result] = probe.set_parameters("/dispatcher", **bad)
        assert not result.successful and result.reason, bad
    for fixed in ({"control_rate_hz": 10.0}, {"watch_nodes": ["/x"]}, {"fleet_id": "other"}):
        [result] = probe.set_parameters("/dispatcher", **fixed)
        assert not result.successful and "read-only" in result.reason, (fixed, result.reason)

    # stale_timeout_s 0.5 -> 30: poses 2 s old by their stamps no longer stop the robots.
    [result] = probe.set_parameters("/dispatcher", stale_timeout_s=30.0)
    assert result.successful, result.reason
    stale = len(_events(w, "stale"))     # (a busy machine may have stopped it before: not counted)
    w.stamp_age = 2.0
    n = len(w.twists["limo1"])
    w.spin_until(lambda: len(w.twists["limo1"]) > n + 30, what="more twists on 2 s old poses")
    assert w.twists["limo1"][-1].linear.x > 0.09 and len(_events(w, "stale")) == stale
    assert node.proc.poll() is None


def test_a_next_step_state_not_where_the_step_takes_the_robots_is_refused_and_the_step_goes_on(
        probe, launch, tmp_path):
    """A copy of the live state with the step bumped, sent while limo1 moves (issue 25): grid_state declares step
    k + 1 only where step k's moves take the robots, so the dispatcher refuses it, names both cells, and keeps
    driving step 0; the true state of step 1 (limo1 on its target) is taken and ends the step."""
    launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 4, 3], stale_timeout="5.0"))
    w = World(probe, [(0, 0), (4, 3)])
    w.start([4, 0])
    w.spin_until(lambda: w.twists["limo1"] and w.twists["limo1"][-1].linear.x > 0.0, what="limo1 moving right")
    w.pub_state.publish(String(data=json.dumps({**w.state, "step": 1})))   # still [0, 0]: forged
    w.spin_until(lambda: any("is not where step 0 takes the robots" in e.get("detail", "") for e in w.events),
                 what="the refusal")
    [ev] = [e for e in w.events if "is not where step 0 takes the robots" in e.get("detail", "")]
    assert ev["event"] == "refused" and "limo1: [0, 0], not [1, 0]" in ev["detail"], ev
    n = len(w.twists["limo1"])
    w.spin_until(lambda: len(w.twists["limo1"]) > n + 10, what="more twists")
    assert all(t.linear.x > 0.0 for t in w.twists["limo1"][n:]), "step 0 stopped by the forged state"
    w.actions = None
    w.points[0] = centre((1, 0))
    w.pub_state.publish(String(data=json.dumps({**w.state, "step": 1, "positions": [[1, 0], [4, 3]]})))
    n = len(w.twists["limo1"])
    w.spin_until(lambda: len(w.twists["limo1"]) > n + 10 and all(map(is_zero, w.twists["limo1"][-5:])),
                 what="zero twists on the true step 1")
    assert sum("is not where step 0" in e.get("detail", "") for e in w.events) == 1
