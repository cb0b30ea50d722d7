"""BagWriter: round trips through BagReader and the `mcap` library, refused outputs, a full disk, truncation."""

import json
from pathlib import Path

import pytest

from llm_nar_ros.bags.reader import TYPESTORE, BagReader
from llm_nar_ros.bags.writer import BagWriter, to_qos
from llm_nar_ros.core.errors import BagError

STRING, POSE = "std_msgs/msg/String", "geometry_msgs/msg/PoseStamped"


def string_raw(text: str) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(TYPESTORE.types[STRING](data=text), STRING))


def pose_raw(x: float) -> bytes:
    t = TYPESTORE.types
    msg = t[POSE](header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=1, nanosec=2),
                                                   frame_id="map"),
                  pose=t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=x, y=1.0, z=0.0),
                                                   orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0,
                                                                                                z=0.0, w=1.0)))
    return bytes(TYPESTORE.serialize_cdr(msg, POSE))


def write_sample(path: Path, storage: str = "mcap") -> list:
    sent = []
    with BagWriter(path, storage) as bag:
        bag.add_topic("/mapf/events", STRING, [{"history": 1, "depth": 10, "reliability": 1, "durability": 1}])
        bag.add_topic("/mocap/limo1/pose", POSE)
        bag.set_custom_data("llm_nar_ros/fleet", json.dumps({"robots": ["limo1"]}))
        for i in range(20):
            topic, raw = ("/mapf/events", string_raw(f"e{i}")) if i % 2 else ("/mocap/limo1/pose", pose_raw(0.1 * i))
            stamp = 1_000_000_000 + i * 10_000_000
            bag.write(topic, stamp, raw)
            sent.append((topic, stamp, raw))
    return sent


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_round_trip_with_bag_reader(tmp_path, storage):
    sent = write_sample(tmp_path / "b", storage)
    with BagReader(tmp_path / "b") as bag:
        assert {t: (i.msgtype, i.count) for t, i in bag.topics.items()} == {
            "/mapf/events": (STRING, 10), "/mocap/limo1/pose": (POSE, 10)}
        assert json.loads(bag.custom_data["llm_nar_ros/fleet"]) == {"robots": ["limo1"]}
        # rosbags has no option for metadata's ros_distro (writer.py says why): the distro is custom data.
        assert bag.custom_data["llm_nar_ros/ros_distro"] == "jazzy"
        got = [(t, s, r) for t, _, s, r in bag.messages()]
        assert got == sent
        assert bag.deserialize(got[1][2], STRING).data == "e1"
        qos = bag.topics["/mapf/events"].qos_profiles
        assert len(qos) == 1 and qos[0].durability.name == "TRANSIENT_LOCAL" and qos[0].depth == 10


def test_mcap_library_reads_the_same(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    sent = write_sample(tmp_path / "b")
    files = list((tmp_path / "b").glob("*.mcap"))
    assert len(files) == 1
    with files[0].open("rb") as fh:
        got = [(ch.topic, sc.name, m.log_time, bytes(m.data), d)
               for sc, ch, m, d in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    assert [(t, s, r) for t, _, s, r, _ in got] == sent
    assert {t: n for t, n, *_ in got} == {"/mapf/events": STRING, "/mocap/limo1/pose": POSE}
    assert got[1][4].data == "e1" and got[0][4].header.frame_id == "map"


def test_qos_from_rclpy_like_objects():
    class Duration:
        nanoseconds = 1_500_000_000

    class Profile:  # what rclpy's QoSProfile / TopicEndpointInfo.qos_profile look like
        history, depth, reliability, durability, liveliness = 1, 5, 2, 2, 1
        deadline = lifespan = liveliness_lease_duration = Duration()
        avoid_ros_namespace_conventions = False

    q = to_qos(Profile())
    assert (q.reliability.name, q.durability.name, q.depth, q.deadline.sec, q.deadline.nsec) == (
        "BEST_EFFORT", "VOLATILE", 5, 1, 500_000_000)


def test_existing_output_is_refused(tmp_path):
    (tmp_path / "b").mkdir()
    with pytest.raises(BagError, match=str(tmp_path / "b")):
        BagWriter(tmp_path / "b")
    with pytest.raises(BagError, match="unknown storage"):
        BagWriter(tmp_path / "c", "rosbag1")


def test_unknown_type_and_topic(tmp_path):
    with BagWriter(tmp_path / "b") as bag:
        with pytest.raises(BagError, match="unknown message type 'nope/msg/X'"):
            bag.add_topic("/a", "nope/msg/X")
        with pytest.raises(BagError, match="'/b' was never added"):
            bag.write("/b", 1, b"")


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_disk_full_closes_what_was_written(tmp_path, storage):
    bag = BagWriter(tmp_path / "b", storage)
    bag.add_topic("/mapf/events", STRING)
    for i in range(5):
        bag.write("/mapf/events", 1000 + i, string_raw(f"e{i}"))
    storage_writer = bag._writer.storage

    def full(*_):
        raise OSError(28, "No space left on device")

    storage_writer.write = full
    with pytest.raises(BagError, match=r"No space left.*stopped writing.*closed with the 5 messages"):
        bag.write("/mapf/events", 2000, string_raw("lost"))
    with pytest.raises(BagError, match="closed"):
        bag.write("/mapf/events", 2001, string_raw("lost"))
    bag.close()  # idempotent
    with BagReader(tmp_path / "b") as reader:
        assert [reader.deserialize(r, STRING).data for *_, r in reader.messages()] == [f"e{i}" for i in range(5)]


def test_truncated_mcap_names_the_file(tmp_path):
    write_sample(tmp_path / "b")
    (mcap,) = (tmp_path / "b").glob("*.mcap")
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    with pytest.raises(BagError, match=str(tmp_path / "b")):
        with BagReader(tmp_path / "b") as bag:
            list(bag.messages())
