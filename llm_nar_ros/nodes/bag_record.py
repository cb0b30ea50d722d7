"""bag_record: record project topics into a rosbag2 directory (mcap or sqlite3) that `ros2 bag` reads.

Every topic is subscribed raw (CDR bytes, no deserialisation) with KEEP_ALL history, so bursts are not
dropped. Timestamps are the receive time on the node clock (follows /clock under use_sim_time). The type
of each topic is fixed by its name (project topics only). A topic enters the bag with its first message,
together with the QoS its publishers offered (what bag_play and `ros2 bag play` reuse).

Default topics: mapf/state, mapf/joint_action, mapf/plan, mapf/events, mapf/markers, /clock, /tf (where
tf2_msgs can be loaded: nodes/tf_message.py) and per robot of the fleet config <robot>/cmd_vel,
sim/<robot>/pose, mocap/<robot>/pose; in lifelong mode (fleet parameter ``mode: lifelong``) also mapf/goals,
mapf/tasks, mapf/fleet and goal_pose (RViz2's goals); with ``execution: tpg`` also mapf/window and mapf/progress.
With ``embed_fleet`` the validated fleet config is stored
as JSON under the bag's custom data key "llm_nar_ros/fleet". SIGINT/SIGTERM stop it: what DDS already delivered
is still written, then the bag is closed and the count per topic logged.

Long runs: ``max_bag_size_mb`` and ``max_bag_duration_s`` (0: no limit) split the bag as ``ros2 bag record
--max-bag-size / --max-bag-duration`` do, in rosbag2's layout (one directory, ``<bag>_0.mcap``,
``<bag>_1.mcap``, ..., one metadata.yaml listing them: bags/writer.py). Duration is message time (the node
clock: sim time under use_sim_time). Each split is logged ("split: closed ..."); every part plays on its own
(``bag_play bag:=<bag>/<bag>_1.mcap``) and the directory plays as one bag.
"""

from __future__ import annotations

import importlib
import json
import signal
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core.errors import BagError, ConfigError
from ..core.fleet_config import FleetConfig
from ..bags.writer import BagWriter
from .common import build_node, check_undeclared, declare, declare_fleet, log_error, params_source
from .pose_topics import pose_topic_names
from .tf_message import load_tf_message

FLEET_KEY = "llm_nar_ros/fleet"
MAX_EARLY = 100_000  # messages held while sim time has not started
TYPES = {"mapf/state": "std_msgs/msg/String", "mapf/joint_action": "std_msgs/msg/String",
         "mapf/plan": "std_msgs/msg/String", "mapf/events": "std_msgs/msg/String", "clock": "rosgraph_msgs/msg/Clock",
         "mapf/markers": "visualization_msgs/msg/MarkerArray", "tf": "tf2_msgs/msg/TFMessage",
         "mapf/goals": "std_msgs/msg/String", "mapf/tasks": "std_msgs/msg/String", "mapf/fleet": "std_msgs/msg/String",
         "goal_pose": "geometry_msgs/msg/PoseStamped", "mapf/window": "std_msgs/msg/String",
         "mapf/progress": "std_msgs/msg/String"}
LIFELONG_TOPICS = ("mapf/goals", "mapf/tasks", "mapf/fleet", "goal_pose")
TPG_TOPICS = ("mapf/window", "mapf/progress")
# Volatile for most topics: a volatile reader matches volatile and transient-local writers alike.
RELIABLE_ALL = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
# mapf/state and mapf/joint_action are latched by every project writer (grid_state, the planners,
# bag_play replays the offered QoS): a transient-local reader also gets the sample published before DDS
# matched it with the recorder - the step-0 state of an episode started right beside the recorder.
LATCHED_ALL = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
LATCHED_TOPICS = ("mapf/state", "mapf/joint_action", "mapf/plan", "mapf/markers", "mapf/goals", "mapf/window",
                  "mapf/progress")
# Best effort for poses: it receives from best-effort (sensor) and reliable publishers; reliable would not
# match the sensor-QoS publishers at all.
BEST_EFFORT_ALL = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.VOLATILE)


def topic_type(topic: str) -> str | None:
    """The message type of a project topic, from its name (relative or absolute)."""
    name = topic.strip("/")
    if name in TYPES:
        return TYPES[name]
    parts = name.split("/")
    if name.endswith("/cmd_vel"):
        return "geometry_msgs/msg/Twist"
    if name in ("sim/poses", "mocap/poses"):  # fleet frames (pose_topics: fleet)
        return "geometry_msgs/msg/PoseArray"
    if name.endswith("/pose") and len(parts) >= 2:
        return "geometry_msgs/msg/PoseStamped"
    return None


