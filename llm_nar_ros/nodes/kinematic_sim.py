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

Delays (core/delays.py, LoRR's delayConfig): every tick each robot that is not held starts a hold with
probability ``1 - exp(-delay_rate * dt)``, lasting ``delay_min_s..delay_max_s`` simulated seconds; ``hold_robot``
("limo3:5.0") holds one by hand. A held robot ignores its cmd_vel and brakes to rest within its limits, as if
something stood in front of it, until released. Every hold and release goes out on ``mapf/events``
(``robot_delayed`` / ``robot_released``), the truth for tests and benchmarks. With ``speedup != 1`` every tick
is the same length, so the holds follow the seed's timeline exactly. ``speed_factors`` scales each robot's
speed limit, for an uneven fleet.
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
from std_msgs.msg import String

from ..core.delays import DelayModel, DelaySpec, Hold, parse_hand_hold
from ..core.errors import ConfigError
from ..core.mecanum import MecanumParams, MecanumRobot, MecanumState, yaw_to_quaternion
from .common import (COMMAND_QOS, EVENTS_QOS, Throttled, declare, declare_fleet, params_source, run,
                     spin_events, to_json_msg)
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
        delays = self._declare_delays()

        if self.get_parameter("use_sim_time").value:
            # Following /clock would make this node wait for itself: it is the clock source.
            self.get_logger().warning("use_sim_time is true on kinematic_sim: ignored, this node is the clock source")
        # the fleet's limits; each robot's speed limit is scaled by its factor (_set_model)
        self.params = MecanumParams(time_constant=tau, max_vx=max_speed, max_vy=max_speed, max_wz=max_yaw_rate,
                                    max_accel=max_accel, max_yaw_accel=2.0 * max_accel, noise_std=noise_std,
                                    cmd_timeout=cmd_timeout)
        rng = np.random.default_rng(seed)  # one stream for the fleet, robots in config order: reproducible
        grid = self.fleet.grid
        self.robots: dict[str, MecanumRobot] = {}
        self.pose_pub = PosePublisher(self, self.fleet, "sim")
        self.bad_cmd = Throttled(self)
        for name, start in zip(self.fleet.robots, self.fleet.starts):
            x, y = grid.cell_centre(start)
            self.robots[name] = MecanumRobot(self.params, MecanumState(x=x, y=y, yaw=0.0), rng=rng)
            self.create_subscription(Twist, f"{name}/cmd_vel", lambda msg, n=name: self.on_cmd(n, msg), COMMAND_QOS)
        self.events = self.create_publisher(String, "mapf/events", EVENTS_QOS)
        self.delays = DelayModel(len(self.robots), delays["spec"], delays["seed"], delays["speed"])
        self._set_model()

        self.wall = Clock(clock_type=ClockType.SYSTEM_TIME)
        self.owns_time = self.speedup != 1.0
        self.clock_pub = self.create_publisher(ClockMsg, "/clock", CLOCK_QOS) if self.owns_time else None
        self.sim_ns = self.wall.now().nanoseconds
        self.start_ns = self.sim_ns  # the delay model's time 0
        self.tick_ns = int(round(1e9 * self.speedup / self.rate_hz))
        # A steady wall-clock timer: never driven by /clock, whatever use_sim_time says.
        self.create_timer(1.0 / self.rate_hz, self.on_tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"simulating {len(self.robots)} robots at {self.rate_hz} Hz, speedup {self.speedup}, seed {seed}"
            + (", publishing /clock" if self.owns_time else "")
            + (f"; delays {self.delays.spec.rate}/s of {self.delays.spec.lo}..{self.delays.spec.hi} s, seed "
               f"{self.delays.seed}" if not self.delays.spec.none else ""))
        if delays["hold"]:
            self._hold_by_hand(delays["hold"])

    def _declare_delays(self) -> dict:
        """The delay and speed-factor parameters, checked together (a ConfigError names the parameter)."""
        rate = declare(self, "delay_rate", 0.0, "probability per robot per simulated second that a hold starts "
                       "(0: no delays)", low=0.0, high=10.0, live=lambda v: self._set_delays(rate=v))
        lo = declare(self, "delay_min_s", 2.0, "shortest hold, simulated s", low=0.001, high=3600.0,
                     live=lambda v: self._set_delays(lo=v))
        hi = declare(self, "delay_max_s", 10.0, "longest hold, simulated s (>= delay_min_s)", low=0.001, high=3600.0,
                     live=lambda v: self._set_delays(hi=v))
        seed = declare(self, "delay_seed", 0, "seed of the delays (their own stream: the same holds whatever the "
                       "velocity noise)", low=0, high=2**31 - 1)
        speed = declare(self, "speed_factors", [1.0], "speed limit factor per robot, in `robots` order (one value: "
                        "every robot)", live=self._set_speed_factors)
        hold = declare(self, "hold_robot", "", "'<robot>:<seconds>' holds that robot now, by hand, on every set "
                       "('' none)", live=self._hold_by_hand)
        checks = {"delay_max_s": lambda: DelaySpec(rate, lo, hi) if lo <= hi else _below(hi, lo),
                  "speed_factors": lambda: self._factors(speed),
                  "hold_robot": lambda: parse_hand_hold(hold, self.fleet.robots)}
        found = {}
        for name, check in checks.items():
            try:
                found[name] = check()
            except ConfigError as exc:
                raise ConfigError(f"{params_source(self)}: parameter '{name}': {exc}") from None
        return {"spec": found["delay_max_s"], "seed": seed, "speed": found["speed_factors"], "hold": hold}

    def _factors(self, values) -> list[float]:
        """One factor per robot from the parameter's value (one value: every robot); a ConfigError says why."""
        n = len(self.fleet.robots)
        values = list(values or [])
        if len(values) not in (1, n):
            raise ConfigError(f"needs one factor per robot ({n}) or one for all, got {len(values)}")
        if not all(math.isfinite(v) and 0.0 < v <= 10.0 for v in values):
            raise ConfigError(f"factors must be in (0, 10], got {values}")
        return values * n if len(values) == 1 else values

    def _set_delays(self, **changes) -> None:
        """A live delay parameter: from the next tick on, for holds that start then (running holds keep theirs)."""
        lo, hi = changes.get("lo", self.delays.spec.lo), changes.get("hi", self.delays.spec.hi)
        if not lo <= hi:  # rate, lo and hi are each in range: only their order can be wrong
            _below(hi, lo)
        self.delays.spec = replace(self.delays.spec, **changes)

    def _set_speed_factors(self, values) -> None:
        self.delays.speed = self._factors(values)
        self._set_model()

    def _set_model(self, **changes) -> None:
        """A live parameter change (MecanumParams checks it): the fleet's limits, each robot's speed limit scaled
        by its factor."""
        self.params = replace(self.params, **changes)
        for robot, factor in zip(self.robots.values(), self.delays.speed):
            robot.params = replace(self.params, max_vx=self.params.max_vx * factor,
                                   max_vy=self.params.max_vy * factor)

    def _hold_by_hand(self, text: str) -> None:
        """``hold_robot``: hold one robot now (a ConfigError refuses the set, naming what is wrong)."""
        request = parse_hand_hold(text, self.fleet.robots)
        if request is not None:
            self._publish_hold(self.delays.hold(request.robot, request.duration))

    def _publish_hold(self, hold: Hold) -> None:
        name = self.fleet.robots[hold.robot]
        until = self._sim_s(hold.end)
        self._event("robot_delayed", name, hold, self._sim_s(hold.start), until=until,
                    detail=f"{name} held {hold.duration:.2f} s ({hold.cause}) until {until:.2f}")

    def _sim_s(self, model_s: float) -> float:
        """Simulated time of a time of the delay model (0 at start-up)."""
        return self.start_ns * 1e-9 + model_s

    def _event(self, event: str, name: str, hold: Hold, stamp: float, **extra) -> None:
        self.events.publish(to_json_msg({"event": event, "episode": "", "step": 0, "stamp": stamp,
                                         "source": "kinematic_sim", "robot": name, "robots": [name],
                                         "cause": hold.cause, "duration_s": hold.duration, **extra}))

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
        self._advance_delays(dt)
        stamp = self._stamp()
        if self.clock_pub is not None:
            self.clock_pub.publish(ClockMsg(clock=stamp))
        # Following the wall clock (speedup 1), a starved process sees long ticks: integrated in one step, a robot
        # went on at its newest command for the whole gap and jumped up to a cell (150 robots on a busy host). In
        # steps of the nominal tick, it goes without a command until the newest one came, and brakes meanwhile.
        n = max(1, math.ceil(dt * self.rate_hz / self.speedup - 1e-6))
        h, start = dt / n, previous * 1e-9
        poses = []
        for robot in self.robots.values():
            for k in range(1, n):
                robot.step(h, start + k * h)
            s = robot.step(h, self.now_s())
            pose = Pose()
            pose.position.x, pose.position.y = s.x, s.y
            o = pose.orientation
            o.x, o.y, o.z, o.w = yaw_to_quaternion(s.yaw)
            poses.append(pose)
        self.pose_pub.publish(stamp, poses)

    def _advance_delays(self, dt: float) -> None:
        """The delay model over this tick: releases and new holds published, each robot's held flag set."""
        free_from = self._sim_s(self.delays.now)  # the tick's start: released robots move from there
        started = self.delays.advance(dt)
        for hold in self.delays.released:
            name = self.fleet.robots[hold.robot]
            self._event("robot_released", name, hold, free_from,
                        detail=f"{name} released after {hold.duration:.2f} s ({hold.cause})")
        for hold in started:
            self._publish_hold(hold)
        for i, robot in enumerate(self.robots.values()):
            robot.held = self.delays.held(i)

    def _stamp(self) -> Time:
        return Time(sec=self.sim_ns // 1_000_000_000, nanosec=self.sim_ns % 1_000_000_000)


def _below(hi: float, lo: float):
    raise ConfigError(f"delay_max_s {hi} is below delay_min_s {lo}")


def main(args=None) -> int:
    raise SystemExit(run(KinematicSim, args, body=spin_events))


if __name__ == "__main__":
    main()
