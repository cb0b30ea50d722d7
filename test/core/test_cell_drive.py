"""CellDrive: hand-computed commands (P gain, speed clip, accel clip, body rotation, yaw hold, arrival)."""

import math

import pytest

from llm_nar_ros.core.cell_drive import CellDrive, wrap, yaw_from_quaternion


def free_accel(**kw):
    return CellDrive(max_speed=kw.pop("max_speed", 0.3), max_accel=1000.0, arrival_tol=0.02, k_p=2.0, **kw)


def test_proportional_below_the_speed_limit():
    # error 0.05 m east, k_p 2 -> 0.1 m/s east; yaw 0 so the body frame is the world frame
    assert free_accel().command(0.0, 0.0, 0.0, 0.05, 0.0, 0.02) == pytest.approx((0.1, 0.0, 0.0))


def test_speed_limit_keeps_the_direction():
    # error (1, 1): k_p gives (2, 2), clipped to 0.3 m/s along the diagonal: 0.3 / sqrt(2) each
    vx, vy, wz = free_accel().command(0.0, 0.0, 0.0, 1.0, 1.0, 0.02)
    assert (vx, vy, wz) == pytest.approx((0.3 / math.sqrt(2), 0.3 / math.sqrt(2), 0.0))


def test_acceleration_limit_ramps_the_command():
    d = CellDrive(max_speed=0.3, max_accel=0.8, arrival_tol=0.02, k_p=2.0)
    # 0.8 m/s^2 x 0.02 s = 0.016 m/s per period, up to 0.3
    assert d.command(0.0, 0.0, 0.0, 1.0, 0.0, 0.02) == pytest.approx((0.016, 0.0, 0.0))
    assert d.command(0.0, 0.0, 0.0, 1.0, 0.0, 0.02) == pytest.approx((0.032, 0.0, 0.0))
    for _ in range(30):
        vx, _, _ = d.command(0.0, 0.0, 0.0, 1.0, 0.0, 0.02)
    assert vx == pytest.approx(0.3)
    # braking is not: target now 0.05 m behind (desired -0.1): the eastward command drops at once, and the
    # reversal ramps up like any start (0.016 per period)
    assert d.command(0.0, 0.0, 0.0, -0.05, 0.0, 0.02)[0] == pytest.approx(-0.016)


def test_braking_is_immediate_and_a_turn_keeps_only_the_component_along_the_new_way():
    d = CellDrive(max_speed=0.3, max_accel=0.8, arrival_tol=0.02, k_p=2.0)
    for _ in range(40):
        d.command(0.0, 0.0, 0.0, 1.0, 0.0, 0.02)          # full speed east
    # near the target (0.05 m: k_p wants 0.1 m/s): 0.1 at once, not 0.3 - 0.016
    assert d.command(0.0, 0.0, 0.0, 0.05, 0.0, 0.02)[0] == pytest.approx(0.1)
    for _ in range(40):
        d.command(0.0, 0.0, 0.0, 1.0, 0.0, 0.02)
    # a turn north-east (45 deg): the eastward 0.3 keeps 0.3 cos 45 along the new way, the rest ramps
    vx, vy, _ = d.command(0.0, 0.0, 0.0, 1.0, 1.0, 0.02)
    keep = 0.3 * math.cos(math.pi / 4)
    assert math.hypot(vx, vy) == pytest.approx(keep + 0.016)
    assert vx == pytest.approx(vy)
    # a late control period (a starved loop: 0.5 s) may speed up by max_accel x 0.5 s
    d.reset()
    assert d.command(0.0, 0.0, 0.0, 1.0, 0.0, 0.5)[0] == pytest.approx(0.3)


