"""fleet_view over real DDS: the markers and TF of a small live graph, recorded by bag_record and decoded
from the MCAP file with mcap-ros2-support, checked against the recorded mapf/state and the map."""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import pytest
import yaml

from support.fleet_inputs import state_payload

ROOT = Path(__file__).resolve().parents[2]
PARAMS = ROOT / "params" / "random-8-8-10_agents-4.yaml"   # obstacles, 4 robots, mocap noise 0.002 m
WAIT = 60.0  # s: deadline of every wait, reached only when something is broken, not on a busy machine
ADD, DELETE = 0, 2


def fleet_params() -> tuple[dict, dict]:
    doc = yaml.safe_load(PARAMS.read_text())
    return doc["/**"]["ros__parameters"], doc["/**/mocap"]["ros__parameters"]


def centre(cell, size: float, origin) -> tuple[float, float]:
    """origin + (x + 0.5, y + 0.5) * cell_size (DESIGN.md section 2), computed here, not by the package."""
    return (origin[0] + (cell[0] + 0.5) * size, origin[1] + (cell[1] + 0.5) * size)


def flat(points) -> list[float]:
    """[(x, y), ...] -> [x, y, ...] (pytest.approx compares flat sequences only)."""
    return [v for p in points for v in p]


def decode(bag: Path, topics: list[str]) -> dict[str, list]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (path,) = bag.glob("*.mcap")
    out: dict[str, list] = {t: [] for t in topics}
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, _, msg in reader.iter_decoded_messages(topics=topics):
            out[channel.topic].append((schema.name, msg))
    return out


def wait_log(node, text: str, timeout: float = WAIT) -> None:
    deadline = time.monotonic() + timeout
    while text not in node.output():
        assert node.proc.poll() is None, node.output()
        assert time.monotonic() < deadline, f"no '{text}' in:\n{node.output()}"
        time.sleep(0.05)


