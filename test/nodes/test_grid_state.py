"""grid_state over real DDS: poses and joint actions fed by the probe, states and events checked."""

from __future__ import annotations

import json
import time

from geometry_msgs.msg import PoseStamped
from std_msgs.msg import String

from llm_nar_ros.core.messages import validate
from llm_nar_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS

CELL = 0.5
WAIT = 60.0  # s: deadline of every wait, reached only when something is broken, not on a busy machine


def write_params(path, starts, goals, extra=""):
    path.write_text(f"""/**:
  ros__parameters:
    map_rows: [".....", ".....", ".....", "....."]
    cell_size: {CELL}
    map_origin: [0.0, 0.0]
    robots: [limo1, limo2]
    starts: {list(starts)}
    goals: {list(goals)}
    t_max: 0
grid_state:
  ros__parameters:
    settle_time: 0.2
    step_timeout_s: 20.0
{extra}""")
    return path


def centre(cell):
    return ((cell[0] + 0.5) * CELL, (cell[1] + 0.5) * CELL)


class Feeder:
    """Publishes every robot's pose at ~50 Hz while the probe spins, like a mocap bridge."""

    def __init__(self, probe, robots=("limo1", "limo2")):
        self.probe = probe
        self.pubs = [probe.node.create_publisher(PoseStamped, f"mocap/{r}/pose", SENSOR_QOS) for r in robots]
        self.points = [None] * len(robots)
        self.last = 0.0

    def set(self, *points):
        self.points = list(points)

    def publish(self):
        for pub, pt in zip(self.pubs, self.points):
            if pt is None:
                continue
            msg = PoseStamped()
            msg.header.frame_id = "map"
            msg.pose.position.x, msg.pose.position.y = float(pt[0]), float(pt[1])
            msg.pose.orientation.w = 1.0
            pub.publish(msg)

    def spin_until(self, predicate, timeout=WAIT, what="condition"):
        def step():
            if time.monotonic() - self.last >= 0.02:
                self.last = time.monotonic()
                self.publish()
            return predicate()
        self.probe.spin_until(step, timeout, what)


def listen(probe):
    states, events = [], []
    probe.node.create_subscription(String, "mapf/state", lambda m: states.append(json.loads(m.data)), LATCHED_QOS)
    probe.node.create_subscription(String, "mapf/events", lambda m: events.append(json.loads(m.data)), RELIABLE_QOS)
    return states, events


def with_event(events, name):
    return [e for e in events if e["event"] == name]


def start_episode(probe, launch, params, starts):
    node = launch("grid_state", params=params)
    states, events = listen(probe)
    feeder = Feeder(probe)
    action_pub = probe.node.create_publisher(String, "mapf/joint_action", LATCHED_QOS)
    probe.wait_for_subscriber(action_pub, timeout=WAIT)
    feeder.set(*(centre(c) for c in starts))
    feeder.spin_until(lambda: states and with_event(events, "episode_start"), WAIT, "state 0 and episode_start")
    s0 = validate("state", states[-1])
    assert s0["step"] == 0 and s0["positions"] == [list(c) for c in starts] and not s0["done"]
    return node, states, events, feeder, action_pub


def action(state, actions):
    return String(data=json.dumps({"episode": state["episode"], "step": state["step"], "actions": actions,
                                   "planner": "test"}))


def test_state_0_state_1_and_episode_finish(probe, launch, tmp_path):
    params = write_params(tmp_path / "p.yaml", [0, 0, 4, 3], [1, 0, 4, 2])
    node, states, events, feeder, action_pub = start_episode(probe, launch, params, [(0, 0), (4, 3)])
    action_pub.publish(action(states[-1], [4, 2]))
    feeder.set(centre((1, 0)), centre((4, 2)))
    feeder.spin_until(lambda: with_event(events, "episode_finish"), WAIT, "episode_finish")
    s1 = validate("state", states[-1])
    assert s1["step"] == 1 and s1["positions"] == [[1, 0], [4, 2]] and s1["done"]
    fin = validate("events", with_event(events, "episode_finish")[0])
    assert fin["metrics"] == {"success_rate": 1.0, "average_step": 2 / 30, "csr": True, "soc": 2,
                              "makespan": 1, "steps": 1, "t_max": 15, "executed_collisions": 0,
                              "reason": "all_at_goal", "ok": True}
    assert node.proc.poll() is None


def test_two_poses_in_one_cell_is_an_executed_collision(probe, launch, tmp_path):
    params = write_params(tmp_path / "p.yaml", [0, 0, 1, 0], [4, 3, 0, 3])
    node, states, events, feeder, action_pub = start_episode(probe, launch, params, [(0, 0), (1, 0)])
    action_pub.publish(action(states[-1], [4, 0]))
    feeder.set(centre((1, 0)), centre((1, 0)))
    feeder.spin_until(lambda: with_event(events, "collision"), WAIT, "a collision event")
    ev = validate("events", with_event(events, "collision")[0])
    assert ev["source"] == "grid_state" and "one cell [1, 0]" in ev["detail"]


