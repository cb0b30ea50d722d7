"""bag_record as an installed process: what the probe publishes lands in the bag, readable two ways."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from llm_nar_ros.bags.reader import BagReader

ROOT = Path(__file__).resolve().parents[2]
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"
WAIT = 60.0  # s: deadline of every wait, reached only when something is broken, not on a busy machine


def stop(node, timeout: float = WAIT) -> int:
    node.proc.send_signal(signal.SIGINT)
    return node.proc.wait(timeout=timeout)


def wait_recorder(probe, rec, pub, make_msg) -> int:
    """Publish warm-up messages until the recorder logs the topic's first message; return how many.

    A matched subscription count alone is not enough: the recorder's reader can match our writer a moment
    later and miss what came before."""
    probe.wait_for_subscriber(pub, WAIT)
    sent = 0
    deadline = time.monotonic() + WAIT
    while f"first message on {pub.topic_name}" not in rec.output():
        assert time.monotonic() < deadline, rec.output()
        pub.publish(make_msg())
        sent += 1
        probe.executor.spin_once(timeout_sec=0.05)  # paces the warm-ups; returns early on any work
    return sent


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_records_events_and_poses(launch, probe, tmp_path, storage):
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import String
    from llm_nar_ros.nodes.common import RELIABLE_QOS, SENSOR_QOS

    out = tmp_path / "rec"
    rec = launch("bag_record", "-p", f"output:={out}", "-p", f"storage:={storage}", params=ROOM)
    events = probe.node.create_publisher(String, "mapf/events", RELIABLE_QOS)
    poses = probe.node.create_publisher(PoseStamped, "mocap/limo1/pose", SENSOR_QOS)
    warm = wait_recorder(probe, rec, events, lambda: String(data="warm-up"))
    wait_recorder(probe, rec, poses, PoseStamped)
    for i in range(30):
        events.publish(String(data=f"event {i}"))
        msg = PoseStamped()
        msg.header.frame_id = "map"
        msg.pose.position.x = 0.01 * i
        poses.publish(msg)
        time.sleep(0.01)  # best effort: paced like a mocap stream, not a burst
    assert events.wait_for_all_acked()
    assert stop(rec) == 0, rec.output()
    assert "closed" in rec.output(), rec.output()
    with BagReader(out) as bag:
        assert bag.topics["/mapf/events"].msgtype == "std_msgs/msg/String"
        assert bag.topics["/mapf/events"].count <= 30 + warm  # the first warm-ups may be missed
        assert bag.topics["/mocap/limo1/pose"].msgtype == "geometry_msgs/msg/PoseStamped"
        # Best effort: the reader may match a moment after our writer did, so the first few can be missed.
        xs = [bag.deserialize(r, "geometry_msgs/msg/PoseStamped").pose.position.x
              for *_, r in bag.messages(["mocap/limo1/pose"])]
        xs = [x for x in xs if x > 0]  # the warm-ups are at x = 0, like event 0
        assert 25 <= len(xs) <= 29 and xs == sorted(xs) and xs[-1] == pytest.approx(0.29), xs
        texts = [bag.deserialize(r, "std_msgs/msg/String").data for *_, r in bag.messages(["mapf/events"])]
        assert texts[-30:] == [f"event {i}" for i in range(30)] and set(texts[:-30]) <= {"warm-up"}
        assert bag.topics["/mapf/events"].count == len(texts)
        fleet = json.loads(bag.custom_data["llm_nar_ros/fleet"])
        assert fleet["robots"] == ["limo1", "limo2", "limo3", "limo4"] and fleet["cell_size"] == 0.6
        stamps = [s for _, _, s, _ in bag.messages()]
        assert stamps == sorted(stamps) and stamps[0] > 1e18  # receive time on the (system) node clock
    if storage == "mcap":
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        (path,) = out.glob("*.mcap")
        with path.open("rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            got = [(ch.topic, sc.name, d) for sc, ch, _, d in reader.iter_decoded_messages(topics=["/mapf/events"])]
        assert [d.data for *_, d in got] == texts
        assert {s for _, s, _ in got} == {"std_msgs/msg/String"}


def test_existing_output_and_missing_topics_exit_2(launch, tmp_path):
    (tmp_path / "exists").mkdir()
    rec = launch("bag_record", "-p", f"output:={tmp_path / 'exists'}", params=ROOM, name="exists")
    assert rec.proc.wait(timeout=WAIT) == 2
    assert str(tmp_path / "exists") in rec.output()
    rec = launch("bag_record", "-p", f"output:={tmp_path / 'b'}", name="nofleet")
    assert rec.proc.wait(timeout=WAIT) == 2
    assert "map_rows" in rec.output() or "topics" in rec.output(), rec.output()
    rec = launch("bag_record", "-p", f"output:={tmp_path / 'c'}", "-p", "topics:=[foo/bar]", name="unknown")
    assert rec.proc.wait(timeout=WAIT) == 2
    assert "'foo/bar'" in rec.output(), rec.output()


def test_sigterm_closes_the_bag(launch, probe, tmp_path):
    from std_msgs.msg import String
    from llm_nar_ros.nodes.common import RELIABLE_QOS

    out = tmp_path / "rec"
    rec = launch("bag_record", "-p", f"output:={out}", "-p", "topics:=[mapf/events]")
    events = probe.node.create_publisher(String, "mapf/events", RELIABLE_QOS)
    wait_recorder(probe, rec, events, lambda: String(data="warm-up"))
    for i in range(5):
        events.publish(String(data=f"e{i}"))
    assert events.wait_for_all_acked()
    rec.proc.send_signal(signal.SIGTERM)
    assert rec.proc.wait(timeout=WAIT) == 0, rec.output()
    with BagReader(out) as bag:
        assert bag.custom_data == {"llm_nar_ros/ros_distro": "jazzy"}  # no fleet config given
        # Acked by the recorder's reader means queued there: the stop drains it into the bag.
        texts = [bag.deserialize(r, "std_msgs/msg/String").data for *_, r in bag.messages()]
        assert texts[-5:] == [f"e{i}" for i in range(5)] and set(texts[:-5]) == {"warm-up"}


@pytest.mark.slow
def test_burst_of_10000_is_recorded_without_loss(ros_env, tmp_path):
    # The publisher keeps the whole burst (--depth 10000): with a shallower history it drops what the
    # recorder has not acknowledged yet, so the count would measure how fast the recorder runs on this
    # machine (2743 of 10000 lost under load), not whether it loses what it received.
    proc = subprocess.run([sys.executable, str(ROOT / "bench" / "bag_burst.py"), "--count", "10000",
                           "--rate", "2000", "--depth", "10000", "--out", str(tmp_path / "burst")], env=ros_env,
                          capture_output=True, text=True, timeout=300)  # a hang guard only
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "sent 10000, recorded 10000, lost 0" in proc.stdout


def test_sim_time_messages_before_the_first_clock_get_its_time(launch, probe, tmp_path):
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String
    from llm_nar_ros.nodes.common import RELIABLE_QOS

    out = tmp_path / "rec"
    rec = launch("bag_record", "-p", f"output:={out}", "-p", "topics:=[mapf/events, /clock]",
                 "-p", "use_sim_time:=true")
    events = probe.node.create_publisher(String, "mapf/events", RELIABLE_QOS)
    clock = probe.node.create_publisher(Clock, "/clock", RELIABLE_QOS)
    probe.wait_for_subscriber(events, WAIT)
    probe.wait_for_subscriber(clock, WAIT)
    deadline = time.monotonic() + WAIT
    while "holding messages until the first /clock" not in rec.output():
        assert time.monotonic() < deadline, rec.output()
        events.publish(String(data="before the clock"))
        probe.executor.spin_once(timeout_sec=0.05)
    while "first message on" not in rec.output():
        assert time.monotonic() < deadline, rec.output()
        msg = Clock()
        msg.clock.sec = 1000
        clock.publish(msg)
        probe.executor.spin_once(timeout_sec=0.05)
    assert stop(rec) == 0, rec.output()
    with BagReader(out) as bag:
        got = [(t, s) for t, _, s, _ in bag.messages()]
    assert ("/mapf/events", 1000 * 10**9) in got
    assert all(s >= 1000 * 10**9 for _, s in got), got  # no stamp of 0 before the sim times


def test_a_long_run_splits_by_size_and_each_part_reads_and_replays_on_its_own(launch, probe, tmp_path):
    """A short run (the simulator's and mocap's pose streams, events from the probe) recorded with a 3 kB split
    size: rosbag2's layout (one directory, run_0.mcap, run_1.mcap, ..., one metadata.yaml listing them), read
    as one bag and part by part with the project's reader, and one part played alone by bag_play: what it
    plays is what that part holds, in order."""
    import yaml
    from std_msgs.msg import String

    from llm_nar_ros.bags.reader import TYPESTORE
    from llm_nar_ros.nodes.common import RELIABLE_QOS

    out = tmp_path / "run"
    for exe in ("kinematic_sim", "mocap"):
        launch(exe, params=ROOM)
    rec = launch("bag_record", "-p", f"output:={out}", "-p", "max_bag_size_mb:=0.003", params=ROOM)
    events = probe.node.create_publisher(String, "mapf/events", RELIABLE_QOS)
    wait_recorder(probe, rec, events, lambda: String(data="warm-up"))
    assert "split at 0.003 MB" in rec.output()
    sent = 0
    deadline = time.monotonic() + WAIT
    # Four parts closed after the bursts begin, counted from here: the poses alone fill a part in well under a
    # second, so on a busy host the warm-up can outlast many parts (a CI run had 15 closed before the first burst).
    before = rec.output().count("split: closed")
    while rec.output().count("split: closed") < before + 4:
        assert time.monotonic() < deadline, rec.output()
        # Three at a time, then none until the next part: a burst lands in one part, and each later part gets its
        # own (on a busy host a steady stream was crowded out by the poses: CI runs had no later part with two).
        closed = rec.output().count("split: closed")
        for _ in range(3):
            events.publish(String(data=json.dumps({"event": "info", "episode": "e", "step": sent, "stamp": 0.0,
                                                   "detail": "x" * 200})))
            sent += 1
        while rec.output().count("split: closed") == closed and time.monotonic() < deadline:
            probe.executor.spin_once(timeout_sec=0.02)
    assert events.wait_for_all_acked()
    assert stop(rec) == 0, rec.output()
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    names = meta["relative_file_paths"]
    assert len(names) >= 5 and names == [f"run_{k}.mcap" for k in range(len(names))]
    assert sorted(p.name for p in out.iterdir()) == sorted(names + ["metadata.yaml"])
    with BagReader(out) as bag:
        whole = [(t, s, r) for t, _, s, r in bag.messages()]
        assert {"/mapf/events", "/sim/limo1/pose", "/mocap/limo4/pose"} <= set(bag.topics)
    assert len(whole) == meta["message_count"] and [s for _, s, _ in whole] == sorted(s for _, s, _ in whole)
    parts, registered = [], []
    for name in names:
        with BagReader(out / name) as part:
            assert json.loads(part.custom_data["llm_nar_ros/fleet"])["robots"][0] == "limo1"
            registered.append("/mapf/events" in part.topics)
            if registered[-1]:   # the offered QoS travels with each part
                assert part.topics["/mapf/events"].qos_profiles, name
            parts.append([(t, s, r) for t, _, s, r in part.messages()])
    # A topic enters the bag with its first message, and every part after that registers it again.
    assert registered[-1] and registered == sorted(registered)
    assert [m for p in parts for m in p] == whole
    texts = [[TYPESTORE.deserialize_cdr(r, "std_msgs/msg/String").data for t, _, r in p if t == "/mapf/events"]
             for p in parts]
    k = next(i for i in range(1, len(parts)) if len(texts[i]) >= 2)   # a later part with events in it
    heard = probe.collect(String, "mapf/events", RELIABLE_QOS)
    play = launch("bag_play", "-p", f"bag:={out / names[k]}", "-p", "topics:=[mapf/events]",
                  "-p", "wait_for_subscribers:=1", "-p", "rate:=10.0")
    probe.spin_until(lambda: play.proc.poll() is not None and len(heard) >= len(texts[k]), WAIT, "the part played")
    assert play.proc.returncode == 0, play.output()
    assert [m.data for m in heard] == texts[k]
    assert f"played {len(texts[k])} messages" in play.output()
