"""The committed bags (test/data/bags/, recorded from real runs by scripts/record_test_bags.sh): they open
with rosbags and with the mcap reader, the recorded episode obeys the step rules, and the expert re-run
on every recorded state gives the recorded joint action."""

import collections
import json
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from llm_nar_ros.bags.offline import fleet_config, poses, recorded_steps, replay
from llm_nar_ros.bags.reader import BagReader
from llm_nar_ros.core.env import resolve_joint_action
from llm_nar_ros.core.messages import validate
from llm_nar_ros.planners.expert import ExpertPlanner

BAGS = sorted((Path(__file__).resolve().parents[1] / "data" / "bags").glob("*/metadata.yaml"))
IDS = [p.parent.name for p in BAGS]


def test_the_committed_bags_exist_and_are_small():
    assert {"room-5x4_agents-4", "empty-8-8_agents-4"} <= set(IDS)
    for meta in BAGS:
        assert sum(f.stat().st_size for f in meta.parent.iterdir()) < 2 * 1024 * 1024


@pytest.mark.parametrize("meta", BAGS, ids=IDS)
def test_rosbags_and_mcap_agree_on_types_and_counts(meta):
    with BagReader(meta.parent) as bag:
        ours = {t: (info.msgtype, info.count) for t, info in bag.topics.items()}
        cfg = fleet_config(bag)
    assert ours["/mapf/state"][0] == "std_msgs/msg/String"
    for robot in cfg.robots:
        assert ours[f"/mocap/{robot}/pose"][0] == "geometry_msgs/msg/PoseStamped"
        assert ours[f"/{robot}/cmd_vel"][0] == "geometry_msgs/msg/Twist"
    counts = collections.Counter()
    types = {}
    (mcap_file,) = meta.parent.glob("*.mcap")
    with mcap_file.open("rb") as fh:
        for schema, channel, _, _ in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            counts[channel.topic] += 1
            types[channel.topic] = schema.name
    assert {t: (types[t], counts[t]) for t in counts} == ours


@pytest.mark.parametrize("meta", BAGS, ids=IDS)
def test_recorded_episode_follows_the_step_rules_and_finishes(meta):
    with BagReader(meta.parent) as bag:
        cfg = fleet_config(bag)
        events = [json.loads(bag.deserialize(raw, t).data) for _, t, _, raw in bag.messages(["mapf/events"])]
    steps = recorded_steps(meta.parent)
    assert steps[0].step == 0 and steps[0].positions == cfg.starts
    for a, b in zip(steps, steps[1:]):
        assert b.step == a.step + 1
        nxt, _, invalid, reverted = resolve_joint_action(cfg.grid, a.positions, a.recorded)
        assert tuple(nxt) == b.positions and not invalid and not reverted
    assert steps[-1].done and steps[-1].positions == cfg.goals
    finish = [e for e in events if e["event"] == "episode_finish"]
    assert len(finish) == 1 and validate("events", finish[0])
    assert finish[0]["metrics"]["success_rate"] == 1.0 and finish[0]["metrics"]["executed_collisions"] == 0
    tracks = poses(meta.parent)
    assert set(tracks) == set(cfg.robots) and all(len(v) > 50 for v in tracks.values())


@pytest.mark.parametrize("meta", BAGS, ids=IDS)
def test_expert_replayed_on_recorded_states_gives_the_recorded_actions(meta):
    rows = replay(meta.parent, ExpertPlanner())
    assert len(rows) == len(recorded_steps(meta.parent)) - 1
    assert all(r.same for r in rows), [r for r in rows if not r.same]
