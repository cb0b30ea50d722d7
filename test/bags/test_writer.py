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


EVENT_BYTES = len(string_raw("event 0000"))


def write_split(path: Path, storage: str = "mcap", n: int = 30, **limits) -> tuple[list, list]:
    """``n`` events, 1 ms apart, into a bag split by ``limits``; (what was written, the splits reported)."""
    sent, splits = [], []
    with BagWriter(path, storage, on_split=lambda closed, opened: splits.append((closed, opened)), **limits) as bag:
        bag.add_topic("/mapf/events", STRING, [{"history": 1, "depth": 10, "reliability": 1, "durability": 1}])
        bag.set_custom_data("llm_nar_ros/fleet", json.dumps({"robots": ["limo1"]}))
        for i in range(n):
            raw = string_raw(f"event {i:04d}")   # EVENT_BYTES each
            bag.write("/mapf/events", 1_000_000_000 + i * 1_000_000, raw)
            sent.append(("/mapf/events", 1_000_000_000 + i * 1_000_000, raw))
    return sent, splits


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_split_bag_has_rosbag2s_layout_reads_as_one_and_each_part_reads_alone(tmp_path, storage):
    """max_bytes of 10 messages: rosbag2's layout - one directory, b_0, b_1, b_2 storage files,
    one metadata.yaml listing them with the summed counts - that BagReader reads as one bag; each storage file
    also reads alone, with its share of the messages, the topic's QoS and the custom data it carries."""
    import yaml

    suffix = "mcap" if storage == "mcap" else "db3"
    sent, splits = write_split(tmp_path / "b", storage, max_bytes=10 * EVENT_BYTES)
    names = [f"b_{k}.{suffix}" for k in range(3)]
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == sorted(names + ["metadata.yaml"])
    assert splits == [(names[0], names[1]), (names[1], names[2])]
    meta = yaml.safe_load((tmp_path / "b" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["relative_file_paths"] == names and [f["path"] for f in meta["files"]] == names
    assert [f["message_count"] for f in meta["files"]] == [10, 10, 10] and meta["message_count"] == 30
    assert meta["topics_with_message_count"][0]["message_count"] == 30
    with BagReader(tmp_path / "b") as bag:
        assert [(t, s, r) for t, _, s, r in bag.messages()] == sent
        assert bag.topics["/mapf/events"].count == 30
        assert json.loads(bag.custom_data["llm_nar_ros/fleet"]) == {"robots": ["limo1"]}
    for k, name in enumerate(names):
        with BagReader(tmp_path / "b" / name) as part:
            assert [(t, s, r) for t, _, s, r in part.messages()] == sent[10 * k:10 * k + 10]
            assert part.start_ns == sent[10 * k][1]
            (qos,) = part.topics["/mapf/events"].qos_profiles
            assert qos.durability.name == "TRANSIENT_LOCAL"
            assert part.custom_data["llm_nar_ros/ros_distro"] == "jazzy"
            assert json.loads(part.custom_data["llm_nar_ros/fleet"]) == {"robots": ["limo1"]}


def test_a_bag_splits_by_message_time_as_rosbag2_does(tmp_path):
    """max_duration 4.5 ms on messages 1 ms apart: a new part when a message is more than 4.5 ms after the part's
    first one, so parts of 5 messages; no split when neither limit is set (today's single file)."""
    sent, splits = write_split(tmp_path / "b", max_duration_ns=4_500_000, n=12)
    assert [c for c, _ in splits] == ["b_0.mcap", "b_1.mcap"]
    with BagReader(tmp_path / "b") as bag:
        assert [(t, s, r) for t, _, s, r in bag.messages()] == sent
    counts = []
    for k in range(3):
        with BagReader(tmp_path / "b" / f"b_{k}.mcap") as part:
            counts.append(part.topics["/mapf/events"].count)
    assert counts == [5, 5, 2]
    write_split(tmp_path / "whole")
    assert sorted(p.name for p in (tmp_path / "whole").iterdir()) == ["metadata.yaml", "whole.mcap"]


def test_a_bag_killed_mid_run_keeps_its_closed_parts(tmp_path):
    """metadata.yaml is rewritten at each split: a recorder that never closes (SIGKILL) leaves a bag of the
    parts it closed, readable as it is."""
    bag = BagWriter(tmp_path / "b", max_bytes=10 * EVENT_BYTES)
    bag.add_topic("/mapf/events", STRING)
    for i in range(25):
        bag.write("/mapf/events", 1000 + i, string_raw(f"event {i:04d}"))
    with BagReader(tmp_path / "b") as reader:   # the open part b_2 is not listed yet
        texts = [reader.deserialize(r, STRING).data for *_, r in reader.messages()]
    assert texts == [f"event {i:04d}" for i in range(20)]
    bag.close()


def test_a_storage_file_that_is_not_one_is_refused_by_name(tmp_path):
    (tmp_path / "notes.txt").write_text("not a bag")
    with pytest.raises(BagError, match=r"notes.txt: not a rosbag2 storage file"):
        BagReader(tmp_path / "notes.txt")
    (tmp_path / "broken.mcap").write_bytes(b"\x89MCAP0\r\n garbage")
    with pytest.raises(BagError, match="broken.mcap"):
        BagReader(tmp_path / "broken.mcap")
