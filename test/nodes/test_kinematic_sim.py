"""kinematic_sim as an installed process over real DDS: motion under cmd_vel, timeout, /clock, bad params."""

from __future__ import annotations

import time

import pytest

FLEET = """/**:
  ros__parameters:
{map_rows}    cell_size: 0.5
    map_origin: [0.0, 0.0]
    robots: [limo1, limo2]
    starts: [0, 0, 4, 3]
    goals: [4, 3, 0, 0]
    t_max: 0
kinematic_sim:
  ros__parameters:
{node}"""


def write_params(tmp_path, node: str = "    rate_hz: 50.0\n", map_rows: bool = True):
    rows = '    map_rows: [".....", ".....", ".....", "....."]\n' if map_rows else ""
    path = tmp_path / "fleet.yaml"
    path.write_text(FLEET.format(map_rows=rows, node=node))
    return path


def stamp_s(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def test_constant_twist_moves_along_x_then_stops(launch, probe, tmp_path):
    from geometry_msgs.msg import PoseStamped, Twist
    from llm_nar_ros.nodes.common import SENSOR_QOS

    sim = launch("kinematic_sim", params=write_params(tmp_path))
    poses = probe.collect(PoseStamped, "sim/limo1/pose", SENSOR_QOS)
    others = probe.collect(PoseStamped, "sim/limo2/pose", SENSOR_QOS)
    cmd_pub = probe.node.create_publisher(Twist, "limo1/cmd_vel", 10)
    probe.wait_for_publisher("sim/limo1/pose")
    probe.wait_for_subscriber(cmd_pub)
    probe.spin_until(lambda: poses and others, 10, "first poses")
    first = poses[-1]
    assert first.header.frame_id == "map"
    assert (first.pose.position.x, first.pose.position.y) == pytest.approx((0.25, 0.25))  # centre of (0, 0)
    assert (others[-1].pose.position.x, others[-1].pose.position.y) == pytest.approx((2.25, 1.75))
    assert first.pose.orientation.w == pytest.approx(1.0)

    # A NaN twist is logged and treated as zero, the node keeps running.
    bad = Twist()
    bad.linear.x = float("nan")
    cmd_pub.publish(bad)
    probe.spin_until(lambda: "non-finite" in sim.output(), 5, "the non-finite twist warning")
    assert sim.proc.poll() is None

    go = Twist()
    go.linear.x = 0.2
    timer = probe.node.create_timer(0.02, lambda: cmd_pub.publish(go))
    t0 = time.time()  # speedup 1: pose stamps are system time, comparable with the test's clock
    x0 = poses[-1].pose.position.x
    probe.spin_until(lambda: stamp_s(poses[-1]) > t0 + 1.5, 10, "1.5 s of motion")
    moving = [p for p in poses if stamp_s(p) > t0 + 0.7]
    a, b = moving[0], moving[-1]
    speed = (b.pose.position.x - a.pose.position.x) / (stamp_s(b) - stamp_s(a))
    assert speed == pytest.approx(0.2, abs=0.02)
    # First-order lag: x(t) ~ 0.2 (t - tau), tau = 0.15 s (plus delivery and the accel limit)
    t = stamp_s(b) - t0
    assert b.pose.position.x - x0 == pytest.approx(0.2 * (t - 0.15), abs=0.04)
    assert b.pose.position.y == pytest.approx(0.25, abs=1e-6)

    timer.cancel()
    t_stop = time.time()
    # cmd_timeout 0.5 s, then the first-order decay (3 tau) brings it to rest
    probe.spin_until(lambda: stamp_s(poses[-1]) > t_stop + 1.2, 10, "the robot to stop")
    x_rest = poses[-1].pose.position.x
    n = len(poses)
    probe.spin_until(lambda: len(poses) > n + 10, 5, "more poses at rest")
    assert poses[-1].pose.position.x == pytest.approx(x_rest, abs=1e-3)
    assert x_rest > x0 + 0.2


def test_speedup_publishes_fast_clock(launch, probe, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from rosgraph_msgs.msg import Clock
    from llm_nar_ros.nodes.common import SENSOR_QOS

    sim = launch("kinematic_sim", "-p", "use_sim_time:=true",
                 params=write_params(tmp_path, "    rate_hz: 50.0\n    speedup: 5.0\n"))
    clocks = probe.collect(Clock, "/clock", 10)
    poses = probe.collect(PoseStamped, "sim/limo1/pose", SENSOR_QOS)
    probe.wait_for_publisher("/clock")
    probe.spin_until(lambda: clocks, 10, "a /clock message")
    c0, w0 = clocks[-1].clock, time.monotonic()
    probe.spin_until(lambda: time.monotonic() - w0 > 1.0, 5, "1 s of wall time")
    c1, w1 = clocks[-1].clock, time.monotonic()
    ratio = ((c1.sec - c0.sec) + 1e-9 * (c1.nanosec - c0.nanosec)) / (w1 - w0)
    assert 4.0 < ratio < 6.0, ratio
    # poses are stamped in simulated time: within a tick or two of the latest clock
    probe.spin_until(lambda: poses, 5, "a pose")
    assert abs(stamp_s(poses[-1]) - (clocks[-1].clock.sec + 1e-9 * clocks[-1].clock.nanosec)) < 0.5
    assert "use_sim_time is true on kinematic_sim: ignored" in sim.output()


@pytest.mark.parametrize("node_block, map_rows, name", [
    ("    rate_hz: -5.0\n", True, "rate_hz"),
    ("    rate_hz: 50.0\n", False, "map_rows"),
    ("    max_speed: 5\n", True, "max_speed"),  # an integer for a double
])
def test_bad_parameter_exits_2(launch, tmp_path, node_block, map_rows, name):
    params = write_params(tmp_path, node_block, map_rows)
    sim = launch("kinematic_sim", params=params)
    assert sim.proc.wait(timeout=15) == 2, sim.output()
    out = sim.output()
    assert f"parameter '{name}'" in out and str(params) in out, out
    assert "Traceback" not in out
