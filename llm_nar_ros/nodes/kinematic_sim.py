"""kinematic_sim: every robot of the fleet as a mecanum model (core/mecanum.py), driven by cmd_vel.

Subscribes ``<robot>/cmd_vel`` (geometry_msgs/Twist, reliable, only the newest kept) and publishes the true
poses at ``rate_hz`` (frame "map", sensor QoS): on ``sim/<robot>/pose`` (geometry_msgs/PoseStamped), or with the
fleet's ``pose_topics: fleet`` as one geometry_msgs/PoseArray per tick on ``sim/poses`` (nodes/pose_topics.py).
Robots start at the centres of their start cells with yaw 0.

Time: this node is the clock source and never follows ``/clock`` itself (use_sim_time on it is ignored,
with a warning). With ``speedup == 1`` simulated time is the system clock. With any other ``speedup`` it
owns simulated time: it starts at the wall time of start-up and every tick of a wall-clock timer at
``rate_hz`` advances it by ``speedup / rate_hz``; it is published on ``/clock`` so the other nodes run with
use_sim_time:=true. Pose stamps and the cmd_vel timeout are in simulated time.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, Twist
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from ..core.mecanum import MecanumParams, MecanumRobot, MecanumState, yaw_to_quaternion
from .common import COMMAND_QOS, Throttled, declare, declare_fleet, run, spin_events
from .pose_topics import PosePublisher

CLOCK_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)  # matches best-effort /clock readers


class KinematicSim(Node):
    def __init__(self) -> None:
        super().__init__("kinematic_sim")
        self.fleet = declare_fleet(self)
        self.rate_hz = declare(self, "rate_hz", 50.0, "simulation and pose publishing rate, Hz (wall clock)",
                               low=0.1, high=1000.0)
        # The motion limits, noise and timeout change at run time (`ros2 param set /kinematic_sim max_speed 0.1`):
        # every robot's model gets the new value at its next tick. Rate, speedup and seed are fixed.
        limit = lambda field: (lambda v: self._set_model(**{field: v}))  # noqa: E731
        tau = declare(self, "time_constant", 0.15, "first-order velocity response time constant, s",
                      low=0.0, high=10.0, live=limit("time_constant"))
        max_speed = declare(self, "max_speed", 0.5, "speed limit per linear axis (vx, vy), m/s", low=0.0, high=10.0,
                            live=lambda v: self._set_model(max_vx=v, max_vy=v))
        max_accel = declare(self, "max_accel", 1.0, "acceleration limit per linear axis, m/s^2", low=0.0, high=100.0,
                            live=lambda v: self._set_model(max_accel=v, max_yaw_accel=2.0 * v))
        max_yaw_rate = declare(self, "max_yaw_rate", 1.0, "yaw rate limit, rad/s", low=0.0, high=20.0,
                               live=limit("max_wz"))
        noise_std = declare(self, "noise_std", 0.0, "std of Gaussian noise on the realised linear velocity, m/s",
                            low=0.0, high=1.0, live=limit("noise_std"))
        cmd_timeout = declare(self, "cmd_timeout", 0.3, "a cmd_vel older than this (simulated s) counts as zero",
                              low=0.0, high=60.0, live=limit("cmd_timeout"))
        self.speedup = declare(self, "speedup", 1.0, "simulated seconds per wall second; != 1 publishes /clock",
                               low=0.01, high=100.0)
        seed = declare(self, "seed", 0, "seed of the velocity noise", low=0, high=2**31 - 1)

        if self.get_parameter("use_sim_time").value:
            # Following /clock would make this node wait for itself: it is the clock source.
            self.get_logger().warning("use_sim_time is true on kinematic_sim: ignored, this node is the clock source")
        params = MecanumParams(time_constant=tau, max_vx=max_speed, max_vy=max_speed, max_wz=max_yaw_rate,
                               max_accel=max_accel, max_yaw_accel=2.0 * max_accel, noise_std=noise_std,
                               cmd_timeout=cmd_timeout)
        rng = np.random.default_rng(seed)  # one stream for the fleet, robots in config order: reproducible
        grid = self.fleet.grid
        self.robots: dict[str, MecanumRobot] = {}
        self.pose_pub = PosePublisher(self, self.fleet, "sim")
        self.bad_cmd = Throttled(self)
        for name, start in zip(self.fleet.robots, self.fleet.starts):
            x, y = grid.cell_centre(start)
            self.robots[name] = MecanumRobot(params, MecanumState(x=x, y=y, yaw=0.0), rng=rng)
            self.create_subscription(Twist, f"{name}/cmd_vel", lambda msg, n=name: self.on_cmd(n, msg), COMMAND_QOS)

        self.wall = Clock(clock_type=ClockType.SYSTEM_TIME)
        self.owns_time = self.speedup != 1.0
        self.clock_pub = self.create_publisher(ClockMsg, "/clock", CLOCK_QOS) if self.owns_time else None
        self.sim_ns = self.wall.now().nanoseconds
        self.tick_ns = int(round(1e9 * self.speedup / self.rate_hz))
        # A steady wall-clock timer: never driven by /clock, whatever use_sim_time says.
        self.create_timer(1.0 / self.rate_hz, self.on_tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"simulating {len(self.robots)} robots at {self.rate_hz} Hz, speedup {self.speedup}, seed {seed}"
            + (", publishing /clock" if self.owns_time else ""))

    def _set_model(self, **changes) -> None:
        """A live parameter change: the same new limits for every robot (MecanumParams checks them)."""
        for robot in self.robots.values():
            robot.params = replace(robot.params, **changes)

    def now_s(self) -> float:
        return self.sim_ns * 1e-9

    def on_cmd(self, name: str, msg: Twist) -> None:
        vx, vy, wz = msg.linear.x, msg.linear.y, msg.angular.z
        if not all(math.isfinite(v) for v in (vx, vy, wz)):
            self.bad_cmd.warn(f"{name}/cmd_vel: non-finite twist ({vx}, {vy}, {wz}) treated as zero")
            vx = vy = wz = 0.0
        self.robots[name].command(vx, vy, wz, self.now_s())

    def on_tick(self) -> None:
        previous = self.sim_ns
        if self.owns_time:
            self.sim_ns += self.tick_ns
        else:
            self.sim_ns = max(self.sim_ns, self.wall.now().nanoseconds)  # never backwards if the clock steps
        dt = (self.sim_ns - previous) * 1e-9
        stamp = self._stamp()
        if self.clock_pub is not None:
            self.clock_pub.publish(ClockMsg(clock=stamp))
        poses = []
        for robot in self.robots.values():
            s = robot.step(dt, self.now_s())
            pose = Pose()
            pose.position.x, pose.position.y = s.x, s.y
            o = pose.orientation
            o.x, o.y, o.z, o.w = yaw_to_quaternion(s.yaw)
            poses.append(pose)
        self.pose_pub.publish(stamp, poses)

    def _stamp(self) -> Time:
        return Time(sec=self.sim_ns // 1_000_000_000, nanosec=self.sim_ns % 1_000_000_000)


def main(args=None) -> int:
    raise SystemExit(run(KinematicSim, args, body=spin_events))


if __name__ == "__main__":
    main()
