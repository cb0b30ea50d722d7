"""mocap as an installed process over real DDS: relay, latency and noise, dropouts, external source."""

from __future__ import annotations

import time

FLEET = """/**:
  ros__parameters:
    map_rows: [".....", ".....", ".....", "....."]
    cell_size: 0.5
    map_origin: [0.0, 0.0]
    robots: [limo1, limo2]
    starts: [0, 0, 4, 3]
    goals: [4, 3, 0, 0]
    t_max: 0
mocap:
  ros__parameters:
{node}"""


def write_params(tmp_path, node: str = "    rate_hz: 100.0\n"):
    path = tmp_path / "fleet.yaml"
    path.write_text(FLEET.format(node=node))
    return path


def start_feed(probe, topic: str, frame: str = "map"):
    """Publish a pose moving along +x at 50 Hz on ``topic``, stamped with the wall clock; return sent."""
    from geometry_msgs.msg import PoseStamped
    from llm_nar_ros.nodes.common import SENSOR_QOS

    pub = probe.node.create_publisher(PoseStamped, topic, SENSOR_QOS)
    sent: list = []

    def tick():
        msg = PoseStamped()
        msg.header.frame_id = frame
        msg.header.stamp = probe.node.get_clock().now().to_msg()
        msg.pose.position.x = 0.01 * len(sent)
        msg.pose.position.y = 1.0
        msg.pose.orientation.w = 1.0
        pub.publish(msg)
        sent.append(msg)

    probe.node.create_timer(0.02, tick)
    return pub, sent


def matched(probe, pub, out_topic: str) -> None:
    probe.wait_for_subscriber(pub)
    probe.wait_for_publisher(out_topic)


def key(msg):
    return (msg.header.stamp.sec, msg.header.stamp.nanosec)


def test_relays_sim_pose_in_map_frame(launch, probe, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from llm_nar_ros.nodes.common import SENSOR_QOS

    launch("mocap", params=write_params(tmp_path))
    got = probe.collect(PoseStamped, "mocap/limo1/pose", SENSOR_QOS)
    pub, sent = start_feed(probe, "sim/limo1/pose")
    matched(probe, pub, "mocap/limo1/pose")
    probe.spin_until(lambda: len(got) >= 5, 10, "5 mocap poses")
    by_stamp = {key(m): m for m in sent}
    for msg in got:
        assert msg.header.frame_id == "map"
        original = by_stamp[key(msg)]  # the capture stamp is kept
        assert msg.pose.position.x == original.pose.position.x  # noise_std 0: exact
        assert msg.pose.position.y == original.pose.position.y
    assert len({key(m) for m in got}) == len(got)  # no sample published twice


def test_latency_and_noise(launch, probe, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from llm_nar_ros.nodes.common import SENSOR_QOS

    launch("mocap", params=write_params(tmp_path, "    latency_s: 0.3\n    noise_std: 0.05\n    seed: 3\n"))
    got: list = []
    probe.node.create_subscription(PoseStamped, "mocap/limo1/pose", lambda m: got.append((time.time(), m)),
                                   SENSOR_QOS)
    pub, sent = start_feed(probe, "sim/limo1/pose")
    matched(probe, pub, "mocap/limo1/pose")
    probe.spin_until(lambda: len(got) >= 10, 10, "10 mocap poses")
    by_stamp = {key(m): m for m in sent}
    delays = [arrival - (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec) for arrival, m in got]
    assert min(delays) >= 0.29 and max(delays) < 0.8, delays
    errors = [m.pose.position.y - by_stamp[key(m)].pose.position.y for _, m in got]
    assert any(abs(e) > 1e-4 for e in errors) and all(abs(e) < 0.3 for e in errors), errors


def test_dropout_one_publishes_nothing(launch, probe, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from llm_nar_ros.nodes.common import SENSOR_QOS

    launch("mocap", params=write_params(tmp_path, "    dropout_prob: 1.0\n"))
    got = probe.collect(PoseStamped, "mocap/limo1/pose", SENSOR_QOS)
    pub, sent = start_feed(probe, "sim/limo1/pose")
    matched(probe, pub, "mocap/limo1/pose")
    n_sent = len(sent)
    deadline = time.monotonic() + 1.5
    probe.spin_until(lambda: time.monotonic() > deadline, 5, "1.5 s of feeding")
    assert len(sent) > n_sent + 30  # the feed really ran
    assert got == []


def test_external_source_relays_vrpn(launch, probe, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from llm_nar_ros.nodes.common import SENSOR_QOS

    # noise and dropouts are ignored for an external source
    launch("mocap", "-p", "source:=external",
           params=write_params(tmp_path, "    noise_std: 0.5\n    dropout_prob: 1.0\n"))
    got = probe.collect(PoseStamped, "mocap/limo1/pose", SENSOR_QOS)
    pub, sent = start_feed(probe, "vrpn/limo1/pose", frame="world")
    matched(probe, pub, "mocap/limo1/pose")
    probe.spin_until(lambda: len(got) >= 5, 10, "5 relayed poses")
    by_stamp = {key(m): m for m in sent}
    for msg in got:
        assert msg.header.frame_id == "map"
        assert msg.pose.position.x == by_stamp[key(msg)].pose.position.x
    assert probe.node.count_subscribers("sim/limo1/pose") == 0


def test_bad_source_exits_2(launch, tmp_path):
    params = write_params(tmp_path, "    source: gazebo\n")
    node = launch("mocap", params=params)
    assert node.proc.wait(timeout=15) == 2, node.output()
    assert "parameter 'source'" in node.output() and str(params) in node.output()


def test_latency_follows_sim_time(launch, probe, tmp_path):
    """With kinematic_sim at speedup 5 and mocap on use_sim_time, latency_s counts simulated seconds."""
    from geometry_msgs.msg import PoseStamped
    from rosgraph_msgs.msg import Clock
    from llm_nar_ros.nodes.common import SENSOR_QOS

    params = write_params(tmp_path, "    latency_s: 0.5\n    use_sim_time: true\n")
    params.write_text(params.read_text() + "kinematic_sim:\n  ros__parameters:\n    speedup: 5.0\n")
    launch("kinematic_sim", params=params)
    launch("mocap", params=params)
    clock = probe.collect(Clock, "/clock", 10)
    delays: list = []

    def on_pose(msg):
        if clock:
            c = clock[-1].clock
            delays.append((c.sec - msg.header.stamp.sec) + 1e-9 * (c.nanosec - msg.header.stamp.nanosec))

    probe.node.create_subscription(PoseStamped, "mocap/limo1/pose", on_pose, SENSOR_QOS)
    probe.wait_for_publisher("mocap/limo1/pose")
    probe.spin_until(lambda: len(delays) >= 10, 10, "10 mocap poses under sim time")
    # 0.5 simulated s = 0.1 wall s; /clock moves in 0.1 s steps (speedup 5 at 50 Hz)
    assert all(0.35 <= d <= 0.8 for d in delays[2:]), delays