def test_malformed_messages_are_dropped_and_the_node_answers_the_next(probe, launch, tmp_path):
    params = write_params(tmp_path / "p.yaml", [0, 0, 4, 3], [4, 3, 0, 0])
    node, states, events, feeder, action_pub = start_episode(probe, launch, params, [(0, 0), (4, 3)])
    s0 = states[-1]
    action_pub.publish(String(data="{not json"))
    action_pub.publish(String(data=json.dumps({"episode": s0["episode"], "step": 0, "actions": [9, 0],
                                               "planner": "test"})))
    feeder.set((float("nan"), 0.25), centre((4, 3)))
    feeder.spin_until(lambda: False or "not finite" in node.output(), WAIT, "the NaN pose to be logged")
    feeder.set(centre((0, 0)), centre((4, 3)))
    action_pub.publish(action(s0, [0, 0]))  # all stay: state 1 at once
    feeder.spin_until(lambda: states and states[-1]["step"] == 1, WAIT, "state 1")
    assert states[-1]["positions"] == [[0, 0], [4, 3]]
    assert node.proc.poll() is None
    assert "dropped mapf/joint_action" in node.output()


def test_bad_parameter_exits_2(launch, tmp_path):
    params = write_params(tmp_path / "bad.yaml", [0, 0, 4, 3], [4, 3, 0, 0], extra="    settle_dist: -1.0\n")
    node = launch("grid_state", params=params)
    assert node.proc.wait(timeout=WAIT) == 2
    out = node.output()
    assert "settle_dist" in out and "bad.yaml" in out


def test_action_timeout_changes_while_running(probe, launch, tmp_path):
    """action_timeout_s 3600 never fires by itself; set to 0.5 s through the SetParameters service while the
    episode waits for its first joint action, it ends the episode (action_timeout) naming the new value. Bad
    values and read-only parameters are refused with a reason."""
    params = write_params(tmp_path / "p.yaml", [0, 0, 4, 3], [4, 3, 0, 0], extra="    action_timeout_s: 3600.0\n")
    node, states, events, feeder, action_pub = start_episode(probe, launch, params, [(0, 0), (4, 3)])
    for bad in ({"action_timeout_s": -1.0}, {"action_timeout_s": 0}, {"stop_on_collision": "yes"}):
        [result] = probe.set_parameters("/grid_state", **bad)
        assert not result.successful and result.reason, bad
    for fixed in ({"check_rate_hz": 5.0}, {"journal": "/tmp/j.json"}, {"goals": [0, 0, 1, 1]}):
        [result] = probe.set_parameters("/grid_state", **fixed)
        assert not result.successful and "read-only" in result.reason, (fixed, result.reason)
    assert not with_event(events, "episode_finish")
    [result] = probe.set_parameters("/grid_state", action_timeout_s=0.5)
    assert result.successful, result.reason
    feeder.spin_until(lambda: with_event(events, "episode_finish"), WAIT, "the episode to fail")
    assert with_event(events, "episode_finish")[0]["metrics"]["reason"] == "action_timeout"
    assert any("action_timeout_s 0.5" in e.get("detail", "") for e in events), events
    assert "/grid_state: parameter action_timeout_s: 3600.0 -> 0.5" in node.output()


def test_a_state_it_did_not_send_raises_forged_state_naming_the_publisher_and_the_truth_goes_out_again(
        probe, launch, tmp_path):
    """A latched mapf/state of the next step with limo1 off the map, from another node: grid_state knows what
    it sent, so it raises forged_state naming that node, and the true state of step 0 goes out again; its own
    states (sent and heard back) and another fleet's raise nothing."""
    params = write_params(tmp_path / "p.yaml", [0, 0, 4, 3], [4, 3, 0, 0])
    node, states, events, feeder, action_pub = start_episode(probe, launch, params, [(0, 0), (4, 3)])
    true = dict(states[-1])
    feeder.spin_until(lambda: len(with_event(events, "episode_start")) == 1 and len(states) >= 1, WAIT, "settled")
    assert not with_event(events, "forged_state")
    forger = probe.node.create_publisher(String, "mapf/state", LATCHED_QOS)
    probe.wait_for_subscriber(forger, timeout=WAIT)
    forger.publish(String(data=json.dumps({**true, "fleet": "another-fleet"})))   # not ours: not forged
    feeder.spin_until(lambda: "ignoring mapf/state of fleet 'another-fleet'" in node.output(), WAIT,
                      "grid_state to ignore another fleet's state")
    forged = {**true, "step": true["step"] + 1, "positions": [[99, 99], true["positions"][1]]}
    sent = len(states)
    forger.publish(String(data=json.dumps(forged)))
    feeder.spin_until(lambda: with_event(events, "forged_state"), WAIT, "forged_state")
    [ev] = with_event(events, "forged_state")
    ev = validate("events", ev)
    assert ev["source"] == "grid_state" and ev["step"] == true["step"] and ev["value"] == 1.0
    assert ev["publishers"] == [f"/{probe.node.get_name()}"] and f"/{probe.node.get_name()}" in ev["detail"]
    assert "step 1" in ev["detail"] and "the true state re-published" in ev["detail"]
    # What the probe hears after the forgery (latched depth 1: maybe not its own forged state) ends with
    # grid_state's true state, sent again.
    ours = lambda: [s for s in states[sent:] if s.get("fleet") != "another-fleet"]  # noqa: E731
    feeder.spin_until(lambda: ours() and ours()[-1] == true, WAIT, "the true state again")
    assert all(s == true or s == forged for s in ours()), ours()
    assert len(with_event(events, "forged_state")) == 1 and node.proc.poll() is None
