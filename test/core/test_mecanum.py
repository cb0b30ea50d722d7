"""The mecanum model against hand-computed values."""

import math

import numpy as np
import pytest

from llm_nar_ros.core.mecanum import (MecanumParams, MecanumRobot, MecanumState, body_to_world,
                                      quaternion_to_yaw, yaw_to_quaternion)

BIG = 1e6  # a limit that never binds


def run(robot: MecanumRobot, seconds: float, dt: float, t0: float = 0.0, cmd=None) -> float:
    """Step ``robot`` for ``seconds``, re-sending ``cmd`` every step when given; return the end time."""
    t = t0
    for _ in range(int(round(seconds / dt))):
        t += dt
        if cmd is not None:
            robot.command(*cmd, now=t)
        robot.step(dt, t)
    return t


def free(tau=0.15, **kw) -> MecanumParams:
    base = dict(time_constant=tau, max_vx=BIG, max_vy=BIG, max_wz=BIG, max_accel=BIG, max_yaw_accel=BIG)
    base.update(kw)
    return MecanumParams(**base)


def test_step_response_reaches_one_minus_one_over_e_after_tau():
    robot = MecanumRobot(free(tau=0.2))
    run(robot, 0.2, 0.001, cmd=(0.3, 0.0, 0.0))
    assert robot.state.vx == pytest.approx(0.3 * (1 - math.exp(-1)), rel=1e-6)  # 0.18964
    # position of a first-order lag: v_c * (t - tau * (1 - e^{-t/tau})) = 0.3 * 0.2 / e
    assert robot.state.x == pytest.approx(0.3 * 0.2 * math.exp(-1), rel=1e-3)


def test_speed_limit_per_axis():
    robot = MecanumRobot(free(max_vx=0.5, max_vy=0.2, max_wz=1.0))
    run(robot, 3.0, 0.01, cmd=(2.0, -2.0, 5.0))
    assert robot.state.vx == pytest.approx(0.5, abs=1e-6)
    assert robot.state.vy == pytest.approx(-0.2, abs=1e-6)
    assert robot.state.wz == pytest.approx(1.0, abs=1e-6)
    assert abs(robot.state.vx) <= 0.5 and abs(robot.state.vy) <= 0.2


def test_accel_limit_makes_a_ramp():
    # tau 0 would jump to the command; the 1 m/s^2 limit turns it into a ramp: v = 0.1 after 0.1 s
    robot = MecanumRobot(free(tau=0.0, max_accel=1.0, max_vx=0.5))
    dt = 0.01
    previous = 0.0
    t = 0.0
    for _ in range(10):
        t += dt
        robot.command(0.5, 0.0, 0.0, now=t)
        robot.step(dt, t)
        assert robot.state.vx - previous <= 1.0 * dt + 1e-12
        previous = robot.state.vx
    assert robot.state.vx == pytest.approx(0.1)
    # a constant-acceleration ramp: x = a t^2 / 2 = 0.005 (the trapezoid rule is exact here)
    assert robot.state.x == pytest.approx(0.005)


def test_body_twist_rotated_into_world_frame():
    assert body_to_world(math.pi / 2, 1.0, 0.0) == pytest.approx((0.0, 1.0))
    assert body_to_world(math.pi / 2, 0.0, 1.0) == pytest.approx((-1.0, 0.0))
    # facing +y, a body 'left' (vy) command moves the robot along -x
    robot = MecanumRobot(free(tau=0.0), MecanumState(yaw=math.pi / 2))
    run(robot, 1.0, 0.01, cmd=(0.0, 0.2, 0.0))
    # tau 0: full speed after the first step, which moves at the mean speed 0.1: -(0.2 - 0.1 * 0.01)
    assert robot.state.x == pytest.approx(-0.199)
    assert robot.state.y == pytest.approx(0.0, abs=1e-12)
    assert robot.state.yaw == pytest.approx(math.pi / 2)


def test_turning_in_place_integrates_yaw():
    robot = MecanumRobot(free(tau=0.0))
    run(robot, 1.0, 0.01, cmd=(0.0, 0.0, 0.5))
    assert robot.state.yaw == pytest.approx(0.5 - 0.25 * 0.01)  # first step turns at the mean rate
    assert (robot.state.x, robot.state.y) == pytest.approx((0.0, 0.0))


