"""gnn_nar node over real DDS, fed states by hand, on the shipped weights (llm_nar_ros/weights/gnn_nar.pt, the
node's default checkpoint): its X_L, proposals and joint actions are the offline NAR planner's on the same states."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from std_msgs.msg import Float32MultiArray, String

from llm_nar_ros.core.messages import validate
from llm_nar_ros.core.params_file import read_params
from llm_nar_ros.nodes.common import LATCHED_QOS
from llm_nar_ros.nodes.feature_array import decode
from support.fleet_inputs import state_message

ROOT = Path(__file__).resolve().parents[2]
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"
INSTALLED_WEIGHTS = (ROOT / "install/llm_nar_ros/lib" / f"python{sys.version_info.major}.{sys.version_info.minor}"
                     / "site-packages/llm_nar_ros/weights/gnn_nar.pt")   # what the node loads by default
RANDOM8 = ROOT / "params" / "random-8-8-10_agents-4.yaml"  # has obstacles
ROOM_STARTS = [(0, 0), (4, 0), (0, 3), (4, 3)]
WAIT = 60.0  # s: deadline of every wait, reached only when something is broken, not on a busy machine


def offline(params=ROOM):
    """The offline NAR planner the node runs (``planners.nar``, the shipped weights, the params file's acting,
    seed and threads), reset to the fleet's instance as the node does at a new episode."""
    from llm_nar_ros.nar.checkpoint import DEFAULT_CHECKPOINT
    from llm_nar_ros.planners.nar import NarPlanner

    doc, cfg = read_params(params)
    opts = doc["/**/gnn_nar"]["ros__parameters"]
    planner = NarPlanner(DEFAULT_CHECKPOINT, acting=opts["acting"], seed=opts["seed"], threads=opts["threads"])
    planner.reset(cfg.instance)
    return planner


def start(launch, probe, params=ROOM, drive=False):
    # Node-targeted override: the params file's gnn_nar section would win over a plain -p drive:=...
    # No checkpoint: the node's default, the shipped weights of the installed package.
    node = launch("gnn_nar", "-p", f"gnn_nar:drive:={'true' if drive else 'false'}", params=params)
    box = {"features": probe.collect(Float32MultiArray, "mapf/nar/features", LATCHED_QOS),
           "proposal": probe.collect(String, "mapf/nar/proposal", LATCHED_QOS),
           "action": probe.collect(String, "mapf/joint_action", LATCHED_QOS)}
    pub = probe.node.create_publisher(String, "mapf/state", LATCHED_QOS)
    probe.wait_for_subscriber(pub, WAIT)  # the subscription exists once the checkpoint has loaded and run
    probe.wait_for_publisher("mapf/nar/proposal", WAIT)
    return node, pub, box


def test_features_and_proposal_answer_each_new_step(launch, probe):
    """X_L and the proposal of every new step, equal to the offline planner's on the same states (the shipped
    weights); a repeated step and a done state are not answered; not driving, nothing on mapf/joint_action."""
    from llm_nar_ros.nar.model import NarConfig

    node, pub, box = start(launch, probe)
    pub.publish(state_message(ROOM, 0, ROOM_STARTS))
    probe.spin_until(lambda: box["features"] and box["proposal"], WAIT, "features and proposal of step 0")
    feats = box["features"][0]
    dims = [(d.label, d.size, d.stride) for d in feats.layout.dim]
    width = NarConfig().feature_dim
    assert dims == [("agent", 4, 4 * width), ("feature", width, width), ("episode=ep-1;step=0", 1, 1)]
    assert len(feats.data) == 4 * width
    x = decode(feats)
    assert (x.episode, x.step, x.x.shape) == ("ep-1", 0, (4, width))
    proposal = validate("nar_proposal", json.loads(box["proposal"][0].data))
    assert (proposal["episode"], proposal["step"], proposal["planner"]) == ("ep-1", 0, "nar")
    assert len(proposal["actions"]) == 4 and len(proposal["proposed"]) == 4
    assert proposal["acting"] == "shielded" and proposal["inference_ms"] > 0
    # A repeat of the same step and a done state are not answered; the next step is.
    pub.publish(state_message(ROOM, 0, ROOM_STARTS))
    with pytest.raises(AssertionError):
        probe.spin_until(lambda: len(box["proposal"]) > 1, 1.0, "no answer to a repeated step")
    pub.publish(state_message(ROOM, 1, ROOM_STARTS, done=True))
    with pytest.raises(AssertionError):
        probe.spin_until(lambda: len(box["proposal"]) > 1, 1.0, "no answer to a done state")
    pub.publish(state_message(ROOM, 1, [(1, 0), (4, 0), (0, 3), (4, 3)]))
    probe.spin_until(lambda: len(box["proposal"]) > 1 and len(box["features"]) > 1, WAIT, "the answer to step 1")
    assert [json.loads(m.data)["step"] for m in box["proposal"]] == [0, 1]
    assert [decode(m).step for m in box["features"]] == [0, 1]
    # Not driving: nothing on mapf/joint_action.
    assert probe.node.count_publishers("mapf/joint_action") == 0 and not box["action"]
    assert node.proc.poll() is None
    assert "gnn_nar ready" in node.output() and "not driving" in node.output()
    assert "checkpoint " + str(INSTALLED_WEIGHTS) in node.output(), node.output()
    # The offline planner on the same two states gives the same X_L, proposal and actions.
    planner = offline()
    for k, positions in enumerate([ROOM_STARTS, [(1, 0), (4, 0), (0, 3), (4, 3)]]):
        actions = planner.act(positions, k)
        proposal = json.loads(box["proposal"][k].data)
        assert (proposal["actions"], proposal["proposed"]) == (actions, planner.last_proposal), k
        assert np.array_equal(decode(box["features"][k]).x, planner.last_features), k


