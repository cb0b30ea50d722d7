"""Fleet poses on the wire, one way or the other (the fleet config's ``pose_topics``).

- ``per_robot``: ``<prefix>/<robot>/pose``, one geometry_msgs/PoseStamped per robot and sample, as a VRPN
  bridge publishes rigid bodies. Fine for a few robots; at 64 robots and 50 Hz that is 3,200 messages a
  second into every reader, more than a Python executor keeps up with beside the rest of the graph.
- ``fleet``: ``<prefix>/poses``, one geometry_msgs/PoseArray per frame (header: the capture stamp, frame
  "map"), entries in the order of the config's ``robots``, as a motion-capture system delivers a frame of
  all its bodies. A robot not seen in a frame (a dropout, an occlusion) has a NaN position: untracked,
  skipped by readers without a warning. A frame of the wrong length is dropped (it is another fleet's).

Readers get ``callback(index, pose, stamp)`` (geometry_msgs/Pose, builtin_interfaces/Time) either way.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseArray, PoseStamped
from rclpy.node import Node

from ..core.fleet_config import FleetConfig
from .common import SENSOR_QOS, Throttled

FRAME_ID = "map"
FLEET_TOPIC = "poses"  # <prefix>/poses


def pose_topic_names(config: FleetConfig, prefix: str) -> list[str]:
    """The topics that carry the fleet's poses under ``prefix`` (for recorders and probes)."""
    if config.pose_topics == "fleet":
        return [f"{prefix}/{FLEET_TOPIC}"]
    return [f"{prefix}/{robot}/pose" for robot in config.robots]


def tracked(pose: Pose) -> bool:
    """False for an entry of a fleet frame that marks its robot as not seen (NaN position)."""
    return not (math.isnan(pose.position.x) or math.isnan(pose.position.y))


def untracked_pose() -> Pose:
    pose = Pose()
    pose.position.x = pose.position.y = pose.position.z = math.nan
    return pose


def subscribe_poses(node: Node, config: FleetConfig, prefix: str,
                    callback: Callable[[int, Pose, Time], None], qos=SENSOR_QOS) -> None:
    """Call ``callback(index, pose, stamp)`` for every pose of the fleet under ``prefix``."""
    if config.pose_topics == "fleet":
        count, topic, throttled = len(config.robots), f"{prefix}/{FLEET_TOPIC}", Throttled(node)

        def on_frame(msg: PoseArray) -> None:
            if len(msg.poses) != count:
                throttled.warn(f"dropped {topic}: {len(msg.poses)} poses, the fleet has {count} robots")
                return
            stamp = msg.header.stamp
            for index, pose in enumerate(msg.poses):
                if tracked(pose):
                    callback(index, pose, stamp)

        node.create_subscription(PoseArray, topic, on_frame, qos)
        return
    for index, robot in enumerate(config.robots):
        node.create_subscription(PoseStamped, f"{prefix}/{robot}/pose",
                                 lambda msg, i=index: callback(i, msg.pose, msg.header.stamp), qos)


class PosePublisher:
    """Publish the whole fleet's poses of one moment: ``publish(stamp, poses)``, ``None`` for an unseen robot."""

    def __init__(self, node: Node, config: FleetConfig, prefix: str, qos=SENSOR_QOS):
        self.fleet = config.pose_topics == "fleet"
        if self.fleet:
            self.pub = node.create_publisher(PoseArray, f"{prefix}/{FLEET_TOPIC}", qos)
        else:
            self.pubs = [node.create_publisher(PoseStamped, f"{prefix}/{robot}/pose", qos) for robot in config.robots]

    def publish(self, stamp: Time, poses: Sequence[Pose | None]) -> None:
        if self.fleet:
            if any(p is not None for p in poses):
                msg = PoseArray(poses=[p if p is not None else untracked_pose() for p in poses])
                msg.header.stamp, msg.header.frame_id = stamp, FRAME_ID
                self.pub.publish(msg)
            return
        for pub, pose in zip(self.pubs, poses):
            if pose is not None:
                msg = PoseStamped(pose=pose)
                msg.header.stamp, msg.header.frame_id = stamp, FRAME_ID
                pub.publish(msg)