@pytest.mark.slow
def test_recorded_markers_and_tf_match_the_recorded_state(launch, probe, tmp_path):
    from rosbags.typesys import Stores, get_typestore
    from tf2_msgs.msg import TFMessage  # the vendored one (make build), as in fleet_view
    from visualization_msgs.msg import MarkerArray

    from llm_nar_ros.nodes.common import LATCHED_QOS

    fleet, mocap = fleet_params()
    size, origin, robots = fleet["cell_size"], fleet["map_origin"], fleet["robots"]
    bag = tmp_path / "view.bag"
    rec = launch("bag_record", "-p", f"output:={bag}", params=PARAMS)
    wait_log(rec, "recording")
    # No dispatcher: the robots stand on their starts, grid_state declares step 0 (and, the robots never
    # moving, would end the episode after step_timeout_s: far beyond this test), the expert answers it with
    # a joint action and its plan, and fleet_view draws all of it.
    for exe, args in (("kinematic_sim", ()), ("mocap", ()), ("grid_state", ("-p", "step_timeout_s:=600.0")),
                      ("expert", ()), ("fleet_view", ())):
        launch(exe, *args, params=PARAMS)
    arrays = probe.collect(MarkerArray, "mapf/markers", LATCHED_QOS)
    children = {f"{r}/{f}" for r in robots for f in ("base_link", "truth")}
    seen: set = set()
    probe.node.create_subscription(TFMessage, "/tf", lambda m: seen.update(t.child_frame_id for t in m.transforms), 100)

    def drawn(ns: str) -> bool:
        return any(m.ns == ns and m.action == ADD for a in arrays for m in a.markers)

    probe.spin_until(lambda: drawn("paths") and drawn("next_cells"), WAIT, "markers with paths and next cells")
    for topic in ("/tf", "/mapf/markers", "/mapf/plan", "/mapf/joint_action"):
        wait_log(rec, f"first message on {topic}")
    # Over DDS the vendored tf2_msgs announces the type hash of the real one (rosbags' Jazzy typestore).
    (info,) = [i for i in probe.node.get_publishers_info_by_topic("/tf") if i.node_name == "fleet_view"]
    assert info.topic_type == "tf2_msgs/msg/TFMessage"
    real_hash = get_typestore(Stores.ROS2_JAZZY).hash_rihs01("tf2_msgs/msg/TFMessage")
    assert f"RIHS01_{info.topic_type_hash.value.hex()}" == real_hash
    # TF of every robot and its truth on the wire, then stop: the recorder drains what DDS delivered.
    probe.spin_until(lambda: seen >= children, WAIT, f"TF of {sorted(children)}")
    rec.proc.send_signal(signal.SIGINT)
    assert rec.proc.wait(timeout=WAIT) == 0, rec.output()

    got = decode(bag, ["/mapf/state", "/mapf/joint_action", "/mapf/plan", "/mapf/markers", "/tf"])
    assert {name for name, _ in got["/tf"]} == {"tf2_msgs/msg/TFMessage"}
    assert {name for name, _ in got["/mapf/markers"]} == {"visualization_msgs/msg/MarkerArray"}
    state = json.loads(got["/mapf/state"][-1][1].data)
    assert state["step"] == 0 and state["robots"] == robots and not state["done"]
    assert [tuple(p) for p in state["positions"]] == [tuple(fleet["starts"][i:i + 2]) for i in range(0, 8, 2)]
    action = json.loads(got["/mapf/joint_action"][-1][1].data)
    plan = json.loads(got["/mapf/plan"][-1][1].data)
    assert (action["step"], plan["step"]) == (0, 0)

    # The last array is the whole scene (every array is complete).
    last = {(m.ns, m.id): m for m in got["/mapf/markers"][-1][1].markers}
    for i, (cell, goal) in enumerate(zip(state["positions"], state["goals"])):
        robot, goal_marker = last[("robots", i)], last[("goals", i)]
        assert (robot.header.frame_id, robot.action) == ("map", ADD)
        assert (robot.pose.position.x, robot.pose.position.y) == pytest.approx(centre(cell, size, origin))
        assert (goal_marker.pose.position.x, goal_marker.pose.position.y) == pytest.approx(centre(goal, size, origin))
        dx, dy = {0: (0, 0), 1: (0, 1), 2: (0, -1), 3: (-1, 0), 4: (1, 0)}[action["actions"][i]]
        nxt = last[("next_cells", i)]
        assert nxt.action == ADD
        assert (nxt.pose.position.x, nxt.pose.position.y) == pytest.approx(
            centre((cell[0] + dx, cell[1] + dy), size, origin))
        path = last[("paths", i)]
        if len(plan["paths"][i]) > 1:
            assert path.action == ADD
            assert flat((p.x, p.y) for p in path.points) == pytest.approx(
                flat(centre(c, size, origin) for c in plan["paths"][i]))
            # From the robot's cell to its goal (the expert plans from the starts).
            assert (path.points[0].x, path.points[0].y) == pytest.approx(centre(cell, size, origin))
            assert (path.points[-1].x, path.points[-1].y) == pytest.approx(centre(goal, size, origin))
            # One colour per robot: its body and its path share it.
            assert (path.color.r, path.color.g, path.color.b) == pytest.approx(
                (robot.color.r, robot.color.g, robot.color.b))
        else:
            assert path.action == DELETE and tuple(cell) == tuple(goal)
    colours = {(last[("robots", i)].color.r, last[("robots", i)].color.g, last[("robots", i)].color.b)
               for i in range(len(robots))}
    assert len(colours) == len(robots)
    # Obstacles from the params' text rows (top row first), not from the package's map code.
    rows = fleet["map_rows"]
    blocked = {(x, len(rows) - 1 - r) for r, row in enumerate(rows) for x, ch in enumerate(row) if ch == "@"}
    obstacles = last[("obstacles", 0)]
    assert obstacles.action == ADD and len(obstacles.points) == len(blocked) > 0
    assert flat(sorted((p.x, p.y) for p in obstacles.points)) == pytest.approx(
        flat(sorted(centre(c, size, origin) for c in blocked)))

    # TF: map -> <robot>/base_link at the mocap pose (within its noise of the standing robot's cell centre),
    # map -> <robot>/truth exactly at it (the simulator has no noise here).
    tf = [t for _, m in got["/tf"] for t in m.transforms]
    tol = 6 * mocap["noise_std"]
    for i, name in enumerate(robots):
        x, y = centre(state["positions"][i], size, origin)
        for child, within in ((f"{name}/base_link", tol), (f"{name}/truth", 1e-9)):
            mine = [t for t in tf if t.child_frame_id == child]
            assert mine, f"no TF of {child} in the bag"
            assert {t.header.frame_id for t in mine} == {"map"}
            assert all(t.header.stamp.sec > 0 for t in mine)
            for t in mine:
                assert abs(t.transform.translation.x - x) <= within and abs(t.transform.translation.y - y) <= within
                q = t.transform.rotation
                assert q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2 == pytest.approx(1.0)
        # The noise is there: mocap is not a copy of the truth.
        assert any(t.transform.translation.x != x for t in tf if t.child_frame_id == f"{name}/base_link")
    # Body arrows ride on the robots' TF frames.
    assert last[("bodies", 0)].header.frame_id == f"{robots[0]}/base_link" and last[("bodies", 0)].frame_locked