def test_timeout_stops_the_robot():
    robot = MecanumRobot(free(tau=0.05, cmd_timeout=0.5))
    robot.command(0.4, 0.0, 0.0, now=0.0)
    t = run(robot, 0.5, 0.01)  # the command is exactly 0.5 s old: still in force
    assert robot.state.vx == pytest.approx(0.4, rel=1e-3)
    assert robot.active_command(t + 0.01) == (0.0, 0.0, 0.0)
    t = run(robot, 1.0, 0.01, t0=t)
    assert abs(robot.state.vx) < 1e-6
    x = robot.state.x
    run(robot, 1.0, 0.01, t0=t)
    assert robot.state.x == pytest.approx(x, abs=1e-6)


def test_held_robot_brakes_within_its_limits_ignores_commands_then_follows_them_again():
    robot = MecanumRobot(free(tau=0.0, max_accel=1.0))
    t = run(robot, 1.0, 0.01, cmd=(0.5, 0.0, 0.0))
    assert robot.state.vx == pytest.approx(0.5)
    robot.held = True
    speeds = []
    for _ in range(100):
        t += 0.01
        robot.command(0.5, 0.0, 0.0, now=t)   # still commanded: ignored while held
        robot.step(0.01, t)
        speeds.append(robot.state.vx)
    # braking at the acceleration limit (1 m/s^2): 0.5 s to rest, not at once
    assert speeds[9] == pytest.approx(0.4, abs=1e-9) and speeds[48] > 0.0 and speeds[60] == 0.0
    x = robot.state.x
    t = run(robot, 1.0, 0.01, t0=t, cmd=(0.5, 0.0, 0.0))
    assert robot.state.x == x
    robot.held = False
    run(robot, 1.0, 0.01, t0=t, cmd=(0.5, 0.0, 0.0))
    assert robot.state.vx == pytest.approx(0.5) and robot.state.x > x + 0.2


def test_never_commanded_robot_stays():
    robot = MecanumRobot(free())
    run(robot, 1.0, 0.02)
    assert (robot.state.x, robot.state.y, robot.state.yaw) == (0.0, 0.0, 0.0)


def test_non_finite_command_is_zero():
    robot = MecanumRobot(free(tau=0.0))
    robot.command(float("nan"), 0.1, float("inf"), now=0.0)
    robot.step(0.1, 0.1)
    assert robot.state.vx == 0.0 and robot.state.vy == 0.0 and robot.state.wz == 0.0


def test_noise_is_seeded_and_deterministic():
    def trajectory(seed):
        robot = MecanumRobot(free(noise_std=0.05), rng=np.random.default_rng(seed))
        run(robot, 0.5, 0.02, cmd=(0.2, 0.0, 0.0))
        return (robot.state.x, robot.state.y)

    assert trajectory(7) == trajectory(7)
    assert trajectory(7) != trajectory(8)
    quiet = MecanumRobot(free())
    run(quiet, 0.5, 0.02, cmd=(0.2, 0.0, 0.0))
    assert trajectory(7) != pytest.approx((quiet.state.x, quiet.state.y), abs=1e-6)


def test_quaternion_round_trip():
    for yaw in (-3.0, -1.0, 0.0, 0.7, 3.1):
        assert quaternion_to_yaw(*yaw_to_quaternion(yaw)) == pytest.approx(yaw)


def test_bad_params_rejected():
    with pytest.raises(ValueError, match="max_accel"):
        MecanumParams(max_accel=-1.0)
    with pytest.raises(ValueError, match="time_constant"):
        MecanumParams(time_constant=float("nan"))


def test_a_long_gap_in_small_steps_brakes_until_the_newest_command_came():
    # A starved simulator: the robot drove at 0.3 m/s, then nothing was simulated for 2 s, and the newest
    # command (the same twist) came only at the end of the gap. Stepped through the gap, the robot brakes until
    # that command came (none was in force) instead of driving on for the whole gap.
    params = MecanumParams(time_constant=0.15, max_vx=0.5, max_vy=0.5, max_accel=1.0, cmd_timeout=0.3)
    robot = MecanumRobot(params, MecanumState())
    for k in range(1, 51):   # 1 s at 0.3 m/s, 50 Hz
        robot.command(0.3, 0.0, 0.0, 0.02 * (k - 1))
        robot.step(0.02, 0.02 * k)
    x0 = robot.state.x
    robot.command(0.3, 0.0, 0.0, 3.0)           # processed at the end of the gap
    for k in range(1, 101):
        robot.step(0.02, 1.0 + 0.02 * k)
    assert robot.state.x - x0 < 0.1             # braked
    # The same gap in one step drives on at the command for the whole 2 s (what kinematic_sim did).
    one = MecanumRobot(params, MecanumState(vx=0.3))
    one.command(0.3, 0.0, 0.0, 3.0)
    one.step(2.0, 3.0)
    assert one.state.x > 0.5
