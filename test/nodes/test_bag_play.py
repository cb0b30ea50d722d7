"""bag_play as an installed process: order, recorded spacing scaled by rate, /clock, startup errors."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from llm_nar_ros.bags.reader import TYPESTORE
from llm_nar_ros.bags.writer import BagWriter

STRING, POSE = "std_msgs/msg/String", "geometry_msgs/msg/PoseStamped"
T0 = 1_700_000_000_000_000_000
GAP = 0.1  # recorded seconds between two events
ROOM = Path(__file__).resolve().parents[2] / "params" / "room-5x4_agents-4.yaml"
WAIT = 60.0  # s: deadline of every wait, reached only when something is broken, not on a busy machine


def raw_string(text: str) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(TYPESTORE.types[STRING](data=text), STRING))


def raw_pose(x: float) -> bytes:
    t = TYPESTORE.types
    msg = t[POSE](header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
                                                   frame_id="map"),
                  pose=t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.0),
                                                   orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0,
                                                                                                z=0.0, w=1.0)))
    return bytes(TYPESTORE.serialize_cdr(msg, POSE))


def write_bag(path, n: int = 6, poses: bool = False):
    with BagWriter(path) as bag:
        bag.add_topic("/mapf/events", STRING)
        if poses:
            bag.add_topic("/mocap/limo1/pose", POSE)
        for i in range(n):
            stamp = T0 + int(i * GAP * 1e9)
            bag.write("/mapf/events", stamp, raw_string(f"event {i}"))
            if poses:
                bag.write("/mocap/limo1/pose", stamp + 10_000_000, raw_pose(0.1 * i))
    return path


def collect_timed(probe, msg_type, topic, qos=100):
    box: list = []
    probe.node.create_subscription(msg_type, topic, lambda m: box.append((time.monotonic(), m)), qos)
    return box


@pytest.mark.parametrize("rate", [0.5, 2.0])
def test_plays_in_order_with_recorded_spacing(launch, probe, tmp_path, rate):
    from std_msgs.msg import String

    bag = write_bag(tmp_path / "b")
    got = collect_timed(probe, String, "mapf/events")
    play = launch("bag_play", "-p", f"bag:={bag}", "-p", f"rate:={rate}", "-p", "wait_for_subscribers:=1")
    probe.spin_until(lambda: len(got) == 6, WAIT, "6 events")
    assert [m.data for _, m in got] == [f"event {i}" for i in range(6)]
    expected = GAP / rate
    assert play.proc.wait(timeout=WAIT) == 0, play.output()  # ends by itself
    # The pacing is judged on the player's own publish times: the receive times in this test process
    # bunch up whenever the process is starved for a moment on a loaded machine (seen in CI).
    m = re.search(r"played 6 messages, first to last in ([0-9.]+) s", play.output())
    assert m, play.output()
    span = float(m.group(1))
    # Never early: each message waits for its due time. A lower bound only (how late the player runs depends
    # on the machine's load, so no upper bound); 50 ms of slack because the span starts at the first publish,
    # which is itself due at once and can come a little late. Rate 0.5 (a span of 1 s) would fail here if
    # the rate were ignored or inverted, rate 2.0 if it were applied twice.
    assert span >= 5 * expected - 0.05, span


def test_topic_filter_and_clock(launch, probe, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    bag = write_bag(tmp_path / "b", poses=True)
    events = collect_timed(probe, String, "mapf/events")
    poses = probe.collect(PoseStamped, "mocap/limo1/pose")
    clock = probe.collect(Clock, "/clock")
    play = launch("bag_play", "-p", f"bag:={bag}", "-p", "topics:=[mapf/events]", "-p", "publish_clock:=true",
                  "-p", "use_sim_time:=true", "-p", "rate:=4.0", "-p", "wait_for_subscribers:=1")
    probe.spin_until(lambda: len(events) == 6, WAIT, "6 events")
    assert play.proc.wait(timeout=WAIT) == 0, play.output()
    probe.spin_until(lambda: clock and clock[-1].clock.sec * 10**9 + clock[-1].clock.nanosec == T0 + 5 * 10**8,
                     WAIT, "the clock at the last event")
    stamps = [c.clock.sec * 10**9 + c.clock.nanosec for c in clock]
    assert stamps == sorted(stamps) and T0 <= stamps[0] and len(stamps) > 6  # also between the messages
    assert poses == []  # not selected
    assert "use_sim_time forced to false" in play.output()


def test_loop_plays_again(launch, probe, tmp_path):
    from std_msgs.msg import String

    bag = write_bag(tmp_path / "b", n=3)
    got = probe.collect(String, "mapf/events", 100)
    launch("bag_play", "-p", f"bag:={bag}", "-p", "loop:=true", "-p", "rate:=10.0", "-p", "wait_for_subscribers:=1")
    probe.spin_until(lambda: len(got) >= 7, WAIT, "a second and third pass")
    assert [m.data for m in got[:7]] == ["event 0", "event 1", "event 2"] * 2 + ["event 0"]


def test_start_offset_skips(launch, probe, tmp_path):
    from std_msgs.msg import String

    bag = write_bag(tmp_path / "b")
    got = probe.collect(String, "mapf/events", 100)
    play = launch("bag_play", "-p", f"bag:={bag}", "-p", "start_offset:=0.25", "-p", "wait_for_subscribers:=1")
    assert play.proc.wait(timeout=WAIT) == 0, play.output()
    probe.spin_until(lambda: len(got) == 3, WAIT, "the last 3 events")
    assert [m.data for m in got] == ["event 3", "event 4", "event 5"]


def test_unknown_topic_missing_and_corrupt_bag_exit_2(launch, tmp_path):
    bag = write_bag(tmp_path / "b")
    play = launch("bag_play", "-p", f"bag:={bag}", "-p", "topics:=[mapf/nope]", name="unknown")
    assert play.proc.wait(timeout=WAIT) == 2
    assert str(bag) in play.output() and "'mapf/nope'" in play.output(), play.output()
    play = launch("bag_play", "-p", f"bag:={tmp_path / 'missing'}", name="missing")
    assert play.proc.wait(timeout=WAIT) == 2
    assert str(tmp_path / "missing") in play.output() and "no such bag" in play.output(), play.output()
    (mcap,) = bag.glob("*.mcap")
    mcap.write_bytes(mcap.read_bytes()[:200])
    play = launch("bag_play", "-p", f"bag:={bag}", name="corrupt")
    assert play.proc.wait(timeout=WAIT) == 2
    assert str(bag) in play.output(), play.output()


def test_shared_keys_of_a_fleet_params_file_are_ignored_a_typo_in_its_own_section_exits_2(launch, probe, tmp_path):
    """`--params-file params/room-5x4_agents-4.yaml`: bag_play declares none of the map keys under `/**` and,
    as in ROS, ignores them: it plays. A key of its own section that it does not declare is a typo: exit 2
    naming the key, the section and the file, also with the node in a namespace."""
    from std_msgs.msg import String

    bag = write_bag(tmp_path / "b")
    got = collect_timed(probe, String, "mapf/events")
    play = launch("bag_play", "-p", f"bag:={bag}", "-p", "wait_for_subscribers:=1", params=ROOM)
    probe.spin_until(lambda: len(got) == 6, WAIT, "6 events")
    assert play.proc.wait(timeout=WAIT) == 0, play.output()
    assert "error" not in play.output(), play.output()

    typo = tmp_path / "typo.yaml"
    typo.write_text(ROOM.read_text() + "/**/bag_play:\n  ros__parameters:\n    rat: 2.0\n")
    for ns, who in (([], "'bag_play'"), (["-r", "__ns:=/fleetA"], "'bag_play' (/fleetA/bag_play)")):
        play = launch("bag_play", "-p", f"bag:={bag}", *ns, params=typo, name=f"typo{len(ns)}")
        assert play.proc.wait(timeout=WAIT) == 2, play.output()
        out = play.output()
        assert (f"{typo}: parameter 'rat' in section '/**/bag_play' is not a parameter of node {who}" in out
                and "Traceback" not in out), out
