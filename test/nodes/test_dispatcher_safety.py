"""The dispatcher's holds that no other test reaches, on the real node over DDS.

- A second graph on the domain: a real ``mocap`` process of another fleet id, the same node name as the
  watched ``/mocap`` of ours. The fault suite's second bring-up is refused before its nodes start, so only
  this test sees the dispatcher's own hold (``HeartbeatWatch.rival_graphs``) and its release.
- A robot that leaves the move it was given (pushed two cells on): the step is dropped and every robot holds
  (the drive-time check of ``_check_poses``); the same joint action again is refused by the guard
  (core/dispatch_guard.py) for the robot that is not where the move started.
- An oversized message that is not JSON: dropped for its size, unparsed, counted in the heartbeat.

The probe plays grid_state (the latched state), the planner (the joint action) and, where named so, mocap:
the World of test_dispatcher.py publishes the robots' poses (a test double at the mocap boundary).
"""

from __future__ import annotations

import json
import signal

from std_msgs.msg import String

from llm_nar_ros.core.messages import max_bytes
from llm_nar_ros.nodes.common import RELIABLE_QOS
from test_dispatcher import World, centre, is_zero, write_params


def _dispatcher_events(w: World, name: str) -> list[dict]:
    return [e for e in w.events if e["event"] == name and e["source"] == "dispatcher"]


def _rival_stalls(w: World) -> list[dict]:
    return [e for e in _dispatcher_events(w, "stall") if "another graph" in e["detail"]]


def _moving(w: World, robot: str) -> bool:
    twists = w.twists[robot]
    return bool(twists) and twists[-1].linear.x != 0.0


def _held_for(w: World, robots: tuple[str, ...], count: int = 10) -> None:
    """Wait until every robot's newest command is zero, then for ``count`` more commands each, and require all
    of them zero. (Judged on the commands themselves, not on when the event came: commands published before
    the hold may reach this process after its event on a busy machine.)"""
    w.spin_until(lambda: all(w.twists[r] and is_zero(w.twists[r][-1]) for r in robots), what=f"{robots} stopped")
    marks = {r: len(w.twists[r]) for r in robots}
    w.spin_until(lambda: all(len(w.twists[r]) >= marks[r] + count for r in robots),
                 what=f"{count} more commands of {robots}")
    for r in robots:
        moving = [t.linear.x for t in w.twists[r][marks[r]:] if not is_zero(t)]
        assert not moving, (r, moving)


def test_a_second_graph_running_a_node_of_ours_holds_every_robot_until_it_is_gone(probe, launch, tmp_path):
    """A real mocap of fleet 'rival' beside ours: the dispatcher stops every robot with a ``stall`` event naming
    the fleet and the node, and drives again once the rival's heartbeats have been gone for node_lease_s.
    (A lease of 3 s: a busy machine must not make our own mocap look lost.)"""
    params = write_params(tmp_path / "p.yaml", [0, 0, 4, 3], stale_timeout="5.0")
    dispatcher = launch("dispatcher", "-p", "watch_nodes:=[/mocap]", "-p", "node_lease_s:=3.0", params=params)
    launch("mocap", params=params, name="mocap-ours")
    w = World(probe, [(0, 0), (4, 3)])
    w.start([4, 0])
    # Driving at all means our /mocap was heard (the dispatcher holds while a watched node is missing).
    w.spin_until(lambda: _moving(w, "limo1"), what="limo1 moving right")

    rival = launch("mocap", "-p", "fleet_id:=rival", params=params, name="mocap-rival")
    w.spin_until(lambda: _rival_stalls(w), what="the dispatcher's stall event")
    [stall] = _rival_stalls(w)
    assert "another graph (fleet 'rival') runs /mocap on this ROS domain" in stall["detail"], stall
    assert stall["detail"].endswith("every robot stopped"), stall
    _held_for(w, ("limo1", "limo2"))
    w.spin_until(lambda: "every robot stopped: another graph (fleet 'rival') runs /mocap" in dispatcher.output(),
                 what="the dispatcher's log line")
    assert rival.proc.poll() is None       # still beating all along: the hold was the rival's, not its end

    rival.proc.send_signal(signal.SIGINT)
    w.spin_until(lambda: rival.proc.poll() is not None, what="the rival to exit")
    w.spin_until(lambda: _moving(w, "limo1"), what="limo1 driven again after the rival left")
    w.spin_until(lambda: "released: rival:/mocap" in dispatcher.output(), what="the release in the log")
    assert len(_rival_stalls(w)) == 1 and not _dispatcher_events(w, "refused")


