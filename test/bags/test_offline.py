"""Offline library: recorded states and joint actions as core types, planners re-run on them, bad bags."""

import json
from pathlib import Path

import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from llm_nar_ros.bags.offline import FLEET_KEY, recorded_steps, replay
from llm_nar_ros.bags.reader import TYPESTORE, BagReader
from llm_nar_ros.cli import main
from llm_nar_ros.core.errors import BagError
from llm_nar_ros.core.params_file import read_params
from llm_nar_ros.core.plan import plan_actions
from llm_nar_ros.planners.expert import ExpertPlanner

ROOT = Path(__file__).resolve().parents[2]
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"
STRING = "std_msgs/msg/String"


def _raw(text: str) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(TYPESTORE.types[STRING](data=text), STRING))


def write_episode_bag(path: Path, *, tamper_step: int | None = None, embed: bool = True) -> list[list[int]]:
    """A bag like bag_record's: states and the expert's joint actions of the room episode (CBS plan)."""
    doc, cfg = read_params(ROOM)
    planner = ExpertPlanner()
    planner.reset(cfg.instance)
    paths = planner.paths
    makespan = max(len(p) for p in paths) - 1
    w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    if embed:
        w.set_custom_data(FLEET_KEY, json.dumps(doc["/**"]["ros__parameters"]))
    cs = w.add_connection("/mapf/state", STRING, typestore=TYPESTORE)
    ca = w.add_connection("/mapf/joint_action", STRING, typestore=TYPESTORE)
    sent = []
    t = 1_000_000_000
    for k in range(makespan + 1):
        positions = [list(p[min(k, len(p) - 1)]) for p in paths]
        state = {"episode": "ep", "step": k, "stamp": t / 1e9, "robots": list(cfg.robots), "positions": positions,
                 "goals": [list(g) for g in cfg.goals], "t_max": cfg.t_max, "done": k == makespan}
        w.write(cs, t, _raw(json.dumps(state)))
        w.write(cs, t + 1000, _raw(json.dumps(state)))  # a latched re-delivery
        if k < makespan:
            actions = plan_actions(paths, k)
            if k == tamper_step:
                actions = [0] * len(actions)
            sent.append(actions)
            w.write(ca, t + 2_000_000, _raw(json.dumps({"episode": "ep", "step": k, "actions": actions,
                                                        "planner": "expert"})))
        t += 500_000_000
    w.close()
    return sent


def test_recorded_steps_pair_states_with_their_actions(tmp_path):
    sent = write_episode_bag(tmp_path / "b")
    steps = recorded_steps(tmp_path / "b")
    assert [s.step for s in steps] == list(range(len(sent) + 1))  # re-deliveries dropped
    assert [list(s.recorded) for s in steps[:-1]] == sent and steps[-1].recorded is None
    assert steps[-1].done and steps[0].positions == ((0, 0), (4, 0), (0, 3), (4, 3))


def test_replay_recomputes_the_same_joint_actions(tmp_path):
    write_episode_bag(tmp_path / "b")
    rows = replay(tmp_path / "b", ExpertPlanner())
    assert rows and all(r.same for r in rows)


def test_replay_reports_a_differing_step(tmp_path, capsys):
    write_episode_bag(tmp_path / "b", tamper_step=2)
    rows = replay(tmp_path / "b", ExpertPlanner())
    assert [r.step for r in rows if not r.same] == [2]
    assert main(["replay", str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert "1 differ" in out and "   2  NO" in out
    assert main(["replay", str(tmp_path / "b"), "--strict"]) == 1


def test_replay_json_lines(tmp_path, capsys):
    write_episode_bag(tmp_path / "b")
    assert main(["replay", str(tmp_path / "b"), "--json"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert lines[-1]["differ"] == 0 and lines[-1]["steps"] == len(lines) - 1
    assert all(x["same"] for x in lines[:-1])


def test_missing_fleet_needs_a_params_file(tmp_path):
    write_episode_bag(tmp_path / "b", embed=False)
    with pytest.raises(BagError, match="no embedded fleet configuration"):
        replay(tmp_path / "b", ExpertPlanner())
    assert all(r.same for r in replay(tmp_path / "b", ExpertPlanner(), params=ROOM))


def test_bad_bags_give_clear_errors(tmp_path, capsys):
    with pytest.raises(BagError, match="no such bag"):
        BagReader(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="no metadata.yaml"):
        BagReader(tmp_path / "empty")
    write_episode_bag(tmp_path / "b")
    with BagReader(tmp_path / "b") as bag, pytest.raises(BagError, match=r"no topic 'mocap/limo9/pose'"):
        list(bag.messages(["mocap/limo9/pose"]))
    # A truncated storage file.
    mcap = next((tmp_path / "b").glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    with pytest.raises(BagError, match=str(tmp_path / "b")):
        recorded_steps(tmp_path / "b")
    assert main(["replay", str(tmp_path / "b")]) == 2
    assert "error:" in capsys.readouterr().err


def test_other_distro_definitions_and_unknown_types_are_refused(tmp_path):
    w = Writer(tmp_path / "other", version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    w.add_connection("/mapf/state", STRING, msgdef="string data\nint32 extra", rihs01="RIHS01_" + "0" * 64)
    w.close()
    with pytest.raises(BagError, match=r"other.*topic '/mapf/state'.*other message definitions"):
        BagReader(tmp_path / "other")
    w = Writer(tmp_path / "unknown", version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    w.add_connection("/x", "foo_msgs/msg/Bar", msgdef="string data", rihs01="RIHS01_" + "1" * 64)
    w.close()
    with pytest.raises(BagError, match=r"topic '/x': unknown message type 'foo_msgs/msg/Bar'"):
        BagReader(tmp_path / "unknown")


def test_poses_come_from_fleet_frames_in_the_fleet_order(tmp_path):
    """pose_topics: fleet bags hold mocap/poses (PoseArray): each entry is its robot's pose; NaN = unseen."""
    import math

    from llm_nar_ros.bags.offline import poses

    doc, cfg = read_params(ROOM)
    w = Writer(tmp_path / "b", version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    w.set_custom_data(FLEET_KEY, json.dumps({**doc["/**"]["ros__parameters"], "pose_topics": "fleet"}))
    kind = "geometry_msgs/msg/PoseArray"
    conn = w.add_connection("/mocap/poses", kind, typestore=TYPESTORE)
    T = TYPESTORE.types
    for k in range(3):
        entries = [T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=math.nan if (i, k) == (1, 1) else 0.1 * i + k, y=1.0, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)) for i in range(4)]
        header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=10 + k, nanosec=0),
                                          frame_id="map")
        msg = T[kind](header=header, poses=entries)
        w.write(conn, (10 + k) * 1_000_000_000, bytes(TYPESTORE.serialize_cdr(msg, kind)))
    w.close()
    tracks = poses(tmp_path / "b")
    assert sorted(tracks) == sorted(cfg.robots)
    assert [t for t, *_ in tracks[cfg.robots[0]]] == [10.0, 11.0, 12.0]
    assert [round(x, 6) for _, x, _, _ in tracks[cfg.robots[2]]] == [0.2, 1.2, 2.2]
    assert len(tracks[cfg.robots[1]]) == 2                   # its frame-1 entry was NaN: not seen
