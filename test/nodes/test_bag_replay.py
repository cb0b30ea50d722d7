"""Recorded mocap poses replayed from a committed bag into live grid_state + expert: the graph declares the
same states and answers with the same joint actions as in the recorded run."""

import json
from pathlib import Path

from std_msgs.msg import String

from llm_nar_ros.bags.offline import recorded_steps
from llm_nar_ros.nodes.common import LATCHED_QOS

ROOT = Path(__file__).resolve().parents[2]
BAG = ROOT / "test" / "data" / "bags" / "room-5x4_agents-4"
PARAMS = ROOT / "params" / "room-5x4_agents-4.yaml"


def test_replayed_mocap_gives_the_recorded_states_and_actions(launch, probe):
    recorded = recorded_steps(BAG)
    states, actions = {}, {}
    probe.node.create_subscription(String, "mapf/state",
                                   lambda m: states.setdefault(json.loads(m.data)["step"], json.loads(m.data)),
                                   LATCHED_QOS)
    probe.node.create_subscription(String, "mapf/joint_action",
                                   lambda m: actions.setdefault(json.loads(m.data)["step"], json.loads(m.data)),
                                   LATCHED_QOS)
    sim = ("-p", "grid_state:use_sim_time:=true")
    launch("grid_state", *sim, "-p", "grid_state:start_delay_s:=0.5", params=PARAMS)
    launch("expert", "-p", "expert:use_sim_time:=true", params=PARAMS)
    topics = "[" + ",".join(f"mocap/limo{i}/pose" for i in range(1, 5)) + "]"
    launch("bag_play", "-p", f"bag:={BAG}", "-p", f"topics:={topics}", "-p", "publish_clock:=true",
           "-p", "rate:=2.0", "-p", "wait_for_subscribers:=1")
    last = recorded[-1].step
    probe.spin_until(lambda: last in states, 90, f"state {last} from the replayed poses")
    for rec in recorded:
        got = states[rec.step]
        assert tuple(map(tuple, got["positions"])) == rec.positions, rec.step
        if rec.recorded is not None:
            assert tuple(actions[rec.step]["actions"]) == rec.recorded, rec.step
    assert states[last]["done"] is True
