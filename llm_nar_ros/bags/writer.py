"""Write a rosbag2 directory (format 9, mcap or sqlite3) with `rosbags`; no rclpy needed.

    with BagWriter("run.bag") as bag:
        bag.add_topic("/mapf/events", "std_msgs/msg/String")
        bag.write("/mapf/events", stamp_ns, raw_cdr_bytes)

Types come from the Jazzy typestore, so each topic carries Jazzy's message definition and RIHS01 hash
(what `ros2 bag` and BagReader check). Errors are BagError naming the bag (and topic).

`ros_distro` reads `rosbags`, not `jazzy`: rosbags 0.11.9 writes that literal in three places when it closes a
bag (metadata.yaml, the MCAP file's own rosbag2 metadata record, the sqlite3 schema table) and has no option for
it. Rewriting metadata.yaml afterwards would make it disagree with the record inside the data file, so the bag
says `jazzy` where rosbags lets us: the custom data key DISTRO_KEY.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

from ..core.errors import BagError
from .reader import TYPESTORE

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
_NS = 1_000_000_000
DISTRO_KEY = "llm_nar_ros/ros_distro"  # custom data: the distro whose definitions the bag's types carry
DISTRO = "jazzy"


def _enum(cls, value: Any):
    """rclpy's QoS policies and rosbags' enums share rmw's numbering; accept either, an int or a name."""
    if isinstance(value, cls):
        return value
    if isinstance(value, str):
        return cls[value.upper()]
    return cls(int(getattr(value, "value", value)))


def _time(value: Any) -> QosTime:
    if isinstance(value, QosTime):
        return value
    if isinstance(value, dict):
        return QosTime(int(value.get("sec", 0)), int(value.get("nsec", value.get("nanosec", 0))))
    ns = int(getattr(value, "nanoseconds", value or 0))  # rclpy Duration, or nanoseconds
    return QosTime(ns // _NS, ns % _NS)


def to_qos(profile: Any) -> Qos:
    """A rosbags Qos from a rosbags Qos, an rclpy QoSProfile (or anything with its attributes) or a dict."""
    if isinstance(profile, Qos):
        return profile
    get = profile.get if isinstance(profile, dict) else (lambda k, d=None: getattr(profile, k, d))
    return Qos(
        history=_enum(QosHistory, get("history", 1)),
        depth=int(get("depth", 0)),
        reliability=_enum(QosReliability, get("reliability", 1)),
        durability=_enum(QosDurability, get("durability", 2)),
        deadline=_time(get("deadline", 0)),
        lifespan=_time(get("lifespan", 0)),
        liveliness=_enum(QosLiveliness, get("liveliness", 1)),
        liveliness_lease_duration=_time(get("liveliness_lease_duration", 0)),
        avoid_ros_namespace_conventions=bool(get("avoid_ros_namespace_conventions", False)),
    )


class BagWriter:
    """A new rosbag2 directory open for writing (context manager); close() is idempotent."""

    def __init__(self, path: str | Path, storage: str = "mcap"):
        self.path = Path(path)
        if storage not in STORAGES:
            raise BagError(f"{self.path}: unknown storage '{storage}' (known: {', '.join(STORAGES)})")
        if self.path.exists():
            raise BagError(f"{self.path}: output exists already (a bag is never overwritten)")
        self.storage = storage
        self.counts: dict[str, int] = {}
        self._conns: dict = {}
        self._closed = False
        try:
            self._writer = Writer(self.path, version=9, storage_plugin=STORAGES[storage])
            self._writer.open()
        except (WriterError, OSError) as exc:
            raise BagError(f"{self.path}: cannot create bag ({exc})") from None
        self._writer.set_custom_data(DISTRO_KEY, DISTRO)

    def add_topic(self, topic: str, msgtype: str, qos_profiles: Iterable[Any] = ()) -> None:
        if topic in self._conns:
            raise BagError(f"{self.path}: topic '{topic}' was added twice")
        if msgtype not in TYPESTORE.types:
            raise BagError(f"{self.path}: topic '{topic}': unknown message type '{msgtype}'")
        try:
            qos = [to_qos(p) for p in qos_profiles]
        except (KeyError, ValueError, TypeError) as exc:
            raise BagError(f"{self.path}: topic '{topic}': bad QoS profile ({exc})") from None
        self._check_open(topic)
        try:
            self._conns[topic] = self._writer.add_connection(topic, msgtype, typestore=TYPESTORE,
                                                             offered_qos_profiles=qos)
        except OSError as exc:
            self._fail(exc, topic)
        self.counts[topic] = 0

    def has_topic(self, topic: str) -> bool:
        return topic in self._conns

    def write(self, topic: str, stamp_ns: int, raw: bytes) -> None:
        self._check_open(topic)
        conn = self._conns.get(topic)
        if conn is None:
            raise BagError(f"{self.path}: topic '{topic}' was never added")
        try:
            self._writer.write(conn, int(stamp_ns), raw)
        except OSError as exc:
            self._fail(exc, topic)
        self.counts[topic] += 1

    def set_custom_data(self, key: str, value: str) -> None:
        if not isinstance(value, str):
            raise BagError(f"{self.path}: custom data '{key}' must be a string, got {type(value).__name__}")
        self._writer.set_custom_data(key, value)

    def _check_open(self, topic: str) -> None:
        if self._closed:
            raise BagError(f"{self.path}: topic '{topic}': the bag is closed")

    def _fail(self, exc: OSError, topic: str) -> None:
        """Disk full or another I/O error: stop, keep what was written readable if the disk still allows it."""
        written = sum(self.counts.values())
        try:
            self.close()
            kept = f"closed with the {written} messages written before"
        except BagError as close_exc:
            kept = f"and it could not be closed either ({close_exc})"
        raise BagError(f"{self.path}: topic '{topic}': writing failed ({exc}); stopped writing, the bag was "
                       f"{kept}") from None

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.close()
        except (OSError, WriterError) as exc:
            try:
                self._writer.abort()
            except Exception:  # noqa: BLE001 - already failing; the first error is the one to report
                pass
            raise BagError(f"{self.path}: cannot finish the bag ({exc})") from None

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
