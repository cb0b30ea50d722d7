"""mocap as an installed process over real DDS: relay, latency and noise, dropouts, external source.

Nothing here assumes an idle machine: waits are for conditions, with deadlines (``WAIT``) only so that a
broken node cannot hang the run, and the latency is judged in the graph's own clock (the test drives /clock
itself and knows at every moment how far it has gone), never by when this process happened to read a sample.
"""

from __future__ import annotations

import time

import numpy as np

from support.fleet_inputs import PoseFeeder

WAIT = 60.0  # s: generous deadline of every wait; reached only when something is broken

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
    """limo1's pose on ``topic``, moving along +x (0.01 m a sample) at 50 Hz and stamped with the probe's clock
    (support.fleet_inputs.PoseFeeder); return its publisher and the list of what it sent."""
    feed = PoseFeeder(probe, ["limo1"], topic=topic, frame=frame, stamp_age=0.0, drift=(0.01, 0.0))
    feed.set((0.0, 1.0))
    return feed.pubs[0], feed.sent


def matched(probe, pub, out_topic: str) -> None:
    probe.wait_for_subscriber(pub, WAIT)
    probe.wait_for_publisher(out_topic, WAIT)


def key(msg):
    return (msg.header.stamp.sec, msg.header.stamp.nanosec)