def test_without_tf2_msgs_it_says_so_once_and_still_draws(launch, probe, ros_env):
    """A ROS setup without tf2_msgs (the PyPI wheels alone): markers only, and the log says why."""
    from std_msgs.msg import String
    from visualization_msgs.msg import MarkerArray

    from llm_nar_ros.nodes.common import LATCHED_QOS

    fleet, _ = fleet_params()
    for key in ("PYTHONPATH", "AMENT_PREFIX_PATH", "LD_LIBRARY_PATH"):
        ros_env[key] = ":".join(p for p in ros_env.get(key, "").split(":") if "tf2_msgs" not in p)
    view = launch("fleet_view", params=PARAMS)
    wait_log(view, "fleet_view ready")
    assert "TF off" in view.output() and view.output().count("no /tf, markers only") == 1, view.output()
    assert "tf2_msgs is not installed" in view.output(), view.output()
    arrays = probe.collect(MarkerArray, "mapf/markers", LATCHED_QOS)
    pub = probe.node.create_publisher(String, "mapf/state", LATCHED_QOS)
    state = state_payload(PARAMS, 0, episode="e1", stamp=1.0, t_max=24)
    starts = state["positions"]
    pub.publish(String(data=json.dumps(state)))
    probe.spin_until(lambda: arrays, WAIT, "a marker array")
    keys = {(m.ns, m.id) for m in arrays[-1].markers}
    assert ("robots", 3) in keys and ("goals", 0) in keys
    assert not any(ns == "bodies" for ns, _ in keys)  # no TF frames to lock arrows to
    # The same state again (a latched repeat) sends no second array.
    pub.publish(String(data=json.dumps(state)))
    moved = {**state, "step": 1, "positions": [[starts[0][0], starts[0][1] - 1]] + starts[1:]}
    pub.publish(String(data=json.dumps(moved)))
    probe.spin_until(lambda: len(arrays) >= 2, WAIT, "the array of the changed state")
    robot0 = [m for m in arrays[-1].markers if (m.ns, m.id) == ("robots", 0)][0]
    assert robot0.pose.position.y == pytest.approx(centre(moved["positions"][0], fleet["cell_size"],
                                                          fleet["map_origin"])[1])
    assert len(arrays) == 2
    # SIGINT ends the events executor's spin like every node's: exit 0.
    view.proc.send_signal(signal.SIGINT)
    assert view.proc.wait(timeout=WAIT) == 0, view.output()


