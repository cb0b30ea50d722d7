"""kinematic_sim as an installed process over real DDS: motion under cmd_vel, timeout, /clock, bad params; holds
(by hand and from the seeded delay model) and speed factors.

Motion is judged on the simulator's own stamps (its clock), never on when this process read a pose: on a
busy machine the readings lag and bunch, the stamps do not.
"""

from __future__ import annotations

import time

import pytest

WAIT = 60.0  # s: deadline of every wait, reached only when something is broken, not on a busy machine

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
    probe.wait_for_publisher("sim/limo1/pose", WAIT)
    probe.wait_for_subscriber(cmd_pub, WAIT)
    probe.spin_until(lambda: poses and others, WAIT, "first poses")
    first = poses[-1]
    assert first.header.frame_id == "map"
    assert (first.pose.position.x, first.pose.position.y) == pytest.approx((0.25, 0.25))  # centre of (0, 0)
    assert (others[-1].pose.position.x, others[-1].pose.position.y) == pytest.approx((2.25, 1.75))
    assert first.pose.orientation.w == pytest.approx(1.0)

    # A NaN twist is logged and treated as zero, the node keeps running.
    bad = Twist()
    bad.linear.x = float("nan")
    cmd_pub.publish(bad)
    probe.spin_until(lambda: "non-finite" in sim.output(), WAIT, "the non-finite twist warning")
    assert sim.proc.poll() is None

    go = Twist()
    go.linear.x = 0.2
    x0 = poses[-1].pose.position.x
    timer = probe.node.create_timer(0.02, lambda: cmd_pub.publish(go))
    # The motion starts when the simulator reads the first command, which a busy machine delays: take it from
    # the stamps, between the last pose at rest (t_rest) and the first moved one (t_move).
    probe.spin_until(lambda: poses[-1].pose.position.x > x0 + 1e-6, WAIT, "the robot to move")
    t_move = stamp_s(next(p for p in poses if p.pose.position.x > x0 + 1e-6))
    t_rest = max(stamp_s(p) for p in poses if stamp_s(p) < t_move)
    probe.spin_until(lambda: stamp_s(poses[-1]) > t_move + 1.5, WAIT, "1.5 s of motion")
    moving = [p for p in poses if stamp_s(p) > t_move + 0.7]
    a, b = moving[0], moving[-1]
    speed = (b.pose.position.x - a.pose.position.x) / (stamp_s(b) - stamp_s(a))
    assert speed == pytest.approx(0.2, abs=0.02)
    # First-order lag: x(t) ~ 0.2 (t - start - tau), tau = 0.15 s (plus the accel limit), start in
    # [t_rest, t_move]
    travelled = b.pose.position.x - x0
    assert 0.2 * (stamp_s(b) - t_move - 0.15) - 0.04 <= travelled <= 0.2 * (stamp_s(b) - t_rest - 0.15) + 0.04
    assert b.pose.position.y == pytest.approx(0.25, abs=1e-6)

    timer.cancel()
    t_stop = time.time()   # speedup 1: pose stamps are system time; no command is sent after this
    # cmd_timeout 0.5 s, then the first-order decay brings it to rest: wait until the stamps show 0.2 s without
    # motion, past the timeout (the simulator may read the last commands late, so no fixed time is assumed).
    def at_rest() -> bool:
        late = [p for p in poses if stamp_s(p) > t_stop + 0.5]
        if not late or stamp_s(late[-1]) - stamp_s(late[0]) < 0.2:
            return False
        window = [p for p in late if stamp_s(p) >= stamp_s(late[-1]) - 0.2]
        return abs(window[-1].pose.position.x - window[0].pose.position.x) < 5e-4

    probe.spin_until(at_rest, WAIT, "the robot to stop")
    x_rest = poses[-1].pose.position.x
    n = len(poses)
    probe.spin_until(lambda: len(poses) > n + 10, WAIT, "more poses at rest")
    assert poses[-1].pose.position.x == pytest.approx(x_rest, abs=1e-3)
    assert x_rest > x0 + 0.2


