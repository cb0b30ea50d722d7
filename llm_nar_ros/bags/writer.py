"""Write a rosbag2 directory (format 9, mcap or sqlite3) with `rosbags`; no rclpy needed.

    with BagWriter("run.bag") as bag:
        bag.add_topic("/mapf/events", "std_msgs/msg/String")
        bag.write("/mapf/events", stamp_ns, raw_cdr_bytes)

Types come from the Jazzy typestore, so each topic carries Jazzy's message definition and RIHS01 hash
(what `ros2 bag` and BagReader check). Errors are BagError naming the bag (and topic).

Split bags (``max_bytes`` / ``max_duration_ns``, as ``ros2 bag record --max-bag-size / --max-bag-duration``)
take rosbag2's layout: one directory ``BAG`` with the storage files ``BAG_0.mcap``, ``BAG_1.mcap``, ... and one
metadata.yaml listing them all (``relative_file_paths``, ``files``, the summed topic counts). rosbags' Writer writes
one storage file per bag, so each part is written as a bag of its own in ``BAG/BAG_<k>/`` and, once closed, its
storage file moved up into ``BAG/`` and metadata.yaml rewritten (atomically) for every part closed so far: a
recorder killed mid-run leaves a bag of its closed parts. A part starts once the current one holds ``max_bytes``
of message data or spans more than ``max_duration_ns`` of message time (rosbag2's rule, checked before each
write); every topic is registered again in each new part, and each storage file carries its own rosbag2
metadata record (custom data included), so one part also reads and plays on its own (BagReader on the file).
Unsplit bags are written as before: ``BAG/BAG.mcap`` (rosbags' name) and metadata.yaml.

`ros_distro` reads `rosbags`, not `jazzy`: rosbags 0.11.9 writes that literal in three places when it closes a
bag (metadata.yaml, the MCAP file's own rosbag2 metadata record, the sqlite3 schema table) and has no option for
it. Rewriting metadata.yaml afterwards would make it disagree with the record inside the data file, so the bag
says `jazzy` where rosbags lets us: the custom data key DISTRO_KEY.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Iterable, Optional

import yaml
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
    """A new rosbag2 directory open for writing (context manager); close() is idempotent.

    ``max_bytes`` / ``max_duration_ns`` (0: no limit) split it into parts (module docstring); ``on_split`` is
    called with the closed part's and the new part's storage file names at each split."""

    def __init__(self, path: str | Path, storage: str = "mcap", *, max_bytes: int = 0, max_duration_ns: int = 0,
                 on_split: Optional[Callable[[str, str], None]] = None):
        self.path = Path(path)
        if storage not in STORAGES:
            raise BagError(f"{self.path}: unknown storage '{storage}' (known: {', '.join(STORAGES)})")
        if self.path.exists():
            raise BagError(f"{self.path}: output exists already (a bag is never overwritten)")
        if max_bytes < 0 or max_duration_ns < 0:
            raise BagError(f"{self.path}: split limits must be >= 0 (got {max_bytes} bytes, {max_duration_ns} ns)")
        self.storage = storage
        self.max_bytes, self.max_duration_ns, self.on_split = int(max_bytes), int(max_duration_ns), on_split
        self.split = bool(self.max_bytes or self.max_duration_ns)
        self.counts: dict[str, int] = {}
        self.parts: list[dict] = []    # split bags: the metadata of every closed part, in order
        self._topics: dict[str, tuple[str, list]] = {}   # topic -> (type, QoS): registered again in each part
        self._custom: dict[str, str] = {DISTRO_KEY: DISTRO}
        self._conns: dict = {}
        self._closed = False
        self._part_dir: Optional[Path] = None
        self._part_bytes = self._part_messages = 0
        self._part_start: Optional[int] = None
        if self.split:
            try:
                self.path.mkdir(parents=True)
            except OSError as exc:
                raise BagError(f"{self.path}: cannot create bag ({exc})") from None
            self._part_dir = self.path / f"{self.path.name}_0"
        self._writer = self._open_writer(self._part_dir or self.path)

    def _open_writer(self, directory: Path) -> Writer:
        try:
            writer = Writer(directory, version=9, storage_plugin=STORAGES[self.storage])
            writer.open()
        except (WriterError, OSError) as exc:
            raise BagError(f"{self.path}: cannot create bag ({exc})") from None
        for key, value in self._custom.items():
            writer.set_custom_data(key, value)
        return writer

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
        self._topics[topic] = (msgtype, qos)
        self._add_connection(topic)
        self.counts[topic] = 0

    def _add_connection(self, topic: str) -> None:
        msgtype, qos = self._topics[topic]
        try:
            self._conns[topic] = self._writer.add_connection(topic, msgtype, typestore=TYPESTORE,
                                                             offered_qos_profiles=qos)
        except OSError as exc:
            self._fail(exc, topic)

    def has_topic(self, topic: str) -> bool:
        return topic in self._conns

    def write(self, topic: str, stamp_ns: int, raw: bytes) -> None:
        self._check_open(topic)
        if topic not in self._conns:
            raise BagError(f"{self.path}: topic '{topic}' was never added")
        stamp_ns = int(stamp_ns)
        if self.split and self._part_messages and self._part_full(stamp_ns):
            self._next_part(topic)
        try:
            self._writer.write(self._conns[topic], stamp_ns, raw)
        except OSError as exc:
            self._fail(exc, topic)
        self.counts[topic] += 1
        self._part_messages += 1
        self._part_bytes += len(raw)
        self._part_start = stamp_ns if self._part_start is None else min(self._part_start, stamp_ns)

    def _part_full(self, stamp_ns: int) -> bool:
        """rosbag2's rule, before a write: the part holds max_bytes, or this message is more than
        max_duration_ns after its first one. Size counts message data (rosbags keeps up to 1 MiB of a part
        in memory, so its file size lags)."""
        return bool((self.max_bytes and self._part_bytes >= self.max_bytes)
                    or (self.max_duration_ns and stamp_ns - self._part_start > self.max_duration_ns))

    def _next_part(self, topic: str) -> None:
        closed = self._close_part()
        self._part_dir = self.path / f"{self.path.name}_{len(self.parts)}"
        self._part_bytes = self._part_messages = 0
        self._part_start = None
        self._writer = self._open_writer(self._part_dir)
        self._conns = {}
        for name in self._topics:
            self._add_connection(name)
        if self.on_split is not None:
            self.on_split(closed, self._storage_name(self._part_dir))

    def _storage_name(self, part_dir: Path) -> str:
        return f"{part_dir.name}.{'db3' if self.storage == 'sqlite3' else 'mcap'}"

    def _close_part(self) -> str:
        """Close the current part, move its storage file up into the bag, rewrite the bag's metadata.yaml."""
        try:
            self._writer.close()
            name = self._storage_name(self._part_dir)
            meta = yaml.safe_load((self._part_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
            (self._part_dir / name).replace(self.path / name)
            (self._part_dir / "metadata.yaml").unlink()
            self._part_dir.rmdir()
        except (OSError, WriterError, yaml.YAMLError, KeyError, TypeError) as exc:
            raise BagError(f"{self.path}: cannot finish part {self._part_dir.name} ({exc})") from None
        self.parts.append(meta)
        self._write_metadata()
        return name

    def _write_metadata(self) -> None:
        """One metadata.yaml for every closed part, as rosbag2 writes it for a split bag."""
        topics: dict[str, dict] = {}
        for part in self.parts:
            for entry in part.get("topics_with_message_count") or []:
                name = entry["topic_metadata"]["name"]
                if name in topics:
                    topics[name]["message_count"] += entry["message_count"]
                else:
                    topics[name] = {"topic_metadata": entry["topic_metadata"], "message_count": entry["message_count"]}
        files = [f for part in self.parts for f in part["files"]]
        used = [f for f in files if f["message_count"]]
        start = min((f["starting_time"]["nanoseconds_since_epoch"] for f in used), default=2**63 - 1)
        end = max((f["starting_time"]["nanoseconds_since_epoch"] + f["duration"]["nanoseconds"] for f in used),
                  default=start)
        info = {
            **self.parts[0],
            "relative_file_paths": [f["path"] for f in files],
            "duration": {"nanoseconds": max(0, end - start)},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(f["message_count"] for f in files),
            "topics_with_message_count": list(topics.values()),
            "files": files,
            "custom_data": dict(self._custom),
        }
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
        tmp.replace(self.path / "metadata.yaml")

    def set_custom_data(self, key: str, value: str) -> None:
        if not isinstance(value, str):
            raise BagError(f"{self.path}: custom data '{key}' must be a string, got {type(value).__name__}")
        self._custom[key] = value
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
        if self.split:
            try:
                self._close_part()
                return
            except BagError:
                self._abort()
                raise
        try:
            self._writer.close()
        except (OSError, WriterError) as exc:
            self._abort()
            raise BagError(f"{self.path}: cannot finish the bag ({exc})") from None

    def _abort(self) -> None:
        try:
            self._writer.abort()
        except Exception:  # noqa: BLE001 - already failing; the first error is the one to report
            pass

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