def test_a_bag_with_tf_plays_the_rest_where_tf2_msgs_is_missing(launch, probe, ros_env, tmp_path):
    """bag_play of a recorded view (here written with rosbags' own Jazzy types) without tf2_msgs: /tf is
    left out with a warning and the other topics play; asked for by name, /tf is a start-up error."""
    from rosbags.typesys import Stores, get_typestore
    from std_msgs.msg import String

    from llm_nar_ros.bags.writer import BagWriter
    from llm_nar_ros.nodes.common import RELIABLE_QOS

    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    stamp = T["builtin_interfaces/msg/Time"](sec=1, nanosec=0)
    tf = T["tf2_msgs/msg/TFMessage"](transforms=[T["geometry_msgs/msg/TransformStamped"](
        header=T["std_msgs/msg/Header"](stamp=stamp, frame_id="map"), child_frame_id="limo1/base_link",
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=0.25, y=0.25, z=0.0),
            rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))])
    bag = tmp_path / "tf.bag"
    with BagWriter(bag) as writer:
        writer.add_topic("/tf", "tf2_msgs/msg/TFMessage", [RELIABLE_QOS])
        writer.add_topic("/mapf/events", "std_msgs/msg/String", [RELIABLE_QOS])
        for i in range(3):
            writer.write("/tf", (i + 1) * 10**8, bytes(store.serialize_cdr(tf, "tf2_msgs/msg/TFMessage")))
            writer.write("/mapf/events", (i + 1) * 10**8, bytes(store.serialize_cdr(
                T["std_msgs/msg/String"](data=f"event {i}"), "std_msgs/msg/String")))
    for key in ("PYTHONPATH", "AMENT_PREFIX_PATH", "LD_LIBRARY_PATH"):
        ros_env[key] = ":".join(p for p in ros_env.get(key, "").split(":") if "tf2_msgs" not in p)
    events = probe.collect(String, "mapf/events", RELIABLE_QOS)
    play = launch("bag_play", "-p", f"bag:={bag}", "-p", "wait_for_subscribers:=1")
    probe.spin_until(lambda: len(events) == 3 or play.proc.poll() is not None, WAIT, "three events played")
    assert [e.data for e in events] == ["event 0", "event 1", "event 2"], play.output()
    assert play.proc.wait(timeout=WAIT) == 0, play.output()
    assert "not playing /tf: tf2_msgs is not installed" in play.output()
    named = launch("bag_play", "-p", f"bag:={bag}", "-p", "topics:=[/tf]", name="named")
    assert named.proc.wait(timeout=WAIT) == 2, named.output()
    assert "parameter 'topics': '/tf': tf2_msgs is not installed" in named.output()


def test_a_lifelong_state_draws_task_ids_offline_robots_and_blocked_cells(launch, probe):
    """fleet_view of a lifelong graph: each robot with a task has its goal labelled with the task id, a robot
    without one has no goal, the offline robot is grey and labelled so, and the blocked cells are drawn; a
    later state where it is back and has a task redraws all of it."""
    from std_msgs.msg import String
    from visualization_msgs.msg import MarkerArray

    from llm_nar_ros.nodes.common import LATCHED_QOS

    fleet, _ = fleet_params()
    size, origin, robots = fleet["cell_size"], fleet["map_origin"], fleet["robots"]
    view = launch("fleet_view", "-p", "mode:=lifelong", "-p", "publish_tf:=false", params=PARAMS)
    wait_log(view, "fleet_view ready")
    arrays = probe.collect(MarkerArray, "mapf/markers", LATCHED_QOS)
    pub = probe.node.create_publisher(String, "mapf/state", LATCHED_QOS)
    state = state_payload(PARAMS, 0, episode="life", stamp=1.0)
    starts = state["positions"]
    errand = [starts[1][0], starts[1][1]]   # limo1's errand: limo2's start cell (any free cell does)
    lifelong = {**state, "mode": "lifelong", "goals": [errand] + starts[1:], "tasks": ["gen-3", None, None, None],
                "offline": [robots[3]], "blocked": [starts[3]]}
    pub.publish(String(data=json.dumps(lifelong)))
    probe.spin_until(lambda: arrays, WAIT, "a marker array")
    drawn = {(m.ns, m.id): m for m in arrays[-1].markers}
    goal, label = drawn[("goals", 0)], drawn[("goal_labels", 0)]
    assert goal.action == ADD and label.action == ADD and label.text == "gen-3"
    assert (label.pose.position.x, label.pose.position.y) == pytest.approx(centre(errand, size, origin))
    assert all(drawn[("goals", i)].action == DELETE and drawn[("goal_labels", i)].action == DELETE
               for i in (1, 2, 3))
    assert drawn[("labels", 3)].text == f"{robots[3]} (offline)" and drawn[("labels", 0)].text == robots[0]
    grey, own = drawn[("robots", 3)].color, drawn[("robots", 0)].color
    assert grey.r == grey.g == grey.b and not own.r == own.g == own.b   # the offline one grey, the others not
    blocked = drawn[("blocked", 0)]
    assert blocked.action == ADD
    assert [(p.x, p.y) for p in blocked.points] == [pytest.approx(centre(starts[3], size, origin))]
    back = {**lifelong, "step": 1, "tasks": ["gen-3", None, None, "gen-4"], "goals": [errand] + starts[1:],
            "offline": [], "blocked": []}
    pub.publish(String(data=json.dumps(back)))
    probe.spin_until(lambda: len(arrays) >= 2, WAIT, "the array of the next state")
    drawn = {(m.ns, m.id): m for m in arrays[-1].markers}
    assert drawn[("labels", 3)].text == robots[3] and drawn[("goal_labels", 3)].text == "gen-4"
    assert drawn[("blocked", 0)].action == DELETE