def test_world_to_body_rotation_and_yaw_hold():
    # yaw +90 deg: world +x is body -y; yaw hold -2 * pi/2 = -pi, clipped to -1 rad/s
    vx, vy, wz = free_accel().command(0.0, 0.0, math.pi / 2, 0.05, 0.0, 0.02)
    assert (vx, vy, wz) == pytest.approx((0.0, -0.1, -1.0), abs=1e-12)
    # small yaw error 0.1 rad -> -0.2 rad/s; body x = cos(0.1) * 0.1, body y = -sin(0.1) * 0.1
    vx, vy, wz = free_accel().command(0.0, 0.0, 0.1, 0.05, 0.0, 0.02)
    assert (vx, vy, wz) == pytest.approx((math.cos(0.1) * 0.1, -math.sin(0.1) * 0.1, -0.2))


def test_arrival_gives_zero_and_forgets_the_ramp():
    d = CellDrive(max_speed=0.3, max_accel=0.8, arrival_tol=0.02, k_p=2.0)
    d.command(0.0, 0.0, 0.0, 1.0, 0.0, 0.02)
    assert d.command(0.99, 0.0, 0.3, 1.0, 0.0, 0.02) == (0.0, 0.0, 0.0)   # 0.01 m <= 0.02 m
    assert (d.vx, d.vy) == (0.0, 0.0)
    assert d.command(0.0, 0.0, 0.0, 1.0, 0.0, 0.02) == pytest.approx((0.016, 0.0, 0.0))


def test_quaternion_yaw():
    assert yaw_from_quaternion(math.sin(math.pi / 4), math.cos(math.pi / 4)) == pytest.approx(math.pi / 2)
    assert yaw_from_quaternion(0.0, 1.0) == 0.0
    assert yaw_from_quaternion(0.0, -1.0) == pytest.approx(0.0, abs=1e-12)  # q and -q are one rotation
    assert wrap(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


def test_a_lower_speed_limit_brakes_at_once_and_speeding_up_again_is_ramped():
    drive = CellDrive(max_speed=0.3, max_accel=1.0, arrival_tol=0.02, k_p=2.0)
    for _ in range(50):                                   # up to full speed east
        drive.command(0.0, 0.0, 0.0, 2.0, 0.0, 0.02)
    assert drive.command(0.0, 0.0, 0.0, 2.0, 0.0, 0.02)[0] == pytest.approx(0.3)
    assert drive.command(0.0, 0.0, 0.0, 2.0, 0.0, 0.02, speed_limit=0.1)[0] == pytest.approx(0.1)  # at once
    assert drive.command(0.0, 0.0, 0.0, 2.0, 0.0, 0.02, speed_limit=0.0)[0] == pytest.approx(0.0)
    assert drive.command(0.0, 0.0, 0.0, 2.0, 0.0, 0.02)[0] == pytest.approx(0.02)   # back up at max_accel


@pytest.mark.parametrize("period", [0.02, 0.25])
def test_a_starved_control_loop_still_stops_the_robot_in_its_target_cell(period):
    # The dispatcher's loop runs every `period` s of the simulator's 50 Hz, passing the nominal 0.02 s to the ramp
    # (as it did before it measured its period). With an accel-limited brake a late loop lowered the command by
    # 0.016 m/s per call while the robot ran on: 150 robots on a starved host ran a whole cell past their targets.
    from llm_nar_ros.core.mecanum import MecanumParams, MecanumRobot
    robot = MecanumRobot(MecanumParams(max_vx=0.3, max_vy=0.3, max_accel=0.8, cmd_timeout=0.3))
    drive = CellDrive(max_speed=0.3, max_accel=0.8, arrival_tol=0.02, k_p=2.0)
    target, t, h, next_call, furthest = 1.5, 0.0, 0.02, 0.0, 0.0   # three 0.5 m cells east
    while t < 20.0:
        if t >= next_call - 1e-9:
            s = robot.state
            robot.command(*drive.command(s.x, s.y, s.yaw, target, 0.0, 0.02), t)
            next_call += period
        t += h
        robot.step(h, t)
        furthest = max(furthest, robot.state.x)
    assert furthest < target + 0.25                      # never into the next cell
    assert abs(robot.state.x - target) < 0.05            # and it gets there
