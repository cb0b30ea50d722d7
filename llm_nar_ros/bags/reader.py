"""Read a rosbag2 directory with `rosbags`, with errors that name the file and the topic.

    with BagReader("run.bag") as bag:
        for topic, msgtype, stamp_ns, raw in bag.messages(["mapf/state"]):
            msg = bag.deserialize(raw, msgtype)

A split bag (one directory, several storage files listed in its metadata.yaml: bags/writer.py) reads as one. One
storage file of it (``run.bag/run.bag_1.mcap``, or any ``.mcap`` / ``.db3`` file) reads on its own, as
``ros2 bag play FILE`` does: its topics and QoS from the file, its custom data from the rosbag2 metadata record
the file carries.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator, Optional

from rosbags.rosbag2 import Reader, ReaderError
from rosbags.typesys import Stores, get_typestore

from ..core.errors import BagError

# Our messages are Jazzy's: a bag recorded with other definitions of a type is refused.
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
STORAGE_SUFFIXES = (".mcap", ".db3")


def embedded_metadata(path: Path) -> dict:
    """The rosbag2 metadata a storage file carries (rosbag2 and rosbags write it into every file they close: the
    MCAP metadata record "rosbag2", the sqlite3 table ``metadata``); {} when it has none."""
    import yaml

    text = None
    try:
        if path.suffix == ".mcap":
            from mcap.reader import make_reader

            with path.open("rb") as fh:
                for record in make_reader(fh).iter_metadata():
                    if record.name == "rosbag2":
                        text = record.metadata.get("serialized_metadata")
        else:
            import sqlite3

            with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
                row = db.execute("SELECT metadata FROM metadata ORDER BY rowid DESC LIMIT 1").fetchone()
            text = row[0] if row else None
        meta = yaml.safe_load(text) if text else {}
    except Exception as exc:  # noqa: BLE001 - mcap, sqlite3 and yaml raise their own types for damaged files
        raise BagError(f"{path}: cannot read the rosbag2 metadata it carries ({type(exc).__name__}: {exc})") from None
    return (meta.get("rosbag2_bagfile_information", meta) if isinstance(meta, dict) else {}) or {}


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str
    count: int
    qos_profiles: tuple  # rosbags Qos objects as offered by the recorder's publishers


class BagReader:
    """A rosbag2 directory opened for reading (context manager)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"{self.path}: no such bag")
        self.single_file = self.path.is_file()
        if self.single_file and self.path.suffix not in STORAGE_SUFFIXES:
            raise BagError(f"{self.path}: not a rosbag2 storage file (known: {', '.join(STORAGE_SUFFIXES)})")
        if not self.single_file and not (self.path / "metadata.yaml").is_file():
            raise BagError(f"{self.path}: not a rosbag2 directory (no metadata.yaml)")
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except ReaderError as exc:
            raise BagError(f"{self.path}: cannot open bag ({exc})") from None
        except Exception as exc:  # noqa: BLE001 - rosbags raises plain errors for damaged storage files
            raise BagError(f"{self.path}: corrupt bag ({type(exc).__name__}: {exc})") from None
        self.topics: dict[str, TopicInfo] = {}
        for conn in self._reader.connections:
            self._check_type(conn)
            qos = tuple(getattr(conn.ext, "offered_qos_profiles", ()) or ())
            prev = self.topics.get(conn.topic)
            count = conn.msgcount + (prev.count if prev else 0)
            self.topics[conn.topic] = TopicInfo(conn.topic, conn.msgtype, count, qos)

    def _check_type(self, conn) -> None:
        if conn.msgtype not in TYPESTORE.types:
            raise BagError(f"{self.path}: topic '{conn.topic}': unknown message type '{conn.msgtype}'")
        digest = getattr(conn, "digest", "") or ""
        if digest.startswith("RIHS01_"):
            expected = TYPESTORE.hash_rihs01(conn.msgtype)
            if digest != expected:
                raise BagError(f"{self.path}: topic '{conn.topic}': type '{conn.msgtype}' was recorded with other "
                               f"message definitions (another ROS distro?): {digest} is not Jazzy's {expected}")

    @property
    def custom_data(self) -> dict:
        if self.single_file:
            return embedded_metadata(self.path).get("custom_data") or {}
        meta = getattr(getattr(self._reader, "storage", None), "metadata", None)
        return dict(getattr(meta, "custom", None) or {})

    @property
    def start_ns(self) -> int:
        return self._reader.start_time

    @property
    def end_ns(self) -> int:
        return self._reader.end_time

    def messages(self, topics: Optional[Iterable[str]] = None) -> Iterator[tuple[str, str, int, bytes]]:
        """(topic, msgtype, receive time in ns, raw CDR bytes) in time order; unknown topics are an error."""
        conns = self._reader.connections
        if topics is not None:
            wanted = list(topics)
            missing = [t for t in wanted if t not in self.topics and "/" + t not in self.topics]
            if missing:
                raise BagError(f"{self.path}: no topic {', '.join(map(repr, missing))} in the bag "
                               f"(it has {', '.join(sorted(self.topics))})")
            names = set(wanted) | {"/" + t for t in wanted}
            conns = [c for c in conns if c.topic in names]
            if not conns:
                return  # rosbags reads every connection when given none
        try:
            for conn, stamp, raw in self._reader.messages(connections=conns):
                yield conn.topic, conn.msgtype, stamp, bytes(raw)
        except (ReaderError, EOFError) as exc:
            raise BagError(f"{self.path}: the bag ends early or is damaged ({exc})") from None
        except Exception as exc:  # noqa: BLE001 - a truncated MCAP surfaces as various decoder errors
            raise BagError(f"{self.path}: the bag ends early or is damaged ({type(exc).__name__}: {exc})") from None

    def deserialize(self, raw: bytes, msgtype: str):
        try:
            return TYPESTORE.deserialize_cdr(raw, msgtype)
        except Exception as exc:  # noqa: BLE001
            raise BagError(f"{self.path}: a '{msgtype}' message does not deserialize ({exc})") from None

    def close(self) -> None:
        self._reader.close()

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