def test_under_tpg_the_robots_are_drawn_where_mapf_progress_has_them_with_their_window(launch, probe):
    """fleet_view of a TPG state: the state is a window request, the robots move on one by one; limo1 is drawn on
    the cell mapf/progress has it on (not the request's), with the rest of its mapf/window as its path, and a
    robot that waits says for whom."""
    from std_msgs.msg import String
    from visualization_msgs.msg import MarkerArray

    from llm_nar_ros.core.params_file import read_params
    from llm_nar_ros.nodes.common import LATCHED_QOS

    fleet, _ = fleet_params()
    size, origin, robots = fleet["cell_size"], fleet["map_origin"], fleet["robots"]
    grid = read_params(PARAMS)[1].grid
    view = launch("fleet_view", "-p", "publish_tf:=false", params=PARAMS)
    wait_log(view, "fleet_view ready")
    arrays = probe.collect(MarkerArray, "mapf/markers", LATCHED_QOS)
    pubs = {t: probe.node.create_publisher(String, t, LATCHED_QOS) for t in ("mapf/state", "mapf/window",
                                                                              "mapf/progress")}
    state = {**state_payload(PARAMS, 2, episode="tpg", stamp=1.0), "execution": "tpg", "window": 16}
    starts = [tuple(p) for p in state["positions"]]
    step1 = next(c for c in grid.neighbours(starts[0]) if c not in starts)
    step2 = next(c for c in grid.neighbours(step1) if c not in starts and c != starts[0])
    window = {"episode": "tpg", "step": 2, "planner": "lacam",
              "paths": [[list(starts[0]), list(step1), list(step2)]] + [[list(s)] for s in starts[1:]]}
    progress = {"episode": "tpg", "step": 2, "seq": 1, "stamp": 2.0, "robots": robots,
                "cells": [list(step1)] + [list(s) for s in starts[1:]], "targets": [list(step2)] + [None] * 3,
                "progress": [1, 0, 0, 0], "arrived": [1.5, 0.0, 0.0, 0.0],
                "waiting_for": [[], [robots[0]], [], []], "done": False}
    for topic, payload in (("mapf/state", state), ("mapf/window", window), ("mapf/progress", progress)):
        pubs[topic].publish(String(data=json.dumps(payload)))

    def drawn() -> dict:
        return {(m.ns, m.id): m for m in arrays[-1].markers} if arrays else {}

    probe.spin_until(lambda: drawn().get(("labels", 1)) is not None and "waits" in drawn()[("labels", 1)].text,
                     WAIT, "an array drawn from mapf/progress")
    scene = drawn()
    body = scene[("robots", 0)].pose.position
    assert (body.x, body.y) == pytest.approx(centre(step1, size, origin))
    assert [(p.x, p.y) for p in scene[("paths", 0)].points] == [pytest.approx(centre(c, size, origin))
                                                                 for c in (step1, step2)]
    nxt = scene[("next_cells", 0)].pose.position
    assert (nxt.x, nxt.y) == pytest.approx(centre(step2, size, origin))
    assert scene[("labels", 1)].text == f"{robots[1]} (waits for {robots[0]})"
    assert scene[("next_cells", 1)].action == DELETE and scene[("paths", 1)].action == DELETE
