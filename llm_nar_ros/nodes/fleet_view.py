"""fleet_view node: the fleet for RViz2 and Foxglove. mapf/state, mapf/joint_action, poses in; markers and TF out.

- ``mapf/markers`` (visualization_msgs/MarkerArray, latched): the whole scene in frame ``frame_id`` (``map``)
  every time the state or its joint action changes - map, obstacles, robots on their state cells, goals, next
  cells, one colour per robot (core/fleet_markers.py). Stamps are zero ("the latest transform"), so a latched
  array or one replayed from a bag is drawn whatever the clock says.
- ``/tf`` (tf2_msgs/TFMessage), where a tf2_msgs package can be imported: ``map`` -> ``<robot>/base_link``
  from ``mocap/<robot>/pose`` and ``map`` -> ``<robot>/truth`` from the simulator's ``sim/<robot>/pose``,
  ``tf_rate_hz`` times a second with each robot's newest pose (its own stamp); the markers then carry a
  frame-locked arrow per robot in its ``base_link`` frame. The PyPI wheels have no tf2_msgs: ``make build``
  builds one (interfaces/tf2_msgs) when the ROS build tools are installed; without it, markers only.

A malformed or foreign state or joint action is dropped by common.parse_or_drop (counted, reason named). The
node only watches: bring-up starts it with ``--view`` and no watcher waits for it, so its death stops nothing.
"""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point as PointMsg, PoseStamped, TransformStamped
from rclpy.node import Node
from std_msgs.msg import ColorRGBA, String
from visualization_msgs.msg import Marker, MarkerArray

from ..core.fleet_markers import MarkerSpec, fleet_markers
from .common import LATCHED_QOS, SENSOR_QOS, Throttled, declare, declare_fleet, parse_or_drop, run

try:
    from tf2_msgs.msg import TFMessage
except ImportError:  # the ros-jazzy-* wheels ship no tf2_msgs; see interfaces/tf2_msgs
    TFMessage = None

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
        self.throttled = Throttled(self)
        self.state = None
        self.joint_action = None
        self.pub_markers = self.create_publisher(MarkerArray, MARKERS_TOPIC, LATCHED_QOS)
        self.create_subscription(String, "mapf/state", self.on_state, LATCHED_QOS)
        self.create_subscription(String, "mapf/joint_action", self.on_joint_action, LATCHED_QOS)
        self.tf = want_tf and TFMessage is not None
        self.fresh: dict[str, TransformStamped] = {}   # child frame -> newest transform not yet on /tf
        if self.tf:
            self.pub_tf = self.create_publisher(TFMessage, "/tf", 100)
            for robot in self.config.robots:
                for topic, frame in ((f"mocap/{robot}/pose", MOCAP_FRAME), (f"sim/{robot}/pose", TRUTH_FRAME)):
                    child = frame.format(robot=robot)
                    self.create_subscription(PoseStamped, topic,
                                             lambda msg, t=topic, c=child: self.on_pose(t, c, msg), SENSOR_QOS)
            self.create_timer(1.0 / tf_rate, self.publish_tf)
        elif want_tf:
            self.get_logger().warning("tf2_msgs is not installed: no /tf, markers only (all in frame "
                                      f"'{self.frame}'); see interfaces/tf2_msgs")
        self.get_logger().info(f"fleet_view ready: {len(self.config.robots)} robots, markers on {MARKERS_TOPIC} "
                               f"in frame '{self.frame}', TF {'on' if self.tf else 'off'}")

    def on_state(self, msg: String) -> None:
        state = parse_or_drop(self.throttled, "state", msg)
        if state is None:
            return
        self.state = state
        self.publish_markers()

    def on_joint_action(self, msg: String) -> None:
        action = parse_or_drop(self.throttled, "joint_action", msg)
        if action is None:
            return
        self.joint_action = action
        self.publish_markers()

    def publish_markers(self) -> None:
        if self.state is None:
            return
        specs = fleet_markers(self.config.grid, self.config.robots, self.state, self.joint_action,
                              frame_id=self.frame, body_frames=self.tf)
        self.pub_markers.publish(MarkerArray(markers=[to_marker(s) for s in specs]))

    def on_pose(self, topic: str, child: str, msg: PoseStamped) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        if not all(math.isfinite(v) for v in (p.x, p.y, p.z, q.x, q.y, q.z, q.w)):
            self.throttled.warn(f"dropped {topic}: not a finite pose")
            return
        t = TransformStamped(child_frame_id=child)
        t.header.frame_id = self.frame
        stamp = msg.header.stamp
        t.header.stamp = stamp if (stamp.sec or stamp.nanosec) else self.get_clock().now().to_msg()
        t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = p.x, p.y, p.z
        norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
        if norm < 1e-9:  # an unset orientation: level, facing east (tf2 refuses a zero quaternion)
            t.transform.rotation.w = 1.0
        else:
            t.transform.rotation.x, t.transform.rotation.y = q.x / norm, q.y / norm
            t.transform.rotation.z, t.transform.rotation.w = q.z / norm, q.w / norm
        self.fresh[child] = t

    def publish_tf(self) -> None:
        if self.fresh:
            fresh, self.fresh = self.fresh, {}
            self.pub_tf.publish(TFMessage(transforms=list(fresh.values())))


def main(args=None) -> int:
    return run(FleetViewNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
