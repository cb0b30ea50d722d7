"""Recorded fleet runs as core types, and planners re-run on their recorded states (no ROS needed).

    steps = recorded_steps("run.bag")                 # mapf/state paired with mapf/joint_action
    for row in replay("run.bag", ExpertPlanner()):    # re-plan every recorded state
        print(row.step, row.recorded, row.recomputed)
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from ..core.errors import BagError, ConfigError
from ..core.fleet_config import FleetConfig
from ..core.grid import Cell
from ..core.messages import MessageError, parse
from .reader import BagReader

FLEET_KEY = "llm_nar_ros/fleet"  # custom data of a bag recorded by bag_record: the fleet block as JSON


@dataclass(frozen=True)
class RecordedStep:
    episode: str
    step: int
    stamp_ns: int
    positions: tuple[Cell, ...]
    done: bool
    recorded: Optional[tuple[int, ...]]  # the joint action recorded for this step (None: none was)
    planner: str = ""


@dataclass(frozen=True)
class StepComparison:
    episode: str
    step: int
    positions: tuple[Cell, ...]
    recorded: Optional[tuple[int, ...]]
    recomputed: tuple[int, ...]

    @property
    def same(self) -> bool:
        return self.recorded == self.recomputed


def fleet_config(bag: BagReader, params: str | Path | None = None) -> FleetConfig:
    """The fleet of a bag: from a params file if given, else from the bag's embedded fleet block."""
    if params is not None:
        from ..core.params_file import read_params

        return read_params(params)[1]
    text = bag.custom_data.get(FLEET_KEY)
    if text is None:
        raise BagError(f"{bag.path}: the bag has no embedded fleet configuration ('{FLEET_KEY}'); "
                       "give the params file it was recorded with")
    try:
        return FleetConfig.from_parameters(json.loads(text), f"{bag.path} ({FLEET_KEY})")
    except (json.JSONDecodeError, ConfigError) as exc:
        raise BagError(f"{bag.path}: bad embedded fleet configuration: {exc}") from None


def _json_messages(bag: BagReader, topic: str, kind: str):
    for _, msgtype, stamp, raw in bag.messages([topic]):
        if msgtype != "std_msgs/msg/String":
            raise BagError(f"{bag.path}: topic '{topic}' has type '{msgtype}', expected std_msgs/msg/String")
        try:
            yield stamp, parse(kind, bag.deserialize(raw, msgtype).data)
        except MessageError as exc:
            raise BagError(f"{bag.path}: topic '{topic}' at {stamp} ns: {exc}") from None


def recorded_steps(path: str | Path) -> list[RecordedStep]:
    """Every distinct recorded state (episode, step) in time order, with the joint action of that step."""
    with BagReader(path) as bag:
        actions: dict[tuple[str, int], dict] = {}
        if _has(bag, "mapf/joint_action"):
            for _, payload in _json_messages(bag, "mapf/joint_action", "joint_action"):
                actions.setdefault((payload["episode"], payload["step"]), payload)
        steps: list[RecordedStep] = []
        seen = set()
        for stamp, state in _json_messages(bag, "mapf/state", "state"):
            key = (state["episode"], state["step"])
            if key in seen:
                continue  # latched re-deliveries
            seen.add(key)
            act = actions.get(key)
            steps.append(RecordedStep(state["episode"], state["step"], stamp,
                                      tuple(tuple(p) for p in state["positions"]), state["done"],
                                      tuple(act["actions"]) if act else None, act["planner"] if act else ""))
    return steps


def _has(bag: BagReader, topic: str) -> bool:
    return topic in bag.topics or "/" + topic in bag.topics


def replay(path: str | Path, planner, params: str | Path | None = None) -> list[StepComparison]:
    """Re-run ``planner`` (a ``planners.Planner``: reset per recorded episode on the bag's fleet, then asked
    for each step) on every recorded state that was not final; compare with the recorded action."""
    with BagReader(path) as bag:
        config = fleet_config(bag, params)
    steps = recorded_steps(path)
    if not steps:
        raise BagError(f"{path}: no mapf/state messages to replay")
    out: list[StepComparison] = []
    current = None
    for s in steps:
        if s.done:
            continue
        if len(s.positions) != len(config.robots):
            raise BagError(f"{path}: episode {s.episode} step {s.step} has {len(s.positions)} positions for "
                           f"{len(config.robots)} robots")
        if s.episode != current:
            current = s.episode
            planner.reset(config.instance)
        out.append(StepComparison(s.episode, s.step, s.positions, s.recorded,
                                  tuple(planner.act(list(s.positions), s.step))))
    return out


def poses(path: str | Path) -> dict[str, list[tuple[float, float, float, float]]]:
    """Recorded mocap poses per robot: (time s, x m, y m, yaw rad) from ``mocap/<robot>/pose``, or from the
    fleet frames ``mocap/poses`` (``pose_topics: fleet``; robots in the order of the embedded fleet config,
    untracked entries left out)."""
    out: dict[str, list[tuple[float, float, float, float]]] = {}

    def add(robot: str, pose, stamp) -> None:
        q = pose.orientation
        yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
        t = stamp.sec + 1e-9 * stamp.nanosec
        out.setdefault(robot, []).append((t, pose.position.x, pose.position.y, yaw))

    with BagReader(path) as bag:
        names = [t for t in bag.topics if t.strip("/").startswith("mocap/") and t.endswith("/pose")]
        for topic, msgtype, _stamp, raw in bag.messages(names):
            msg = bag.deserialize(raw, msgtype)
            add(topic.strip("/").split("/")[1], msg.pose, msg.header.stamp)
        frames = [t for t in bag.topics if t.strip("/") == "mocap/poses"]
        if frames:
            robots = fleet_config(bag).robots
            for _topic, msgtype, _stamp, raw in bag.messages(frames):
                msg = bag.deserialize(raw, msgtype)
                for robot, pose in zip(robots, msg.poses):
                    if not (math.isnan(pose.position.x) or math.isnan(pose.position.y)):
                        add(robot, pose, msg.header.stamp)
    return out