def test_speedup_publishes_fast_clock(launch, probe, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from rosgraph_msgs.msg import Clock
    from llm_nar_ros.nodes.common import SENSOR_QOS

    sim = launch("kinematic_sim", "-p", "use_sim_time:=true",
                 params=write_params(tmp_path, "    rate_hz: 50.0\n    speedup: 5.0\n"))
    clocks = probe.collect(Clock, "/clock", 1000)
    poses = probe.collect(PoseStamped, "sim/limo1/pose", SENSOR_QOS)
    probe.wait_for_publisher("/clock", WAIT)
    probe.spin_until(lambda: len(clocks) >= 50 and poses, WAIT, "50 /clock messages and a pose")

    def ns(t) -> int:
        return t.sec * 10**9 + t.nanosec

    # Simulated time is the simulator's own: every wall tick (1 / rate_hz) advances it by speedup / rate_hz,
    # 0.1 s, five times the tick. How many ticks a wall second holds depends on the machine's load (a late
    # tick is not made up), so the speedup is checked per tick, not against the wall clock.
    ticks = [ns(c.clock) for c in clocks]
    steps = [b - a for a, b in zip(ticks, ticks[1:])]
    assert all(d > 0 and d % 100_000_000 == 0 for d in steps), steps   # a multiple only where a read was missed
    assert 100_000_000 in steps, steps
    # Poses are stamped with those ticks.
    stamps = [ns(p.header.stamp) for p in poses]
    assert all((t - ticks[0]) % 100_000_000 == 0 for t in stamps), stamps
    assert "use_sim_time is true on kinematic_sim: ignored" in sim.output()


@pytest.mark.parametrize("node_block, map_rows, name", [
    ("    rate_hz: -5.0\n", True, "rate_hz"),
    ("    rate_hz: 50.0\n", False, "map_rows"),
    ("    max_speed: 5\n", True, "max_speed"),  # an integer for a double
    ("    delay_rate: -0.5\n", True, "delay_rate"),
    ("    delay_min_s: 5.0\n    delay_max_s: 2.0\n", True, "delay_max_s"),
    ("    speed_factors: [1.0, 0.5, 0.5]\n", True, "speed_factors"),   # 3 factors for 2 robots
    ("    speed_factors: [0.0]\n", True, "speed_factors"),
    ("    hold_robot: 'nobody:2.0'\n", True, "hold_robot"),
    ("    hold_robot: 'limo1:soon'\n", True, "hold_robot"),
])
def test_bad_parameter_exits_2(launch, tmp_path, node_block, map_rows, name):
    params = write_params(tmp_path, node_block, map_rows)
    sim = launch("kinematic_sim", params=params)
    assert sim.proc.wait(timeout=WAIT) == 2, sim.output()
    out = sim.output()
    assert f"parameter '{name}'" in out and str(params) in out, out
    assert "Traceback" not in out


def test_max_speed_changes_while_running_bad_and_read_only_values_are_refused(launch, probe, tmp_path):
    """`ros2 param set /kinematic_sim max_speed 0.1` (the SetParameters service) takes effect on the moving
    robot: its speed by the simulator's stamps follows the new limit. A value out of range, of the wrong type,
    or for a read-only parameter is refused with a reason and changes nothing."""
    from geometry_msgs.msg import PoseStamped, Twist
    from llm_nar_ros.nodes.common import SENSOR_QOS

    sim = launch("kinematic_sim", params=write_params(tmp_path, "    rate_hz: 50.0\n    max_speed: 0.5\n"))
    poses = probe.collect(PoseStamped, "sim/limo1/pose", SENSOR_QOS)
    cmd_pub = probe.node.create_publisher(Twist, "limo1/cmd_vel", 10)
    probe.wait_for_publisher("sim/limo1/pose", WAIT)
    probe.wait_for_subscriber(cmd_pub, WAIT)
    go = Twist()
    go.linear.x = 0.4
    probe.node.create_timer(0.02, lambda: cmd_pub.publish(go))

    def speed_after(t0: float) -> float:
        """Speed along x over the poses stamped from t0 + 0.5 s on (past the lag), once they span 1 s."""
        probe.spin_until(lambda: poses and stamp_s(poses[-1]) > t0 + 1.5, WAIT, "1.5 s of motion")
        window = [p for p in poses if stamp_s(p) > t0 + 0.5]
        a, b = window[0], window[-1]
        return (b.pose.position.x - a.pose.position.x) / (stamp_s(b) - stamp_s(a))

    probe.spin_until(lambda: poses and poses[-1].pose.position.x > 0.3, WAIT, "the robot to move")
    assert speed_after(stamp_s(poses[-1])) == pytest.approx(0.4, abs=0.03)   # under the 0.5 limit

    [result] = probe.set_parameters("/kinematic_sim", max_speed=0.1)
    assert result.successful, result.reason
    t_set = time.time()   # speedup 1: the stamps are system time; the change is in force from here on
    assert speed_after(t_set) == pytest.approx(0.1, abs=0.02)
    probe.spin_until(lambda: "/kinematic_sim: parameter max_speed: 0.5 -> 0.1" in sim.output(), WAIT,
                     "the INFO line of the change")

    for bad in ({"max_speed": -1.0}, {"max_speed": float("nan")}, {"max_speed": "fast"}, {"max_speed": 1}):
        [result] = probe.set_parameters("/kinematic_sim", **bad)
        assert not result.successful and result.reason, bad
    for fixed in ({"rate_hz": 10.0}, {"seed": 3}, {"map_rows": ["....."]}, {"robots": ["limo1"]}):
        [result] = probe.set_parameters("/kinematic_sim", **fixed)
        assert not result.successful and "read-only" in result.reason, (fixed, result.reason)
    [result] = probe.set_parameters("/kinematic_sim", use_sim_time=False)   # rclpy's own: still settable
    assert result.successful, result.reason
    assert speed_after(time.time()) == pytest.approx(0.1, abs=0.02)         # the refused values changed nothing
    assert sim.proc.poll() is None


def test_params_sections_apply_in_a_namespace_and_a_plain_section_there_exits_2(launch, probe, tmp_path):
    """With `-r __ns:=/fleetA`, the shipped file's `/**/kinematic_sim:` section applies (read back through the
    node's GetParameters service, as `ros2 param get` does) and so does `/**`; its topics are under /fleetA.
    A plain `kinematic_sim:` section, which rcl matches only against /kinematic_sim, stops the node (exit 2)
    instead of letting it run on its defaults."""
    from pathlib import Path

    from geometry_msgs.msg import PoseStamped

    from llm_nar_ros.nodes.common import SENSOR_QOS

    room = (Path(__file__).resolve().parents[2] / "params" / "room-5x4_agents-4.yaml").read_text()
    assert "\n/**/kinematic_sim:\n" in room
    params = tmp_path / "room.yaml"
    params.write_text(room.replace("max_speed: 0.5, max_accel: 1.0", "max_speed: 0.25, max_accel: 1.0"))
    sim = launch("kinematic_sim", "-r", "__ns:=/fleetA", params=params)
    poses = probe.collect(PoseStamped, "/fleetA/sim/limo1/pose", SENSOR_QOS)
    assert probe.get_parameters("/fleetA/kinematic_sim", "max_speed", "rate_hz", "cell_size") == [0.25, 50.0, 0.6]
    probe.spin_until(lambda: poses, WAIT, "a pose on /fleetA/sim/limo1/pose")
    assert abs(poses[-1].pose.position.x - 0.3) < 1e-9   # the centre of cell (0, 0) of 0.6 m cells
    assert sim.proc.poll() is None, sim.output()

    plain = tmp_path / "plain.yaml"
    plain.write_text(params.read_text().replace("/**/kinematic_sim:", "kinematic_sim:"))
    sim = launch("kinematic_sim", "-r", "__ns:=/fleetA", params=plain, name="plain")
    assert sim.proc.wait(timeout=WAIT) == 2, sim.output()
    out = sim.output()
    assert (f"{plain}: section 'kinematic_sim' applies only to /kinematic_sim, not to /fleetA/kinematic_sim"
            in out and "'/**/kinematic_sim'" in out and "Traceback" not in out), out


# --- delays and speed factors (core/delays.py) ---------------------------------------------------------------

def collect_events(probe) -> list:
    """kinematic_sim's robot_delayed / robot_released events, each validated against the events schema."""
    from std_msgs.msg import String
    from llm_nar_ros.core.messages import parse
    from llm_nar_ros.nodes.common import RELIABLE_QOS

    events: list = []
    probe.node.create_subscription(String, "mapf/events", lambda m: events.append(parse("events", m.data)),
                                   RELIABLE_QOS)
    return events


def named(events: list, name: str, **match) -> list:
    return [e for e in events if e["event"] == name and all(e.get(k) == v for k, v in match.items())]


def param_stamps(probe) -> list:
    """(stamp, names) of each /kinematic_sim change on /parameter_events: the node's clock, the simulated time
    at speedup 1, taken after the change was applied."""
    from rcl_interfaces.msg import ParameterEvent

    seen: list = []
    probe.node.create_subscription(
        ParameterEvent, "/parameter_events",
        lambda m: seen.append((m.stamp.sec + 1e-9 * m.stamp.nanosec, [p.name for p in m.changed_parameters]))
        if m.node == "/kinematic_sim" else None, 100)
    return seen


def changed_at(probe, seen: list, name: str) -> float:
    probe.spin_until(lambda: any(name in names for _, names in seen), WAIT, f"the parameter event of {name}")
    return max(t for t, names in seen if name in names)


def drive_both(probe, vx: float):
    """Every robot commanded forward at ``vx`` every 20 ms; poses of both collected."""
    from geometry_msgs.msg import PoseStamped, Twist
    from llm_nar_ros.nodes.common import SENSOR_QOS

    poses = {r: probe.collect(PoseStamped, f"sim/{r}/pose", SENSOR_QOS) for r in ("limo1", "limo2")}
    pubs = [probe.node.create_publisher(Twist, f"{r}/cmd_vel", 10) for r in ("limo1", "limo2")]
    probe.wait_for_publisher("sim/limo1/pose", WAIT)
    for pub in pubs:
        probe.wait_for_subscriber(pub, WAIT)
    go = Twist()
    go.linear.x = vx
    probe.node.create_timer(0.02, lambda: [pub.publish(go) for pub in pubs])
    return poses


def x_at(poses: list, t: float) -> float:
    """x of the last pose stamped at or before t."""
    return [p for p in poses if stamp_s(p) <= t + 1e-9][-1].pose.position.x


def speed_between(poses: list, t0: float, t1: float) -> float:
    window = [p for p in poses if t0 <= stamp_s(p) <= t1]
    a, b = window[0], window[-1]
    return (b.pose.position.x - a.pose.position.x) / (stamp_s(b) - stamp_s(a))


def test_a_hold_by_hand_stops_that_robot_while_the_other_moves_on_then_it_follows_cmd_vel_again(
        launch, probe, tmp_path):
    """`ros2 param set /kinematic_sim hold_robot limo1:3.0`: robot_delayed (cause hand) at once; limo1 brakes to
    rest and its pose stops changing until the hold's end while limo2 keeps going; then robot_released and
    limo1 moves again on the same cmd_vel. Bad requests are refused naming the parameter."""
    sim = launch("kinematic_sim", params=write_params(tmp_path))
    events = collect_events(probe)
    poses = drive_both(probe, 0.2)
    probe.spin_until(lambda: poses["limo1"] and poses["limo1"][-1].pose.position.x > 0.35, WAIT, "limo1 to move")
    [result] = probe.set_parameters("/kinematic_sim", hold_robot="limo1:3.0")
    assert result.successful, result.reason
    probe.spin_until(lambda: named(events, "robot_delayed"), WAIT, "robot_delayed")
    held = named(events, "robot_delayed")[0]
    assert (held["robot"], held["cause"], held["source"], held["duration_s"]) == ("limo1", "hand", "kinematic_sim",
                                                                                   3.0)
    start, until = held["stamp"], held["until"]
    assert until == pytest.approx(start + 3.0)
    probe.spin_until(lambda: named(events, "robot_released", robot="limo1"), WAIT, "robot_released")
    released = named(events, "robot_released", robot="limo1")[-1]
    last_until = max(e["until"] for e in named(events, "robot_delayed"))  # a repeated request holds again
    assert last_until - 1e-6 <= released["stamp"] <= last_until + 0.1   # within a tick of the hold's end
    probe.spin_until(lambda: stamp_s(poses["limo1"][-1]) > released["stamp"] + 1.5, WAIT, "1.5 s after release")
    # braked to rest (tau 0.15 s, 1 m/s^2): still from 1 s into the hold to its end, limo2 moving meanwhile
    assert abs(x_at(poses["limo1"], until) - x_at(poses["limo1"], start + 1.0)) < 1e-4
    assert x_at(poses["limo2"], until) - x_at(poses["limo2"], start + 1.0) == pytest.approx(0.4, abs=0.03)
    assert x_at(poses["limo1"], start + 1.0) - x_at(poses["limo1"], start) < 0.2 * 0.3  # braked, not stopped dead
    assert speed_between(poses["limo1"], released["stamp"] + 0.7, released["stamp"] + 1.5) == pytest.approx(
        0.2, abs=0.02)

    for bad, why in (("nobody:2", "unknown robot 'nobody'"), ("limo1:-1", "seconds > 0"), ("limo1", "expected")):
        [result] = probe.set_parameters("/kinematic_sim", hold_robot=bad)
        assert not result.successful and "parameter 'hold_robot'" in result.reason and why in result.reason, (
            bad, result.reason)
    assert sim.proc.poll() is None


def test_a_random_rate_gives_the_seeds_timeline(launch, probe, tmp_path):
    """At speedup 5 every tick is 0.1 simulated s: the holds heard (robot, duration, stamps apart) are a run of the
    timeline DelayModel draws offline with the same seed and ticks, and each ends ceil(duration / tick) ticks on."""
    from llm_nar_ros.core.delays import DelayModel, DelaySpec

    node = ("    rate_hz: 50.0\n    speedup: 5.0\n    delay_rate: 0.5\n    delay_min_s: 0.5\n"
            "    delay_max_s: 1.5\n    delay_seed: 42\n")
    launch("kinematic_sim", params=write_params(tmp_path, node))
    events = collect_events(probe)
    probe.wait_for_publisher("mapf/events", WAIT)
    probe.spin_until(lambda: len(named(events, "robot_delayed")) >= 10, WAIT, "10 holds")
    heard = named(events, "robot_delayed")[:10]
    assert {e["cause"] for e in heard} == {"random"}

    model, expected = DelayModel(2, DelaySpec(0.5, 0.5, 1.5), seed=42), []
    while len(expected) < 400:
        expected += model.advance(0.1)
    names = ("limo1", "limo2")
    runs = [k for k in range(len(expected) - 10)
            if all(names[h.robot] == e["robot"] and h.duration == pytest.approx(e["duration_s"], abs=1e-12)
                   for h, e in zip(expected[k:k + 10], heard))]
    assert len(runs) == 1, "the holds heard are no run of the seed's timeline"
    run = expected[runs[0]:runs[0] + 10]
    for h, e in zip(run, heard):
        assert e["stamp"] - heard[0]["stamp"] == pytest.approx(h.start - run[0].start, abs=1e-6)
        assert e["until"] - e["stamp"] == pytest.approx(h.duration, abs=1e-6)
    probe.spin_until(lambda: len(named(events, "robot_released")) >= 12, WAIT, "the releases")
    for e in heard:
        [r] = [r for r in named(events, "robot_released", robot=e["robot"])
               if r["duration_s"] == e["duration_s"]]
        ticks = round((r["stamp"] - e["stamp"]) / 0.1, 3)  # stamps near 1.8e9 s: float64 keeps ~1e-7 s
        assert ticks == int(ticks) and ticks * 0.1 >= e["duration_s"] - 1e-9 and (ticks - 1) * 0.1 < e["duration_s"]


def test_live_delay_parameters_take_effect(launch, probe, tmp_path):
    """Set while running (speedup 1: /parameter_events stamps are simulated time): every hold that starts after
    the change of delay_min_s / delay_max_s lasts the new range, none starts after delay_rate 0, and a minimum above
    the maximum is refused naming the parameter."""
    node = "    rate_hz: 50.0\n    delay_rate: 2.0\n    delay_min_s: 0.3\n    delay_max_s: 0.3\n"
    sim = launch("kinematic_sim", params=write_params(tmp_path, node))
    from geometry_msgs.msg import PoseStamped
    from llm_nar_ros.nodes.common import SENSOR_QOS

    events, seen = collect_events(probe), param_stamps(probe)
    poses = probe.collect(PoseStamped, "sim/limo1/pose", SENSOR_QOS)
    probe.wait_for_publisher("mapf/events", WAIT)
    probe.spin_until(lambda: len(named(events, "robot_delayed", duration_s=0.3)) >= 3, WAIT, "holds of 0.3 s")

    [result] = probe.set_parameters("/kinematic_sim", delay_min_s=0.8)
    assert not result.successful and "parameter 'delay_min_s'" in result.reason, result.reason
    for name in ("delay_max_s", "delay_min_s"):
        [result] = probe.set_parameters("/kinematic_sim", **{name: 0.8})
        assert result.successful, result.reason
    t_range = changed_at(probe, seen, "delay_min_s")
    probe.spin_until(lambda: len([e for e in named(events, "robot_delayed") if e["stamp"] > t_range]) >= 3, WAIT,
                     "3 holds after the change")
    assert {e["duration_s"] for e in named(events, "robot_delayed") if e["stamp"] > t_range} == {0.8}

    [result] = probe.set_parameters("/kinematic_sim", delay_rate=0.0)
    assert result.successful, result.reason
    t_off = changed_at(probe, seen, "delay_rate")
    # 3 simulated seconds on (at 2 holds per robot-second before), a hold by hand: the events come in order from
    # one publisher, so every random hold drawn before it has been heard by the time it is
    probe.spin_until(lambda: poses and stamp_s(poses[-1]) > t_off + 3.0, WAIT, "3 s after delay_rate 0")
    [result] = probe.set_parameters("/kinematic_sim", hold_robot="limo2:0.1")
    assert result.successful, result.reason
    probe.spin_until(lambda: named(events, "robot_delayed", cause="hand"), WAIT, "the hold by hand")
    assert named(events, "robot_delayed", cause="hand")[0]["stamp"] > t_off + 3.0
    assert not [e for e in named(events, "robot_delayed", cause="random") if e["stamp"] > t_off]
    assert sim.proc.poll() is None


def test_speed_factors_slow_one_robot_and_change_live(launch, probe, tmp_path):
    """speed_factors [1.0, 0.5] with max_speed 0.4: limo2 tops out at 0.2 m/s while limo1 goes 0.4 (by the
    stamps); set to [0.25] live, both go 0.1; a list of the wrong length or a factor 0 is refused."""
    node = "    rate_hz: 50.0\n    max_speed: 0.4\n    speed_factors: [1.0, 0.5]\n"
    sim = launch("kinematic_sim", params=write_params(tmp_path, node))
    seen = param_stamps(probe)
    poses = drive_both(probe, 0.4)
    probe.spin_until(lambda: poses["limo1"] and poses["limo1"][-1].pose.position.x > 0.3, WAIT, "limo1 to move")
    t0 = stamp_s(poses["limo1"][-1])
    probe.spin_until(lambda: stamp_s(poses["limo2"][-1]) > t0 + 2.0, WAIT, "2 s of motion")
    assert speed_between(poses["limo1"], t0 + 0.7, t0 + 2.0) == pytest.approx(0.4, abs=0.02)
    assert speed_between(poses["limo2"], t0 + 0.7, t0 + 2.0) == pytest.approx(0.2, abs=0.02)

    [result] = probe.set_parameters("/kinematic_sim", speed_factors=[0.25])
    assert result.successful, result.reason
    t_set = changed_at(probe, seen, "speed_factors")
    probe.spin_until(lambda: min(stamp_s(p[-1]) for p in poses.values()) > t_set + 2.0, WAIT, "2 s after the set")
    for robot in ("limo1", "limo2"):
        assert speed_between(poses[robot], t_set + 0.7, t_set + 2.0) == pytest.approx(0.1, abs=0.02), robot
    for bad, why in (([1.0, 1.0, 1.0], "one factor per robot"), ([0.0], "(0, 10]")):
        [result] = probe.set_parameters("/kinematic_sim", speed_factors=bad)
        assert not result.successful and "parameter 'speed_factors'" in result.reason and why in result.reason, (
            bad, result.reason)
    assert sim.proc.poll() is None
