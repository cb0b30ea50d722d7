"""lifelong_planner over DDS: every planner of `llm-nar lifelong` answers a lifelong state in the node, moves robots
with a task towards their errands, and never moves an offline robot or sends anyone into a blocked cell."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from std_msgs.msg import String

from llm_nar_ros.core.env import resolve_joint_action
from llm_nar_ros.core.grid import ACTION_DELTAS, GridMap
from llm_nar_ros.core.messages import validate
from llm_nar_ros.nodes.common import LATCHED_QOS

ROOT = Path(__file__).resolve().parents[2]
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"
ROWS = [".....", ".....", ".....", "....."]


def lifelong_params(tmp_path: Path, planner: str) -> Path:
    doc = yaml.safe_load(ROOM.read_text())
    doc["/**"]["ros__parameters"]["mode"] = "lifelong"
    doc["/**/lifelong_planner"] = {"ros__parameters": {"planner": planner, "time_limit_s": 0.5}}
    path = tmp_path / f"lifelong-{planner}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def state(step: int, positions, goals, tasks, offline=(), blocked=()) -> dict:
    return validate("state", {
        "episode": "life-1", "step": step, "stamp": 0.0, "robots": ["limo1", "limo2", "limo3", "limo4"],
        "positions": [list(p) for p in positions], "goals": [list(g) for g in goals], "t_max": 1000, "done": False,
        "mode": "lifelong", "tasks": list(tasks), "offline": list(offline), "blocked": [list(c) for c in blocked]})


@pytest.mark.slow
@pytest.mark.parametrize("planner", ["pibt", "pibt_lns", "nar", "lacam", "lacam_nar", "cbs"])
def test_every_lifelong_planner_runs_in_the_node(launch, probe, tmp_path, planner):
    node = launch("lifelong_planner", params=lifelong_params(tmp_path, planner))
    actions = probe.collect(String, "mapf/joint_action", LATCHED_QOS)
    pub = probe.node.create_publisher(String, "mapf/state", LATCHED_QOS)
    probe.spin_until(lambda: "lifelong_planner ready" in node.output() or node.proc.poll() is not None, 120,
                     "the planner's ready line")
    assert node.proc.poll() is None, node.output()
    probe.wait_for_subscriber(pub, 60)
    grid = GridMap.from_rows(ROWS)
    # limo1 and limo3 have tasks; limo2 is offline at (4, 0) with (3, 0) blocked; limo4 has no task
    positions = [(0, 0), (4, 0), (0, 3), (4, 3)]
    goals = [(4, 1), (4, 0), (0, 1), (4, 3)]
    blocked = [(3, 0), (4, 0)]
    seen = []
    for step in range(6):
        s = state(step, positions, goals, ["t1", None, "t3", None], offline=["limo2"], blocked=blocked)
        pub.publish(String(data=json.dumps(s)))
        probe.spin_until(lambda k=step: any(json.loads(m.data)["step"] == k for m in actions), 60,
                         f"the joint action of step {step}")
        act = next(json.loads(m.data) for m in actions if json.loads(m.data)["step"] == step)
        assert act["planner"] == planner and len(act["actions"]) == 4
        assert act["actions"][1] == 0                                   # the offline robot never moves
        nxt = [(p[0] + ACTION_DELTAS[a][0], p[1] + ACTION_DELTAS[a][1]) for p, a in zip(positions, act["actions"])]
        assert not any(c in blocked for i, c in enumerate(nxt) if i != 1), (step, nxt)   # nobody into a blocked cell
        resolved, _, invalid, reverted = resolve_joint_action(grid, positions, act["actions"])
        assert not invalid and not reverted                             # the environment's rules hold already
        positions = [tuple(c) for c in resolved]
        seen.append(positions)
    # the robots with a task got closer to their errands
    dist = [abs(p[0] - g[0]) + abs(p[1] - g[1]) for p, g in zip(positions, goals)]
    assert dist[0] < 5 and dist[2] < 2, seen
