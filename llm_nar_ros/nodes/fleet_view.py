"""fleet_view node: the fleet for RViz2 and Foxglove. mapf/state, mapf/joint_action, mapf/plan, poses in (under
``execution: tpg`` also mapf/progress and mapf/window); markers and TF out.

- ``mapf/markers`` (visualization_msgs/MarkerArray, latched): the whole scene in frame ``frame_id`` (``map``)
  whenever the state, its joint action or its plan changes, at most ``max_marker_rate_hz`` arrays a second
  (a burst - state, action and plan of one step - becomes one array) - map, obstacles, robots on their
  state cells, goals, next cells, planned paths where the planner publishes a plan (the CBS expert), one
  colour per robot (core/fleet_markers.py); under TPG each robot on its cell of ``mapf/progress``, its target
  as the next cell, the rest of its window as its path, and whom it waits for in its label; a lifelong state
  (``mode: lifelong``) also labels each goal with its task id (no goal for a robot without a task), greys the
  offline robots ("<robot> (offline)") and draws the blocked cells. Stamps are zero ("the latest transform"),
  so a latched array or one replayed from a bag is drawn whatever the clock says.
- ``/tf`` (tf2_msgs/TFMessage): ``map`` -> ``<robot>/base_link`` from ``mocap/<robot>/pose`` and ``map`` ->
  ``<robot>/truth`` from the simulator's ``sim/<robot>/pose``, ``tf_rate_hz`` times a second with each
  robot's newest pose (its own stamp; with ``pose_topics: fleet`` from the frames ``mocap/poses`` and
  ``sim/poses``); the markers then carry a frame-locked arrow per robot in its
  ``base_link`` frame. The PyPI wheels have no tf2_msgs: ``make build`` builds vendor/tf2_msgs; where no
  tf2_msgs can be loaded the node says so once and publishes markers only (nodes/tf_message.py).

A malformed or foreign state, joint action or plan is dropped by common.parse_or_drop (counted, reason
named). The node only watches: no watcher waits for it, so its death stops nothing.
"""

from __future__ import annotations

import math
from typing import Optional

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point as PointMsg, PoseArray, PoseStamped, TransformStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_msgs.msg import ColorRGBA, String
from visualization_msgs.msg import Marker, MarkerArray

from ..core.fleet_markers import MarkerSpec, fleet_markers
from ..core.tpg_clock import PROGRESS_TOPIC, WINDOW_TOPIC
from .common import (LATCHED_QOS, SENSOR_QOS, Throttled, declare, declare_fleet, parse_or_drop, run,
                     spin_events)
from .pose_topics import FLEET_TOPIC, tracked
from .tf_message import load_tf_message

MARKERS_TOPIC = "mapf/markers"
MOCAP_FRAME = "{robot}/base_link"
TRUTH_FRAME = "{robot}/truth"


def to_marker(spec: MarkerSpec) -> Marker:
    """A MarkerSpec as visualization_msgs/Marker (stamp zero: drawn with the latest transform)."""
    m = Marker(ns=spec.ns, id=spec.id, type=spec.type, action=spec.action, text=spec.text,
               frame_locked=spec.frame_locked)
    m.header.frame_id = spec.frame_id
    m.header.stamp = Time()
    m.pose.position.x, m.pose.position.y, m.pose.position.z = spec.position
    m.pose.orientation.w = 1.0
    m.scale.x, m.scale.y, m.scale.z = spec.scale
    m.color = ColorRGBA(r=spec.colour[0], g=spec.colour[1], b=spec.colour[2], a=spec.colour[3])
    m.points = [PointMsg(x=p[0], y=p[1], z=p[2]) for p in spec.points]
    return m


