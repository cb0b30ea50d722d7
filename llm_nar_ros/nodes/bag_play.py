"""bag_play: republish a rosbag2 directory's raw messages with the recorded timing (scaled by ``rate``).

Timing follows the wall clock (monotonic), never the node clock, so playback drives /clock itself with
``publish_clock`` (the node is then forced off sim time). QoS: the recorded offered QoS where the bag has
it, else by topic name (poses best effort, mapf/state and mapf/joint_action latched, the rest reliable
depth 100). ``wait_for_subscribers`` > 0 waits for that many subscriptions on every topic first (tests are
deterministic that way). Exits 0 after the last message unless ``loop``; a missing or corrupt bag, or an
unknown topic, exits 2 naming the bag (and topic).
"""

from __future__ import annotations

import time

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from ..bags.reader import BagReader
from ..core.errors import BagError, ConfigError
from .common import LATCHED_QOS, SENSOR_QOS, declare, params_source, run, stop_requested
from .bag_record import _msg_class
from .tf_message import load_tf_message

RELIABLE_100 = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
CLOCK_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)  # matches best-effort readers too
CLOCK_PERIOD = 0.01  # wall seconds between /clock messages while waiting for the next message


def default_qos(topic: str) -> QoSProfile:
    name = topic.strip("/")
    if name.endswith("/pose") or name.endswith("/poses"):
        return SENSOR_QOS
    if name in ("mapf/state", "mapf/joint_action"):
        return LATCHED_QOS
    return RELIABLE_100


