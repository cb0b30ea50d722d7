"""The shipped RViz2 config and Foxglove layout: installed, and pointed at what fleet_view publishes."""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from llm_nar_ros.nodes.common import LATCHED_QOS
from llm_nar_ros.nodes.fleet_view import MARKERS_TOPIC

ROOT = Path(__file__).resolve().parents[1]
SHARE = ROOT / "install" / "llm_nar_ros" / "share" / "llm_nar_ros"


def test_the_views_are_installed_beside_the_package():
    for rel in ("rviz/fleet.rviz", "foxglove/fleet_layout.json"):
        assert (SHARE / rel).read_bytes() == (ROOT / rel).read_bytes(), f"{rel}: run `make build`"


def test_rviz_shows_the_latched_markers_and_tf_in_the_map_frame():
    config = yaml.safe_load((ROOT / "rviz/fleet.rviz").read_text())
    manager = config["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "map"
    displays = {d["Class"]: d for d in manager["Displays"]}
    markers = displays["rviz_default_plugins/MarkerArray"]
    assert markers["Enabled"] and markers["Topic"]["Value"] == "/" + MARKERS_TOPIC
    # A volatile RViz subscription would miss the latched array published before RViz started.
    assert LATCHED_QOS.durability.name == "TRANSIENT_LOCAL"
    assert markers["Topic"]["Durability Policy"] == "Transient Local"
    assert markers["Topic"]["Reliability Policy"] == "Reliable"
    assert displays["rviz_default_plugins/TF"]["Enabled"]


def test_rviz_goal_tool_sends_goal_poses_to_the_task_manager():
    """The "2D Goal Pose" tool (SetGoal) publishes on the task_manager's goal_pose topic, in the fixed frame (map),
    with RViz2's QoS for it (rclcpp::QoS(5): reliable, volatile), which the node's subscription matches."""
    from llm_nar_ros.nodes.task_manager import GOAL_POSE_QOS

    config = yaml.safe_load((ROOT / "rviz/fleet.rviz").read_text())
    tools = {t["Class"]: t for t in config["Visualization Manager"]["Tools"]}
    topic = tools["rviz_default_plugins/SetGoal"]["Topic"]
    assert topic["Value"] == "/goal_pose"
    assert (topic["Reliability Policy"], topic["Durability Policy"], topic["Depth"]) == ("Reliable", "Volatile", 5)
    assert (GOAL_POSE_QOS.reliability.name, GOAL_POSE_QOS.durability.name, GOAL_POSE_QOS.depth) == \
        ("RELIABLE", "VOLATILE", 5)


def test_foxglove_layout_has_a_3d_panel_of_the_fleet_and_the_events():
    layout = json.loads((ROOT / "foxglove/fleet_layout.json").read_text())
    panels = layout["configById"]
    (scene,) = [v for k, v in panels.items() if k.startswith("3D!")]
    assert scene["followTf"] == "map" and scene["topics"]["/" + MARKERS_TOPIC]["visible"]
    raw = [v["topicPath"] for k, v in panels.items() if k.startswith("RawMessages!")]
    assert "/mapf/events" in raw

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)  # every configured panel is on screen
