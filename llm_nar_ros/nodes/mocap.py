"""mocap: a motion-capture stand-in (like a Nokov / VRPN bridge) between the truth and the fleet.

Publishes ``mocap/<robot>/pose`` (geometry_msgs/PoseStamped, frame "map", sensor QoS) for every robot
of the fleet config.

- ``source: sim`` (default): reads ``<input_prefix>/<robot>/pose`` (default prefix "sim", the truth of
  kinematic_sim) and degrades it like a real system: a sample becomes visible ``latency_s`` after its header
  stamp (its capture time; node time, so it follows /clock under use_sim_time). The latency is not counted
  from the sample's arrival: that would shorten it by however late this process saw the /clock tick of the
  capture (on a busy machine a pose often arrives before that tick). A timer at ``rate_hz`` publishes the
  newest visible sample, dropping it with probability ``dropout_prob`` and adding Gaussian noise of
  ``noise_std`` metres to x and y. A sample is published at most once (a faster timer does not repeat
  it: consumers that differentiate poses never see dt = 0) and keeps its original stamp (capture time).
- With the fleet's ``pose_topics: fleet`` (source sim) it reads ``<input_prefix>/poses`` and publishes
  ``mocap/poses`` (geometry_msgs/PoseArray, nodes/pose_topics.py): the same latency and noise per frame; a
  dropped robot's entry is NaN (untracked) in its frame. A frame is published whenever any robot is seen.
- ``source: external``: relays ``<input_prefix>/<robot>/pose`` (default prefix "vrpn") unchanged, as it
  arrives, with the frame set to "map" (the external world frame is taken to be the map frame).

A motion-capture bridge that already publishes one PoseArray per frame needs no relay: remap its topic to
``mocap/poses``. All topic names are relative, so ``__ns`` and remapping work.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from geometry_msgs.msg import PoseArray, PoseStamped
from rclpy.node import Node

from ..core.errors import ConfigError
from .common import SENSOR_QOS, declare, declare_fleet, params_source, run, spin_events
from .pose_topics import FLEET_TOPIC, FRAME_ID, untracked_pose

MAX_BUFFER = 100_000  # samples held per robot while they wait out the latency


class Mocap(Node):
    def __init__(self) -> None:
        super().__init__("mocap")
        self.fleet = declare_fleet(self)
        self.source = declare(self, "source", "sim", "'sim': degrade the simulator's truth; 'external': relay a "
                              "real motion-capture bridge unchanged", choices=("sim", "external"))
        prefix = declare(self, "input_prefix", "vrpn" if self.source == "external" else "sim",
                         "input topics are <input_prefix>/<robot>/pose (default 'sim', or 'vrpn' for external)")
        self.rate_hz = declare(self, "rate_hz", 100.0, "publishing rate in node time, Hz (source sim)",
                               low=0.1, high=1000.0)
        # The degradation changes at run time (`ros2 param set /mocap latency_s 1.0`): faults are injected that
        # way (bench/faults.py). Source, prefix, rate and seed are fixed.
        self.noise_std = declare(self, "noise_std", 0.0, "std of Gaussian noise on x and y, m (source sim)",
                                 low=0.0, high=1.0, live=True)
        self._set_latency(declare(self, "latency_s", 0.0, "delay of every sample after its stamp, in node time, "
                                  "s (source sim)", low=0.0, high=10.0, live=self._set_latency))
        self.dropout_prob = declare(self, "dropout_prob", 0.0, "probability that a sample is not published "
                                    "(source sim)", low=0.0, high=1.0, live=True)
        self._set_dropout_robots(declare(self, "dropout_robots", [""], "robots the dropouts apply to (empty: "
                                         "every robot)", live=self._set_dropout_robots))
        seed = declare(self, "seed", 0, "seed of noise and dropouts", low=0, high=2**31 - 1)
        prefix = prefix.strip("/")
        if not prefix:
            raise ConfigError(f"{params_source(self)}: parameter 'input_prefix': must not be empty")
        self.rng = np.random.default_rng(seed)
        self.pubs = {}
        self.pending: dict[str, deque] = {}
        self.frames = self.fleet.pose_topics == "fleet"
        if self.frames and self.source == "external":
            raise ConfigError(f"{params_source(self)}: parameter 'pose_topics': 'fleet' relays the simulator's frames "
                              "(source 'sim'); a bridge that publishes a PoseArray per frame needs no mocap node: "
                              "remap its topic to mocap/poses")
        if self.frames:
            self.frame_pub = self.create_publisher(PoseArray, f"mocap/{FLEET_TOPIC}", SENSOR_QOS)
            self.pending_frames: deque = deque(maxlen=MAX_BUFFER)
            self.create_subscription(PoseArray, f"{prefix}/{FLEET_TOPIC}", self.on_frame, SENSOR_QOS)
        for name in () if self.frames else self.fleet.robots:
            self.pubs[name] = self.create_publisher(PoseStamped, f"mocap/{name}/pose", SENSOR_QOS)
            self.pending[name] = deque(maxlen=MAX_BUFFER)
            self.create_subscription(PoseStamped, f"{prefix}/{name}/pose",
                                     lambda msg, n=name: self.on_pose(n, msg), SENSOR_QOS)
        if self.source == "sim":
            # node clock: follows /clock under sim time
            self.create_timer(1.0 / self.rate_hz, self.on_frame_tick if self.frames else self.on_tick)
        self.get_logger().info(
            f"mocap for {len(self.fleet.robots)} robots from {prefix}/"
            + (f"{FLEET_TOPIC} (one PoseArray per frame)" if self.frames else "<robot>/pose")
            + f", source {self.source}"
            + (f", {self.rate_hz} Hz, noise {self.noise_std} m, latency {self.latency_ns * 1e-9} s, "
               f"dropout {self.dropout_prob}, seed {seed}" if self.source == "sim" else ""))

    def _set_latency(self, seconds: float) -> None:
        self.latency_ns = int(round(1e9 * seconds))

    def _set_dropout_robots(self, robots: list) -> None:
        self.dropout_robots = [r for r in robots if r]

    def on_pose(self, name: str, msg: PoseStamped) -> None:
        msg.header.frame_id = "map"
        if self.source == "external":
            self.pubs[name].publish(msg)
            return
        stamp = msg.header.stamp
        visible_at = stamp.sec * 1_000_000_000 + stamp.nanosec + self.latency_ns
        queue = self.pending[name]
        # Stamps that go back (a restarted source, a clock reset) begin a new timeline: samples of the old one
        # still waiting would never become visible before it and would hold the new ones back.
        while queue and queue[-1][0] > visible_at:
            queue.pop()
        queue.append((visible_at, msg))

    def on_frame(self, msg: PoseArray) -> None:
        if len(msg.poses) != len(self.fleet.robots):
            return  # another fleet's frame
        stamp = msg.header.stamp
        visible_at = stamp.sec * 1_000_000_000 + stamp.nanosec + self.latency_ns
        while self.pending_frames and self.pending_frames[-1][0] > visible_at:  # a new timeline (see on_pose)
            self.pending_frames.pop()
        self.pending_frames.append((visible_at, msg))

    def on_frame_tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        latest = None
        while self.pending_frames and self.pending_frames[0][0] <= now:
            latest = self.pending_frames.popleft()[1]
        if latest is None:
            return
        poses = latest.poses
        for i, name in enumerate(self.fleet.robots):
            if not self._degrade(name, poses[i]):
                poses[i] = untracked_pose()
        latest.header.frame_id = FRAME_ID
        self.frame_pub.publish(latest)

    def on_tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        for name, queue in self.pending.items():
            latest = None
            while queue and queue[0][0] <= now:
                latest = queue.popleft()[1]
            if latest is None:
                continue
            if self._degrade(name, latest.pose):
                self.pubs[name].publish(latest)

    def _degrade(self, name: str, pose) -> bool:
        """False: the sample is dropped (dropout); else the noise is added to ``pose`` in place."""
        if (self.dropout_prob > 0 and (not self.dropout_robots or name in self.dropout_robots)
                and self.rng.random() < self.dropout_prob):
            return False
        if self.noise_std > 0:
            pose.position.x += float(self.rng.normal(0.0, self.noise_std))
            pose.position.y += float(self.rng.normal(0.0, self.noise_std))
        return True


def main(args=None) -> int:
    raise SystemExit(run(Mocap, args, body=spin_events))


if __name__ == "__main__":
    main()