def playback_qos(topic: str, offered: tuple) -> QoSProfile:
    """The recorded publishers' reliability and durability (when they agree); depth at least 100 unless
    latched, where depth is what a late joiner gets."""
    if not offered:
        return default_qos(topic)
    rel = {q.reliability.name for q in offered}
    dur = {q.durability.name for q in offered}
    reliable = rel != {"BEST_EFFORT"}
    latched = dur == {"TRANSIENT_LOCAL"}
    depth = max(q.depth for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=max(1, depth) if latched else max(depth, 100),
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class BagPlay(Node):
    def __init__(self) -> None:
        super().__init__("bag_play")
        path = declare(self, "bag", "", "rosbag2 directory to play")
        self.rate = declare(self, "rate", 1.0, "playback speed factor (> 0; 2.0 plays twice as fast)",
                            low=1e-6, high=1e6)
        self.start_offset = declare(self, "start_offset", 0.0, "skip this many recorded seconds at the start",
                                    low=0.0, high=1e9)
        topics = declare(self, "topics", Parameter.Type.STRING_ARRAY, "topics to play (empty: all)") or []
        self.loop = declare(self, "loop", False, "start again after the last message")
        self.publish_clock = declare(self, "publish_clock", False, "publish rosgraph_msgs/Clock on /clock "
                                     "following the recorded timestamps")
        self.wait_subs = declare(self, "wait_for_subscribers", 0, "subscriptions to wait for on every topic "
                                 "before playing", low=0, high=1000)
        self.wait_timeout = declare(self, "wait_timeout_s", 30.0, "give up waiting for subscribers after this "
                                    "long (wall seconds)", low=0.0, high=1e6)
        if not path:
            raise ConfigError(f"{params_source(self)}: parameter 'bag': the bag directory is required")
        if self.publish_clock and self.get_parameter("use_sim_time").value:
            # The node would otherwise wait for the clock it publishes itself.
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, False)])
            self.get_logger().warning("publish_clock: use_sim_time forced to false")
        try:
            self.reader = BagReader(path)
        except BagError as exc:
            raise ConfigError(str(exc)) from None
        known = self.reader.topics
        names = []
        for t in topics:
            match = t if t in known else "/" + t.lstrip("/") if "/" + t.lstrip("/") in known else None
            if match is None:
                raise ConfigError(f"{path}: parameter 'topics': no topic '{t}' in the bag "
                                  f"(it has {', '.join(sorted(known)) or 'none'})")
            names.append(match)
        names = names or sorted(known)
        if self.publish_clock and "/clock" in names:
            names.remove("/clock")  # one clock only: the one we publish
        tf_type, why_not = load_tf_message() if "/tf" in names else (True, "")
        if tf_type is None:
            if topics:  # asked for by name: it cannot be played here
                raise ConfigError(f"{path}: parameter 'topics': '/tf': {why_not}")
            # A bag recorded with TF, played where tf2_msgs cannot be loaded: everything else still plays.
            names.remove("/tf")
            self.get_logger().warning(f"not playing /tf: {why_not}")
        self.topics = names
        self.pubs = {t: self.create_publisher(_msg_class(known[t].msgtype), t,
                                              playback_qos(t, known[t].qos_profiles)) for t in names}
        self.clock_pub = self.create_publisher(Clock, "/clock", CLOCK_QOS) if self.publish_clock else None
        self.count = 0
        self.span: list = [None, None]  # monotonic times of the first and the last publish
        self.get_logger().info(f"playing {path}: {len(names)} topics, rate {self.rate}"
                               + (", loop" if self.loop else "") + (", /clock" if self.publish_clock else ""))

    def wait_for_subscribers(self) -> None:
        deadline = time.monotonic() + self.wait_timeout
        for topic, pub in self.pubs.items():
            while pub.get_subscription_count() < self.wait_subs:
                if not self.playing():
                    return
                if time.monotonic() > deadline:
                    raise ConfigError(f"{self.reader.path}: topic '{topic}': {pub.get_subscription_count()} of "
                                      f"{self.wait_subs} subscribers after {self.wait_timeout} s")
                time.sleep(0.01)

    def playing(self) -> bool:
        """Neither a signal (common.run's flag) nor a shut-down context ended the playback."""
        return not stop_requested() and rclpy.ok(context=self.context)

    def send_clock(self, stamp_ns: int) -> None:
        if self.clock_pub is not None:
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(stamp_ns, 1_000_000_000)
            self.clock_pub.publish(msg)

    def play_once(self) -> None:
        first = self.reader.start_ns + int(self.start_offset * 1e9)
        t0 = time.monotonic()
        for topic, _, stamp, raw in self.reader.messages(self.topics):
            if stamp < first:
                continue
            due = t0 + (stamp - first) * 1e-9 / self.rate
            while True:
                if not self.playing():
                    return
                left = due - time.monotonic()
                if left <= 0:
                    break
                # Sleep in short slices: stay responsive to shutdown and keep /clock moving.
                time.sleep(min(left, CLOCK_PERIOD))
                if self.clock_pub is not None:
                    now = first + int((time.monotonic() - t0) * self.rate * 1e9)
                    self.send_clock(min(now, stamp))
            self.send_clock(stamp)
            self.pubs[topic].publish(raw)
            self.count += 1
            self.span[0] = self.span[0] if self.span[0] is not None else time.monotonic()
            self.span[1] = time.monotonic()

    def play(self) -> None:
        if self.wait_subs:
            self.wait_for_subscribers()
        while True:
            self.play_once()
            if not self.loop or not self.playing():
                break
        first, last = self.span
        took = 0.0 if first is None else last - first
        # Publish times measured here: a test judges the pacing by them, not by when its own (possibly
        # starved) process happened to read the samples.
        self.get_logger().info(f"played {self.count} messages, first to last in {took:.4f} s")
        if self.playing():
            # Reliable readers may still need a resend of the last samples: let them ack before exiting.
            for pub in self.pubs.values():
                pub.wait_for_all_acked(Duration(seconds=2))


def main(args=None) -> int:
    # Playback is a plain loop that ends by itself: no executor, so run() gets the loop as its body.
    return run(BagPlay, args, body=lambda node: node.play())


if __name__ == "__main__":
    raise SystemExit(main())