class FleetViewNode(Node):
    def __init__(self):
        super().__init__("fleet_view")
        self.config = declare_fleet(self)
        self.frame = declare(self, "frame_id", "map", "fixed frame of the markers, parent of the robots' TF frames")
        want_tf = declare(self, "publish_tf", True, "publish /tf (map -> <robot>/base_link from mocap, "
                          "map -> <robot>/truth from the simulator) when tf2_msgs is installed")
        tf_rate = declare(self, "tf_rate_hz", 20.0, "how often /tf carries the newest poses, Hz", low=0.5, high=500.0)
        marker_rate = declare(self, "max_marker_rate_hz", 10.0, "most marker arrays a second (one per change "
                              "otherwise), Hz", low=0.1, high=100.0)
        self.throttled = Throttled(self)
        self.state = None
        self.joint_action = None
        self.plan = None
        self.window = None
        # The newest mapf/progress, parsed only when an array goes out: grid_state sends one per change of any
        # robot (tens a second at 150 robots), a viewer needs the one it draws.
        self.progress = None
        self.progress_raw: Optional[String] = None
        self.changed = False      # something arrived that the last published array does not show yet
        self.last_specs = None    # the last published scene: an identical one (a repeated latched sample) is not sent
        self.pub_markers = self.create_publisher(MarkerArray, MARKERS_TOPIC, LATCHED_QOS)
        self.create_subscription(String, "mapf/state", self.on_state, LATCHED_QOS)
        self.create_subscription(String, "mapf/joint_action", self.on_joint_action, LATCHED_QOS)
        self.create_subscription(String, "mapf/plan", self.on_plan, LATCHED_QOS)
        self.create_subscription(String, WINDOW_TOPIC, self.on_window, LATCHED_QOS)
        self.create_subscription(String, PROGRESS_TOPIC, self.on_progress, LATCHED_QOS)
        # Wall-clock timers: a viewer's rates hold whatever /clock does (sim time, or none yet).
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0 / marker_rate, self.publish_markers, clock=steady)
        tf_type, why_not = load_tf_message() if want_tf else (None, "")
        self.tf = tf_type is not None
        # child frame -> (topic, CDR bytes) of its newest pose not yet on /tf. Poses arrive at 100 Hz or more
        # per robot and most are superseded before the next TF tick: kept raw, and only the newest one per
        # frame is deserialised, which keeps this viewer from taking CPU the control loop needs.
        self.fresh: dict[str, tuple[str, bytes]] = {}
        if self.tf:
            self.pub_tf = self.create_publisher(tf_type, "/tf", 100)
            # With pose_topics 'fleet', one raw PoseArray per prefix and frame (the newest one kept).
            self.fresh_frames: dict[str, bytes] = {}
            if self.config.pose_topics == "fleet":
                for prefix in ("mocap", "sim"):
                    self.create_subscription(PoseArray, f"{prefix}/{FLEET_TOPIC}",
                                             lambda raw, k=prefix: self.fresh_frames.__setitem__(k, raw),
                                             SENSOR_QOS, raw=True)
            for robot in () if self.config.pose_topics == "fleet" else self.config.robots:
                for topic, frame in ((f"mocap/{robot}/pose", MOCAP_FRAME), (f"sim/{robot}/pose", TRUTH_FRAME)):
                    child = frame.format(robot=robot)
                    self.create_subscription(PoseStamped, topic,
                                             lambda raw, t=topic, c=child: self.fresh.__setitem__(c, (t, raw)),
                                             SENSOR_QOS, raw=True)
            self.create_timer(1.0 / tf_rate, self.publish_tf, clock=steady)
        elif want_tf:
            self.get_logger().warning(f"no /tf, markers only (all in frame '{self.frame}'): {why_not}")
        self.tf_type = tf_type
        self.get_logger().info(f"fleet_view ready: {len(self.config.robots)} robots, markers on {MARKERS_TOPIC} "
                               f"in frame '{self.frame}', TF {'on' if self.tf else 'off'}")

    def on_state(self, msg: String) -> None:
        state = parse_or_drop(self.throttled, "state", msg)
        if state is None:
            return
        self.state = state
        self.changed = True

    def on_joint_action(self, msg: String) -> None:
        action = parse_or_drop(self.throttled, "joint_action", msg)
        if action is None:
            return
        self.joint_action = action
        self.changed = True

    def on_plan(self, msg: String) -> None:
        plan = parse_or_drop(self.throttled, "plan", msg)
        if plan is None:
            return
        self.plan = plan
        self.changed = True

    def on_window(self, msg: String) -> None:
        window = parse_or_drop(self.throttled, "plan", msg)   # mapf/window carries mapf/plan's schema
        if window is None:
            return
        self.window = window
        self.changed = True

    def on_progress(self, msg: String) -> None:
        self.progress_raw = msg
        self.changed = True

    def publish_markers(self) -> None:
        if self.state is None or not self.changed:
            return
        self.changed = False
        if self.progress_raw is not None:
            progress = parse_or_drop(self.throttled, "progress", self.progress_raw)
            self.progress_raw = None
            if progress is not None:
                self.progress = progress
        specs = fleet_markers(self.config.grid, self.config.robots, self.state, self.joint_action,
                              frame_id=self.frame, body_frames=self.tf, plan=self.plan, progress=self.progress,
                              window=self.window)
        if specs == self.last_specs:
            return
        self.last_specs = specs
        self.pub_markers.publish(MarkerArray(markers=[to_marker(s) for s in specs]))

    def transform(self, topic: str, child: str, raw: bytes) -> Optional[TransformStamped]:
        """``map`` -> ``child`` at the pose in ``raw``, or None (a warning) for a pose that is not one."""
        try:
            msg = deserialize_message(raw, PoseStamped)
        except Exception as exc:  # noqa: BLE001 - rclpy raises its own types for bad CDR
            self.throttled.warn(f"dropped {topic}: not a PoseStamped ({exc})")
            return None
        return self.pose_transform(topic, child, msg.pose, msg.header.stamp)

    def frame_transforms(self, prefix: str, raw: bytes) -> list[TransformStamped]:
        """One transform per tracked robot of a fleet frame (``<prefix>/poses``)."""
        topic = f"{prefix}/{FLEET_TOPIC}"
        try:
            msg = deserialize_message(raw, PoseArray)
        except Exception as exc:  # noqa: BLE001
            self.throttled.warn(f"dropped {topic}: not a PoseArray ({exc})")
            return []
        if len(msg.poses) != len(self.config.robots):
            return []  # another fleet's frame
        frame = MOCAP_FRAME if prefix == "mocap" else TRUTH_FRAME
        out = (self.pose_transform(topic, frame.format(robot=r), pose, msg.header.stamp)
               for r, pose in zip(self.config.robots, msg.poses) if tracked(pose))
        return [t for t in out if t is not None]

    def pose_transform(self, topic: str, child: str, pose, stamp) -> Optional[TransformStamped]:
        p, q = pose.position, pose.orientation
        if not all(math.isfinite(v) for v in (p.x, p.y, p.z, q.x, q.y, q.z, q.w)):
            self.throttled.warn(f"dropped {topic}: not a finite pose")
            return None
        t = TransformStamped(child_frame_id=child)
        t.header.frame_id = self.frame
        t.header.stamp = stamp if (stamp.sec or stamp.nanosec) else self.get_clock().now().to_msg()
        t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = p.x, p.y, p.z
        norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
        if norm < 1e-9:  # an unset orientation: level, facing east (tf2 refuses a zero quaternion)
            t.transform.rotation.w = 1.0
        else:
            t.transform.rotation.x, t.transform.rotation.y = q.x / norm, q.y / norm
            t.transform.rotation.z, t.transform.rotation.w = q.z / norm, q.w / norm
        return t

    def publish_tf(self) -> None:
        fresh, self.fresh = self.fresh, {}
        transforms = [t for t in (self.transform(topic, child, raw) for child, (topic, raw) in fresh.items())
                      if t is not None]
        frames, self.fresh_frames = self.fresh_frames, {}
        for prefix, raw in frames.items():
            transforms += self.frame_transforms(prefix, raw)
        if transforms:
            self.pub_tf.publish(self.tf_type(transforms=transforms))


def main(args=None) -> int:
    # Poses arrive by the thousand a second: the default executor made this viewer one of the graph's busiest
    # processes (1.5 s of CPU per 10 s beside 4 robots, as much as mocap); raw poses and the events
    # executor: 0.46 s.
    return run(FleetViewNode, args, body=spin_events)


if __name__ == "__main__":
    raise SystemExit(main())