def fleet_json(fleet: FleetConfig, values: dict) -> str:
    """The validated fleet parameters as JSON (the same keys as the /** parameters)."""
    return json.dumps({
        "map_rows": list(values["map_rows"]), "cell_size": float(values["cell_size"]),
        "map_origin": [float(v) for v in values["map_origin"]], "robots": list(fleet.robots),
        "starts": [int(c) for cell in fleet.starts for c in cell],
        "goals": [int(c) for cell in fleet.goals for c in cell], "t_max": int(fleet.t_max),
        "pose_topics": fleet.pose_topics, **({"mode": fleet.mode} if fleet.lifelong else {}),
    }, separators=(",", ":"))


class BagRecord(Node):
    def __init__(self) -> None:
        super().__init__("bag_record")
        output = declare(self, "output", "", "bag directory to create (required; must not exist)")
        storage = declare(self, "storage", "mcap", "storage plugin", choices=("mcap", "sqlite3"))
        topics = declare(self, "topics", Parameter.Type.STRING_ARRAY,
                         "topics to record (default: every project topic of the fleet config)")
        embed = declare(self, "embed_fleet", True, "store the fleet config as JSON in the bag's custom data "
                        f"under '{FLEET_KEY}'")
        max_mb = declare(self, "max_bag_size_mb", 0.0, "split the bag once a part holds this many MB (1e6 bytes) "
                         "of messages (0: no split by size; ros2 bag record --max-bag-size)", low=0.0, high=1e7)
        max_s = declare(self, "max_bag_duration_s", 0.0, "split the bag once a part spans this many seconds of "
                        "message time (0: no split by time; ros2 bag record --max-bag-duration)", low=0.0, high=1e9)
        if not output:
            raise ConfigError(f"{params_source(self)}: parameter 'output': the bag directory is required")
        try:
            fleet = declare_fleet(self)
        except ConfigError:
            absent = all(self.get_parameter(n).value is None for n in ("map_rows", "robots"))
            if not (absent and topics):
                raise  # an invalid fleet config is an error even with explicit topics
            fleet = None
        if not topics:
            robots = fleet.robots
            topics = ["mapf/state", "mapf/joint_action", "mapf/plan", "mapf/events", "mapf/markers", "/clock"]
            tf_type, why_not = load_tf_message()
            if tf_type is not None:
                topics.append("/tf")
            else:
                self.get_logger().warning(f"not recording /tf: {why_not}")
            topics += [f"{r}/cmd_vel" for r in robots]
            topics += pose_topic_names(fleet, "sim") + pose_topic_names(fleet, "mocap")
            if fleet.lifelong:
                topics += list(LIFELONG_TOPICS)
            if fleet.execution == "tpg":
                topics += list(TPG_TOPICS)
        unknown = [t for t in topics if topic_type(t) is None]
        if unknown:
            raise ConfigError(f"{params_source(self)}: parameter 'topics': {', '.join(map(repr, unknown))} "
                              "is not a project topic (known: mapf/state, mapf/joint_action, mapf/plan, "
                              "mapf/events, mapf/markers, mapf/goals, mapf/tasks, mapf/fleet, goal_pose, mapf/window, "
                              "mapf/progress, /clock, "
                              "/tf, <robot>/cmd_vel, <prefix>/<robot>/pose, sim/poses, mocap/poses)")
        try:
            self.bag = BagWriter(output, storage, max_bytes=round(max_mb * 1e6),
                                 max_duration_ns=round(max_s * 1e9), on_split=self.on_split)
        except BagError as exc:
            raise ConfigError(f"parameter 'output': {exc}") from None
        if embed and fleet is not None:
            values = {n: self.get_parameter(n).value for n in ("map_rows", "cell_size", "map_origin")}
            self.bag.set_custom_data(FLEET_KEY, fleet_json(fleet, values))
        elif embed:
            self.get_logger().warning("no fleet config in the parameters: the bag carries none")
        self.failed = False
        self.early: list = []  # (topic, msgtype, raw) received under sim time before /clock started
        self.subs = []
        for topic in dict.fromkeys(topics):
            msgtype = topic_type(topic)
            if msgtype.endswith("PoseStamped"):
                qos = BEST_EFFORT_ALL
            else:
                qos = LATCHED_ALL if topic.strip("/") in LATCHED_TOPICS else RELIABLE_ALL
            # The resolved name (/ns/topic) is what the bag stores, as rosbag2 does.
            name = self.resolve_topic_name(topic)
            if msgtype == TYPES["tf"]:
                msg_class, why_not = load_tf_message()
                if msg_class is None:
                    raise ConfigError(f"parameter 'topics': {topic!r}: {why_not}")
            else:
                msg_class = _msg_class(msgtype)
            self.subs.append(self.create_subscription(
                msg_class, topic, lambda raw, n=name, m=msgtype: self.on_message(n, m, raw), qos,
                raw=True))
        split = " and ".join(([f"{max_mb:g} MB"] if max_mb else []) + ([f"{max_s:g} s"] if max_s else []))
        self.get_logger().info(f"recording {len(self.subs)} topics to {output} ({storage}"
                               + (f", split at {split}" if split else "") + ")")

    def on_split(self, closed: str, opened: str) -> None:
        self.get_logger().info(f"split: closed {closed}, writing {opened} ({sum(self.bag.counts.values())} "
                               "messages so far)")

    def on_message(self, topic: str, msgtype: str, raw: bytes) -> None:
        if self.failed:
            return
        stamp = self.get_clock().now().nanoseconds
        if stamp == 0 and self.get_parameter("use_sim_time").value:
            # Sim time before the first /clock reads 0: a stamp of 0 ahead of real sim times would make a
            # player wait decades. Hold such messages and stamp them with the first valid time.
            if not self.early:
                self.get_logger().info("use_sim_time: holding messages until the first /clock")
            if len(self.early) < MAX_EARLY:
                self.early.append((topic, msgtype, raw))
            return
        if self.early:
            early, self.early = self.early, []
            for item in early:
                self.write(*item, stamp)
        self.write(topic, msgtype, raw, stamp)

    def write(self, topic: str, msgtype: str, raw: bytes, stamp: int) -> None:
        if self.failed:
            return
        try:
            if not self.bag.has_topic(topic):
                offered = [i.qos_profile for i in self.get_publishers_info_by_topic(topic)]
                self.bag.add_topic(topic, msgtype, offered)
                # Tests and the burst bench wait for this line before they count on delivery.
                self.get_logger().info(f"first message on {topic} ({msgtype}, {len(offered)} publishers)")
            self.bag.write(topic, stamp, raw)
        except BagError as exc:
            self.failed = True  # the writer has closed the bag; a full disk does not get better
            self.get_logger().error(f"{exc}; no longer recording")

    def drain(self, executor, quiet_s: float = 0.1, timeout: float = 5.0) -> None:
        """Take what DDS has already queued for us, so a stop right after a burst loses none."""
        deadline = time.monotonic() + timeout
        last, quiet_since = -1, time.monotonic()
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
            total = sum(self.bag.counts.values())
            if total != last:
                last, quiet_since = total, time.monotonic()
            elif time.monotonic() - quiet_since > quiet_s:
                break

    def destroy_node(self) -> None:
        if hasattr(self, "bag"):
            for item in self.early:  # /clock never started: 0 is the only time there is
                self.write(*item, 0)
            try:
                self.bag.close()
            except BagError as exc:
                self.get_logger().error(str(exc))
            counts = ", ".join(f"{t}: {n}" for t, n in self.bag.counts.items()) or "no messages"
            parts = f" in {len(self.bag.parts)} parts" if self.bag.split else ""
            self.get_logger().info(f"closed {self.bag.path}: {sum(self.bag.counts.values())} messages{parts} "
                                   f"({counts})")
        super().destroy_node()


def _msg_class(msgtype: str):
    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def main(args=None) -> int:
    """Not common.run(): rclpy's own SIGINT/SIGTERM handlers shut the context down at once, and the
    messages DDS already holds for us would be lost. Here a signal only ends the spin; the queue is
    drained and the bag closed before rclpy shuts down."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    node, code, partial = None, 0, []
    try:
        node = build_node(BagRecord, partial)
        check_undeclared(node)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)  # a signal handler runs between two waits
        node.drain(executor)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        log_error(node or (partial[0] if partial else None), f"error: {exc}")
        code = 2
    finally:
        if node is not None:
            node.destroy_node()
        elif partial:
            try:
                partial[0].destroy_node()
            except Exception:  # noqa: BLE001 - half-built: release what there is
                pass
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