def test_a_robot_that_leaves_its_move_is_held_and_the_refusal_says_so(probe, launch, tmp_path):
    """limo1 is driven right from (0, 0) to (1, 0), limo2 left from (4, 3) to (3, 3); then limo1's poses put it
    on (3, 0), two cells from its target (pushed, or a restarted simulator put it there). The step is dropped:
    every robot holds, and the refusal names limo1, its cell and its target. The same joint action sent again
    is refused for limo1 by the guard (its move starts where its mocap does not have it); limo2 may go on."""
    launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 4, 3], stale_timeout="5.0"))
    w = World(probe, [(0, 0), (4, 3)])
    w.start([4, 3])
    w.spin_until(lambda: _moving(w, "limo1") and _moving(w, "limo2"), what="both robots moving")
    w.actions = None                     # no copies of the joint action: only the drive-time check may stop them
    w.points[0] = centre((3, 0))
    w.spin_until(lambda: _dispatcher_events(w, "refused"), what="a refused event")
    [refused] = _dispatcher_events(w, "refused")
    assert refused["robots"] == ["limo1"] and refused["step"] == 0, refused
    assert refused["detail"].startswith("limo1 is on [3, 0], 2 cells from its target [1, 0]"), refused
    assert refused["detail"].endswith("the step is dropped, every robot holds"), refused
    _held_for(w, ("limo1", "limo2"))

    # The planner's joint action again (a latched copy, a planner repeating itself): limo1 is refused by the
    # guard and holds on its mocap cell; limo2's move still starts where it is.
    w.actions = [4, 3]
    w.spin_until(lambda: len(_dispatcher_events(w, "refused")) >= 2, what="the guard's refusal")
    guard = _dispatcher_events(w, "refused")[1]
    assert guard["robots"] == ["limo1"], guard
    assert ("limo1: target [1, 0] is 2 cells from [3, 0], where its mocap has it (the state says [0, 0])"
            in guard["detail"]), guard
    w.spin_until(lambda: _moving(w, "limo2"), what="limo2 driven again")
    _held_for(w, ("limo1",))


def test_an_oversized_message_that_is_not_json_is_dropped_for_its_size(probe, launch, tmp_path):
    """Parsed first, it would be dropped as "not JSON": the drop names the size and says it was not parsed, the
    dispatcher's heartbeats count it, and the step being driven goes on."""
    launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 4, 3], stale_timeout="5.0"))
    beats = probe.collect(String, "mapf/heartbeat", RELIABLE_QOS)
    w = World(probe, [(0, 0), (4, 3)])
    w.start([4, 0])
    w.spin_until(lambda: _moving(w, "limo1"), what="limo1 moving right")
    limit = max_bytes("joint_action", 2)
    w.pub_action.publish(String(data="{" * (limit + 1)))
    w.spin_until(lambda: _dispatcher_events(w, "dropped_message"), what="a dropped_message event")
    [drop] = _dispatcher_events(w, "dropped_message")
    assert drop["detail"] == (f"mapf/joint_action: joint_action message: {limit + 1} bytes, over the limit of "
                              f"{limit} bytes (not parsed) (1 dropped so far)"), drop
    w.spin_until(lambda: any(json.loads(b.data)["node"] == "/dispatcher" and json.loads(b.data)["dropped"] >= 1
                             for b in beats), what="a heartbeat of the dispatcher counting the drop")
    n = len(w.twists["limo1"])
    w.spin_until(lambda: any(t.linear.x > 0.0 for t in w.twists["limo1"][n:]), what="limo1 still driven")


def test_a_deeply_nested_message_within_the_size_bound_is_dropped_not_a_crash(probe, launch, tmp_path):
    """1,100 opening brackets are 1.1 kB, inside every bound, and Python's JSON parser answers them with a
    RecursionError (not a JSONDecodeError): dropped and counted like any message that is not JSON, and the
    dispatcher goes on driving."""
    node = launch("dispatcher", params=write_params(tmp_path / "p.yaml", [0, 0, 4, 3], stale_timeout="5.0"))
    w = World(probe, [(0, 0), (4, 3)])
    w.start([4, 0])
    w.spin_until(lambda: _moving(w, "limo1"), what="limo1 moving right")
    text = "[" * 1100
    assert len(text) <= max_bytes("joint_action", 2)
    w.pub_action.publish(String(data=text))
    w.spin_until(lambda: _dispatcher_events(w, "dropped_message") or node.proc.poll() is not None,
                 what="a dropped_message event")
    assert node.proc.poll() is None, node.output()
    [drop] = _dispatcher_events(w, "dropped_message")
    assert drop["detail"].startswith("mapf/joint_action: joint_action message: not JSON (nested deeper than"), drop
    n = len(w.twists["limo1"])
    w.spin_until(lambda: any(t.linear.x > 0.0 for t in w.twists["limo1"][n:]), what="limo1 still driven")