def test_drive_publishes_the_joint_action_of_the_same_step(launch, probe):
    """drive:=true through a whole episode, each state the one the previous joint action leads to: every joint
    action is that step's proposal and the offline planner's on the same state, and the shipped weights bring
    the four robots home within t_max (as offline)."""
    from llm_nar_ros.core.env import resolve_joint_action

    node, pub, box = start(launch, probe, drive=True)
    probe.wait_for_publisher("mapf/joint_action", WAIT)
    _, cfg = read_params(ROOM)
    planner = offline()
    positions = [tuple(p) for p in ROOM_STARTS]
    assert positions == list(cfg.instance.starts)
    for step in range(cfg.t_max):
        pub.publish(state_message(ROOM, step, positions, episode="ep-drive"))
        probe.spin_until(lambda step=step: len(box["action"]) > step and len(box["proposal"]) > step, WAIT,
                         f"the joint action of step {step}")
        action = validate("joint_action", json.loads(box["action"][step].data))
        proposal = json.loads(box["proposal"][step].data)
        assert (action["episode"], action["step"], action["planner"]) == ("ep-drive", step, "nar")
        assert action["actions"] == proposal["actions"] == planner.act(positions, step), (step, positions)
        positions, _, invalid, reverted = resolve_joint_action(cfg.instance.grid, positions, action["actions"])
        assert not invalid and not reverted, step
        if positions == list(cfg.instance.goals):
            break
    assert positions == list(cfg.instance.goals), "the shipped weights did not bring the fleet home"
    assert node.proc.poll() is None


def _bad_checkpoint(kind, tmp_path):
    path = tmp_path / f"{kind}.pt"
    if kind == "corrupt":
        path.write_bytes(b"this is not a torch file")
    elif kind == "mismatched":  # weights of one configuration stored under another
        import torch

        from llm_nar_ros.nar.checkpoint import FORMAT
        from llm_nar_ros.nar.model import GnnNar, NarConfig

        torch.save({"format": FORMAT, "config": NarConfig(feature_dim=64).as_dict(),
                    "state_dict": GnnNar(NarConfig()).state_dict(), "meta": {}}, path)
    return path


@pytest.mark.parametrize("kind,why", [("missing", "no such checkpoint file"),
                                      ("corrupt", "not a readable checkpoint"),
                                      ("mismatched", "weights do not fit")])
def test_a_bad_checkpoint_stops_the_node_naming_the_file(launch, probe, tmp_path, kind, why):
    path = _bad_checkpoint(kind, tmp_path)
    node = launch("gnn_nar", "-p", f"checkpoint:={path}", params=ROOM)
    assert node.proc.wait(timeout=WAIT) == 2
    out = node.output()
    assert "error: parameter 'checkpoint'" in out and str(path) in out and why in out, out


def test_a_robot_on_an_obstacle_is_dropped_and_the_next_state_answered(launch, probe):
    _, cfg = read_params(RANDOM8)
    grid = cfg.instance.grid
    obstacle = next((x, y) for y in range(grid.height) for x in range(grid.width) if not grid.is_free((x, y)))
    starts = list(cfg.instance.starts)
    node, pub, box = start(launch, probe, params=RANDOM8)
    bad = starts[:2] + [obstacle] + starts[3:]
    pub.publish(state_message(RANDOM8, 0, bad))
    probe.spin_until(lambda: "dropped mapf/state" in node.output(), WAIT, "the warning about the bad state")
    out = node.output()
    assert "robot 'limo3'" in out and "on an obstacle" in out and str(obstacle) in out, out
    assert not box["proposal"] and node.proc.poll() is None
    pub.publish(state_message(RANDOM8, 0, starts))
    probe.spin_until(lambda: box["proposal"] and box["features"], WAIT, "the answer to the good state")
    assert json.loads(box["proposal"][0].data)["step"] == 0 and decode(box["features"][0]).step == 0
    assert node.proc.poll() is None
