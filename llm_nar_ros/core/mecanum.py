"""A LIMO-style mecanum base: body-frame twist commands integrated into a map-frame pose.

Pure Python and numpy (no rclpy), so the simulator node stays a thin message converter and the model
is unit-tested on its own.

Model, per axis ``a`` in (vx forward, vy left, wz counter-clockwise), each step of length ``dt``:

1. the command is the last one given, or zero when it is older than ``cmd_timeout`` (a stale
   ``cmd_vel`` must stop the robot, like the real base's watchdog);
2. the command is clipped to the axis speed limit;
3. the velocity follows a first-order step response toward it, discretised exactly
   (``v += (cmd - v) * (1 - exp(-dt / tau))``), so the response does not depend on ``dt``;
4. that change is clipped to the axis acceleration limit times ``dt``;
5. the realised velocity is the mean of the velocities at both ends of the step plus optional
   Gaussian noise (seeded generator);
6. the pose integrates the realised velocity rotated into the map frame, ``R(yaw) @ (vx, vy)``,
   using the yaw at the middle of the step (exact for straight lines, second order on arcs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .errors import ConfigError


@dataclass(frozen=True)
class MecanumParams:
    """Limits and dynamics of one robot. Speeds in m/s and rad/s, accelerations per second."""

    time_constant: float = 0.15    # tau of the first-order velocity response, s (0: instantaneous)
    max_vx: float = 0.5
    max_vy: float = 0.5
    max_wz: float = 1.0
    max_accel: float = 1.0         # linear, per axis, m/s^2
    max_yaw_accel: float = 2.0     # rad/s^2
    noise_std: float = 0.0         # std of Gaussian noise added to the realised linear velocity, m/s
    yaw_noise_std: float = 0.0     # the same for wz, rad/s
    cmd_timeout: float = 0.3       # a command older than this (s) counts as zero (the robot's watchdog)

    def __post_init__(self) -> None:
        for name in ("time_constant", "max_vx", "max_vy", "max_wz", "max_accel", "max_yaw_accel",
                     "noise_std", "yaw_noise_std", "cmd_timeout"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"MecanumParams.{name} must be a finite number >= 0, got {value!r}")


@dataclass
class MecanumState:
    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    vx: float = 0.0   # body frame, noise-free internal velocity
    vy: float = 0.0
    wz: float = 0.0


def body_to_world(yaw: float, vx: float, vy: float) -> tuple[float, float]:
    """Rotate a body-frame planar velocity into the map frame: ``R(yaw) @ (vx, vy)``."""
    c, s = math.cos(yaw), math.sin(yaw)
    return (c * vx - s * vy, s * vx + c * vy)


def wrap_angle(a: float) -> float:
    """Angle in [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass
class MecanumRobot:
    """One simulated robot. Call ``command(...)`` when a twist arrives, ``step(dt, now)`` each tick."""

    params: MecanumParams = field(default_factory=MecanumParams)
    state: MecanumState = field(default_factory=MecanumState)
    rng: Optional[np.random.Generator] = None
    # last command and the time (same clock as ``now`` in step) it was given; None: never commanded
    _cmd: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), init=False)
    _cmd_time: Optional[float] = field(default=None, init=False)
    # the velocity actually used in the last step (with noise), body frame
    realised: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), init=False)
    # held back (core/delays.py): commands are kept but not acted on, the robot brakes to rest within its
    # limits as if something stood in front of it; once released it follows its newest fresh command again
    held: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        if self.rng is None:
            self.rng = np.random.default_rng(0)

    def command(self, vx: float, vy: float, wz: float, now: float) -> None:
        """Set the body twist command received at time ``now``; non-finite values are treated as zero."""
        values = (vx, vy, wz)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            values = (0.0, 0.0, 0.0)
        self._cmd = (float(values[0]), float(values[1]), float(values[2]))
        self._cmd_time = float(now)

    def active_command(self, now: float) -> tuple[float, float, float]:
        """The command in force at ``now``: zero when held, when none was given or it is older than
        ``cmd_timeout``."""
        if self.held or self._cmd_time is None or now < self._cmd_time - 1e-9:
            return (0.0, 0.0, 0.0)   # held, never commanded, or before the newest command came (see KinematicSim)
        if now - self._cmd_time > self.params.cmd_timeout + 1e-9:  # float sums of dt
            return (0.0, 0.0, 0.0)
        return self._cmd

    def step(self, dt: float, now: float) -> MecanumState:
        """Advance by ``dt`` seconds; ``now`` (end of the step) decides whether the command is stale."""
        if not dt > 0:
            return self.state
        p, s = self.params, self.state
        cmd = self.active_command(now)
        limits = ((p.max_vx, p.max_accel), (p.max_vy, p.max_accel), (p.max_wz, p.max_yaw_accel))
        gain = 1.0 if p.time_constant <= 0 else -math.expm1(-dt / p.time_constant)
        new = []
        for v, c, (vmax, amax) in zip((s.vx, s.vy, s.wz), cmd, limits):
            c = min(max(c, -vmax), vmax)
            dv = (c - v) * gain
            dv = min(max(dv, -amax * dt), amax * dt)
            new.append(min(max(v + dv, -vmax), vmax))
        # the pose moves with the mean of the velocities at both ends of the step (trapezoid rule):
        # using only the new one would lead the exact first-order trajectory by v * dt / 2
        rvx, rvy, rwz = (0.5 * (a + b) for a, b in zip((s.vx, s.vy, s.wz), new))
        s.vx, s.vy, s.wz = new
        if p.noise_std > 0:
            rvx += float(self.rng.normal(0.0, p.noise_std))
            rvy += float(self.rng.normal(0.0, p.noise_std))
        if p.yaw_noise_std > 0:
            rwz += float(self.rng.normal(0.0, p.yaw_noise_std))
        self.realised = (rvx, rvy, rwz)
        wx, wy = body_to_world(s.yaw + 0.5 * rwz * dt, rvx, rvy)
        s.x += wx * dt
        s.y += wy * dt
        s.yaw = wrap_angle(s.yaw + rwz * dt)
        return s


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` about +z."""
    return (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
