"""Drive one mecanum robot to a cell centre (no ROS here): pose in, body-frame twist out.

Proportional on the position error, the commanded world velocity limited in magnitude (``max_speed``, or a
lower ``speed_limit`` for one command), zero inside ``arrival_tol``, rotated into the body frame by the yaw,
and a proportional yaw hold at 0. Speeding up is limited in change per second (``max_accel``); slowing down is
not: the command drops at once to the part of the last one that the wanted velocity keeps (the base brakes at its
own limit). An accel-limited brake overshot whole cells when the control loop was starved: each late period
changed the command by only ``max_accel * dt`` of the nominal period while the robot ran on at the old speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


def yaw_from_quaternion(z: float, w: float) -> float:
    """Yaw of a planar orientation (rotation about z only): 2 atan2(z, w), wrapped to (-pi, pi]."""
    return wrap(2.0 * math.atan2(z, w))


def wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


@dataclass
class CellDrive:
    max_speed: float = 0.3
    max_accel: float = 0.8
    arrival_tol: float = 0.02
    k_p: float = 2.0
    k_yaw: float = 2.0
    max_yaw_rate: float = 1.0
    vx: float = field(default=0.0, init=False)  # last commanded world-frame velocity (the accel limit's memory)
    vy: float = field(default=0.0, init=False)

    def reset(self) -> None:
        """Forget the last command (after a stop): the next one ramps up from zero again."""
        self.vx = self.vy = 0.0

    def arrived(self, x: float, y: float, tx: float, ty: float) -> bool:
        return math.hypot(tx - x, ty - y) <= self.arrival_tol

    def command(self, x: float, y: float, yaw: float, tx: float, ty: float, dt: float,
                speed_limit: float | None = None) -> tuple[float, float, float]:
        """Body-frame (linear.x, linear.y, angular.z) toward (tx, ty) for a control period of ``dt`` s, no
        faster than ``speed_limit`` (m/s) when given."""
        if self.arrived(x, y, tx, ty):
            self.reset()
            return 0.0, 0.0, 0.0
        cap = self.max_speed if speed_limit is None else max(0.0, min(self.max_speed, speed_limit))
        ex, ey = tx - x, ty - y
        wx, wy = self.k_p * ex, self.k_p * ey
        speed = math.hypot(wx, wy)
        if speed > cap:
            wx, wy = wx * cap / speed, wy * cap / speed
            speed = cap
        # Braking is immediate: keep only the last command's component along the wanted velocity, no faster than
        # it (a reversal or a turn drops the rest); the ramp below then only ever speeds up.
        along = 0.0 if speed == 0.0 else (self.vx * wx + self.vy * wy) / speed
        along = min(max(along, 0.0), speed)
        self.vx, self.vy = (0.0, 0.0) if speed == 0.0 else (wx * along / speed, wy * along / speed)
        dvx, dvy = wx - self.vx, wy - self.vy
        dv, dv_max = math.hypot(dvx, dvy), self.max_accel * max(dt, 0.0)
        if dv > dv_max:
            dvx, dvy = dvx * dv_max / dv, dvy * dv_max / dv
        self.vx, self.vy = self.vx + dvx, self.vy + dvy
        c, s = math.cos(yaw), math.sin(yaw)
        bx, by = c * self.vx + s * self.vy, -s * self.vx + c * self.vy
        wz = max(-self.max_yaw_rate, min(self.max_yaw_rate, -self.k_yaw * wrap(yaw)))
        return bx, by, wz