def test_relays_sim_pose_in_map_frame(launch, probe, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from llm_nar_ros.nodes.common import SENSOR_QOS

    launch("mocap", params=write_params(tmp_path))
    got = probe.collect(PoseStamped, "mocap/limo1/pose", SENSOR_QOS)
    pub, sent = start_feed(probe, "sim/limo1/pose")
    matched(probe, pub, "mocap/limo1/pose")
    probe.spin_until(lambda: len(got) >= 5, WAIT, "5 mocap poses")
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

    noise_std, count = 0.05, 200
    launch("mocap", params=write_params(tmp_path, f"    latency_s: 0.3\n    noise_std: {noise_std}\n    seed: 3\n"))
    got: list = []
    probe.node.create_subscription(PoseStamped, "mocap/limo1/pose", lambda m: got.append((time.time(), m)),
                                   SENSOR_QOS)
    pub, sent = start_feed(probe, "sim/limo1/pose")
    matched(probe, pub, "mocap/limo1/pose")
    probe.spin_until(lambda: len(got) >= count, WAIT, f"{count} mocap poses")
    got = got[:count]
    by_stamp = {key(m): m for m in sent}
    # Wall clock here (no sim time): mocap holds a sample until its clock reads stamp + 0.3 s, and this
    # process reads it later still, so the delay is never below 0.3 s whatever the load. How much more it is
    # depends on scheduling, so it has no upper bound here; test_latency_counts_sim_time_from_the_stamp
    # checks the exact latency in the graph's clock.
    delays = [arrival - (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec) for arrival, m in got]
    assert min(delays) >= 0.3 - 1e-3, delays
    # The noise, per axis: zero-mean Gaussian of std noise_std. Its estimate from n samples (about the known
    # mean 0) has a relative standard error of 1 / sqrt(2 n); 5 of those (and 5 standard errors of the mean)
    # leave a false alarm about once in a million runs, and still tell noise_std from half or twice it or none.
    for axis in ("x", "y"):
        errors = np.array([getattr(m.pose.position, axis) - getattr(by_stamp[key(m)].pose.position, axis)
                           for _, m in got])
        std = float(np.sqrt(np.mean(errors ** 2)))
        assert abs(std / noise_std - 1.0) < 5.0 / np.sqrt(2 * count), (axis, std)
        assert abs(float(errors.mean())) < 5.0 * noise_std / np.sqrt(count), (axis, errors.mean())


def test_dropout_one_publishes_nothing(launch, probe, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from llm_nar_ros.nodes.common import SENSOR_QOS

    launch("mocap", params=write_params(tmp_path, "    dropout_prob: 1.0\n"))
    got = probe.collect(PoseStamped, "mocap/limo1/pose", SENSOR_QOS)
    pub, sent = start_feed(probe, "sim/limo1/pose")
    matched(probe, pub, "mocap/limo1/pose")
    n_sent = len(sent)
    # 75 more samples (1.5 s of the 50 Hz feed), counted rather than timed: on a busy machine the feed runs
    # late, and a fixed wall-clock window would then hold too few samples to mean anything.
    probe.spin_until(lambda: len(sent) >= n_sent + 75, WAIT, "75 more fed samples")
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
    probe.spin_until(lambda: len(got) >= 5, WAIT, "5 relayed poses")
    by_stamp = {key(m): m for m in sent}
    for msg in got:
        assert msg.header.frame_id == "map"
        assert msg.pose.position.x == by_stamp[key(msg)].pose.position.x
    assert probe.node.count_subscribers("sim/limo1/pose") == 0


def test_fleet_frames_keep_stamps_and_mark_a_dropped_robot_untracked(launch, probe, tmp_path):
    """pose_topics: fleet: one PoseArray per frame in, one out; limo2's dropouts are NaN entries, limo1 exact."""
    import math

    from geometry_msgs.msg import PoseArray
    from llm_nar_ros.nodes.common import SENSOR_QOS

    params = tmp_path / "fleet.yaml"
    params.write_text(FLEET.replace("    t_max: 0\n", "    t_max: 0\n    pose_topics: fleet\n").format(
        node="    dropout_prob: 1.0\n    dropout_robots: [limo2]\n"))
    launch("mocap", params=params)
    got = probe.collect(PoseArray, "mocap/poses", SENSOR_QOS)
    pub = probe.node.create_publisher(PoseArray, "sim/poses", SENSOR_QOS)
    sent: list = []

    def tick():
        msg = PoseArray()
        msg.header.frame_id = "world"
        msg.header.stamp = probe.node.get_clock().now().to_msg()
        for i in range(2):
            msg.poses.append(_pose(0.01 * len(sent), 1.0 + i))
        pub.publish(msg)
        sent.append(msg)

    probe.node.create_timer(0.02, tick)
    matched(probe, pub, "mocap/poses")
    probe.spin_until(lambda: len(got) >= 5, WAIT, "5 mocap frames")
    by_stamp = {key(m): m for m in sent}
    for msg in got:
        assert msg.header.frame_id == "map" and len(msg.poses) == 2
        assert msg.poses[0].position.x == by_stamp[key(msg)].poses[0].position.x  # stamp kept, exact
        assert math.isnan(msg.poses[1].position.x)                                # limo2 dropped: untracked
    assert len({key(m) for m in got}) == len(got)  # no frame published twice
    assert probe.node.count_subscribers("sim/limo1/pose") == 0


def _pose(x: float, y: float):
    from geometry_msgs.msg import Pose

    pose = Pose()
    pose.position.x, pose.position.y, pose.orientation.w = x, y, 1.0
    return pose


def test_bad_source_exits_2(launch, tmp_path):
    params = write_params(tmp_path, "    source: gazebo\n")
    node = launch("mocap", params=params)
    assert node.proc.wait(timeout=WAIT) == 2, node.output()
    assert "parameter 'source'" in node.output() and str(params) in node.output()


def test_latency_counts_sim_time_from_the_stamp(launch, probe, tmp_path):
    """latency_s is simulated time counted from a sample's stamp: the test is the clock source and moves
    /clock in lock-step with mocap, so every check is in sim time and none depends on the machine's load.

    - Lower bound: a sample stamped S is published only once mocap's clock reads S + latency. mocap's clock is
      never ahead of the last /clock this test published, so every sample must arrive when the test has
      published a clock >= S + latency, however late either process runs. Latency 0, wall-clock latency, or
      latency counted from the sample's arrival (each pose here reaches mocap one tick before the /clock tick
      of its stamp, as a lagging /clock reader sees it) all break this.
    - Upper bound: after moving the clock to C the test waits (wall time, generous deadline) for the sample
      stamped C - latency, and only then moves on: the sample must come at exactly that clock, not later.
    """
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from llm_nar_ros.nodes.common import SENSOR_QOS

    latency, dt = 500_000_000, 250_000_000          # ns: latency_s 0.5 is two clock steps
    params = write_params(tmp_path, "    rate_hz: 100.0\n    latency_s: 0.5\n    use_sim_time: true\n")
    node = launch("mocap", params=params)
    clock_pub = probe.node.create_publisher(Clock, "/clock", QoSProfile(depth=10,
                                                                        reliability=ReliabilityPolicy.RELIABLE))
    pose_pub = probe.node.create_publisher(PoseStamped, "sim/limo1/pose", SENSOR_QOS)
    now = {"clock": 0}                              # the last /clock value this test published, ns
    got: list = []                                  # (stamp ns, /clock published when it arrived)

    def on_mocap(msg):
        got.append((msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, now["clock"]))

    probe.node.create_subscription(PoseStamped, "mocap/limo1/pose", on_mocap, SENSOR_QOS)

    def publish_clock(ns: int) -> None:
        now["clock"] = ns
        clock_pub.publish(Clock(clock=_time(ns)))

    def publish_pose(ns: int) -> None:
        msg = PoseStamped()
        msg.header.frame_id = "map"
        msg.header.stamp = _time(ns)
        msg.pose.position.x = ns * 1e-9
        msg.pose.orientation.w = 1.0
        pose_pub.publish(msg)

    probe.wait_for_subscriber(clock_pub, WAIT)
    probe.wait_for_subscriber(pose_pub, WAIT)
    probe.wait_for_publisher("mocap/limo1/pose", WAIT)

    # Warm-up: one sample P, sent again and again (best effort: mocap's reader may match our writer a moment
    # after ours matched it), while the clock creeps on from P + latency, until P comes back.
    P = 1000 * 10**9
    tick = {"n": 0, "last": 0.0}

    def warm_up() -> bool:
        if time.monotonic() - tick["last"] >= 0.05:
            tick["last"] = time.monotonic()
            publish_pose(P)
            publish_clock(P + latency + tick["n"] * 10_000_000)  # 10 ms of sim time: one period of rate_hz
            tick["n"] += 1
        return any(stamp == P for stamp, _ in got)

    probe.spin_until(warm_up, WAIT, "the warm-up sample back from mocap")

    # Lock-step. Step k: /clock T_k, wait for the sample stamped T_k - latency, then send the pose stamped
    # T_(k+2). mocap takes that pose while its clock reads T_k or T_(k+1), ahead of the tick of its stamp, as a
    # reader whose /clock lags sees poses on a busy machine: latency counted from arrival would publish it a
    # step early (or, where mocap reads a pose only after a later /clock, too late). At most three poses are
    # unread by mocap, so its keep-last queue (5) never drops one.
    # While waiting, /clock is re-sent every 0.25 s wall, 10 ms of sim time on each time (one period of
    # rate_hz, so mocap's timer fires again), but never up to T_(k+1): that covers a lost /clock (best effort,
    # depth 1 in mocap) and a pose that reached mocap only after the tick of T_k, and it cannot make any
    # later sample visible, so the check below stays exact.
    base = now["clock"]
    fresh = lambda: [stamp for stamp, _ in got if stamp != P]  # noqa: E731
    publish_pose(base + dt)
    publish_pose(base + 2 * dt)
    for k in range(1, 15):
        t_k = base + k * dt
        publish_clock(t_k)
        expected = t_k - latency
        if expected <= base:                        # nothing of the lock-step is visible yet
            publish_pose(t_k + 2 * dt)
            continue
        resend = {"last": time.monotonic()}

        def arrived(resend=resend, t_k=t_k, expected=expected) -> bool:
            if time.monotonic() - resend["last"] >= 0.25:
                resend["last"] = time.monotonic()
                publish_clock(min(now["clock"] + 10_000_000, t_k + dt - 10_000_000))
            return any(stamp >= expected for stamp in fresh())

        probe.spin_until(arrived, WAIT, f"the sample stamped {expected} at /clock {t_k}")
        seen = [(stamp - base, clock - base) for stamp, clock in got if stamp != P]   # relative, ns
        early = [(stamp, clock) for stamp, clock in got if clock < stamp + latency]
        assert not early, f"published before /clock reached stamp + latency_s (stamp, /clock): {early}; {seen}"
        assert max(fresh()) == expected, f"step {k}: expected stamp {expected - base} at /clock {t_k - base}; {seen}"
        publish_pose(t_k + 2 * dt)

    stamps = fresh()
    assert stamps == sorted(set(stamps)) and len(stamps) == 12, stamps   # each sample once, none skipped
    assert node.proc.poll() is None


def _time(ns: int):
    from builtin_interfaces.msg import Time

    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def test_latency_follows_the_simulator_clock(launch, probe, tmp_path):
    """With kinematic_sim at speedup 5 as the clock source and mocap on use_sim_time, mocap republishes the
    simulator's samples with their stamps. If mocap counted latency_s on the wall clock, the simulator's
    stamps (5 times faster) would never come within latency_s of it and nothing would come through.
    Timing itself is checked in test_latency_counts_sim_time_from_the_stamp, independent of the load."""
    from geometry_msgs.msg import PoseStamped
    from llm_nar_ros.nodes.common import SENSOR_QOS

    params = write_params(tmp_path, "    latency_s: 0.5\n    use_sim_time: true\n")
    params.write_text(params.read_text() + "kinematic_sim:\n  ros__parameters:\n    speedup: 5.0\n")
    launch("kinematic_sim", params=params)
    launch("mocap", params=params)
    got = probe.collect(PoseStamped, "mocap/limo1/pose", SENSOR_QOS)
    probe.wait_for_publisher("mocap/limo1/pose", WAIT)
    probe.spin_until(lambda: len(got) >= 10, WAIT, "10 mocap poses under sim time")
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got]
    assert stamps == sorted(set(stamps)), stamps              # in order, each once
    tick = 100_000_000                                         # speedup 5 / rate_hz 50: 0.1 s per tick
    assert all((s - stamps[0]) % tick == 0 for s in stamps), stamps   # the simulator's own stamps, kept
    assert all(m.header.frame_id == "map" for m in got)
