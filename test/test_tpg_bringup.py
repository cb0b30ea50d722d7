"""execution: tpg end to end: scripts/bringup.sh --execution tpg on the small room over real DDS, one robot held
by hand in kinematic_sim (its `hold_robot` parameter, the way an operator would set it).

The room's goals here make the dependencies plain: limo1 and limo2 drive along the bottom and the top row, limo4
along the middle row with limo3 one cell behind it (CBS's plan is the only optimal one). limo4 is held for 6 graph
seconds on its way: limo1 and limo2 keep moving (their progress on mapf/progress grows), limo3 waits for limo4
(mapf/progress names it; if limo4 stays held past grid_state's pin_after_s, limo3 is routed round it), nobody's
pose enters the cell limo4 stands in, and the episode ends with every robot on
its goal, no executed collision and no refusal, exit 0. Every wait is for a condition on the graph's own
messages."""

from __future__ import annotations

import json
import os
import signal
import subprocess
from pathlib import Path

import pytest
import yaml

from llm_nar_ros.domains import domain
from support.probe import Probe
from support.ros_env import isolated_env

ROOT = Path(__file__).resolve().parents[1]
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"
HOLD_S = 6.0


def corridor_params(path: Path) -> Path:
    doc = yaml.safe_load(ROOM.read_text())
    fleet = doc["/**"]["ros__parameters"]
    fleet["starts"] = [0, 0, 0, 3, 0, 1, 1, 1]
    fleet["goals"] = [4, 0, 4, 3, 3, 1, 4, 1]
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.mark.slow
def test_a_held_robot_holds_only_the_robots_that_need_its_cell(tmp_path, monkeypatch):
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import String

    from llm_nar_ros.core.grid import GridMap
    from llm_nar_ros.core.messages import parse
    from llm_nar_ros.qos import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS

    dom = domain("tests-graph", 3)   # test_graph.py takes 0, 2, 4-7, 11; lifelong 1; readme 10
    params = corridor_params(tmp_path / "corridor.yaml")
    grid = GridMap.from_rows(yaml.safe_load(params.read_text())["/**"]["ros__parameters"]["map_rows"], cell_size=0.6)
    logs = tmp_path / "logs"
    env = isolated_env(None)
    proc = subprocess.Popen([str(ROOT / "scripts/bringup.sh"), str(params), "--execution", "tpg", "--domain", str(dom),
                             "--speedup", "2", "--timeout", "240", "--log-dir", str(logs), "--no-picture"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(dom))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    robots = ["limo1", "limo2", "limo3", "limo4"]
    held, follower = robots.index("limo4"), robots.index("limo3")
    probe = None
    try:
        probe = Probe("test_tpg_operator")
        progress = probe.collect(String, "mapf/progress", LATCHED_QOS)
        events = probe.collect(String, "mapf/events", RELIABLE_QOS)
        latest: dict = {}
        shared: list = []      # (robot, cell) of a pose in the held robot's cell while it is held

        def on_pose(i: int, msg) -> None:
            latest[i] = grid.cell_at((msg.pose.position.x, msg.pose.position.y))
            if holding[0] and held in latest and i != held and latest[i] == latest[held]:
                shared.append((robots[i], latest[i]))

        holding = [False]
        for i, r in enumerate(robots):
            probe.node.create_subscription(PoseStamped, f"sim/{r}/pose", lambda m, i=i: on_pose(i, m), SENSOR_QOS)

        def named(event: str) -> list:
            return [e for e in (json.loads(m.data) for m in events) if e["event"] == event
                    and e.get("robot") == "limo4"]

        def ended() -> bool:
            return proc.poll() is not None

        probe.spin_until(lambda: ended() or any(parse("progress", m.data)["targets"][held] for m in progress), 180,
                         "limo4's first target on mapf/progress")
        assert not ended(), proc.communicate()
        (result,) = probe.set_parameters("/kinematic_sim", hold_robot=f"limo4:{HOLD_S}")
        assert result.successful, result.reason
        probe.spin_until(lambda: ended() or named("robot_delayed"), 60, "robot_delayed")
        assert named("robot_delayed"), "no robot_delayed event"
        holding[0] = True
        start = named("robot_delayed")[0]["stamp"]
        probe.spin_until(lambda: ended() or named("robot_released"), 60, "robot_released")
        holding[0] = False
        during = [p for p in (parse("progress", m.data) for m in progress) if start <= p["stamp"] <= start + HOLD_S]
        assert during, "no progress while limo4 was held"
        before = max((p for p in (parse("progress", m.data) for m in progress) if p["stamp"] < start),
                     key=lambda p: p["seq"])
        # limo1 and limo2 need none of limo4's cells: they went on while it was held ...
        for i in (robots.index("limo1"), robots.index("limo2")):
            assert max(p["progress"][i] for p in during) > before["progress"][i], (robots[i], before, during[-1])
        # ... limo3, one cell behind it, waited for it ...
        assert any("limo4" in p["waiting_for"][follower] for p in during), [p["waiting_for"] for p in during]
        # ... and no robot stood in limo4's cell.
        assert not shared, shared
        out, err = proc.communicate(timeout=240)
    finally:
        if probe is not None:
            probe.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            proc.communicate(timeout=60)
    assert proc.returncode == 0, err[-3000:]
    result = json.loads(out.strip().splitlines()[-1])
    assert result["ok"] is True and result["reason"] == "all_at_goal" and result["executed_collisions"] == 0
    assert result["execution"] == "tpg" and result["tpg_refusals"] == 0, result
    assert result["events"].get("refused", 0) == 0 and result["events"].get("robot_delayed") == 1, result
    # 14 moves by CBS's plan; more when limo3 was routed round limo4 (pinned after pin_after_s on its move).
    assert result["moves"] >= 4 + 4 + 3 + 3 and result["makespan_s"] > HOLD_S
    assert result["moves"] == 14 or result["pins"] >= 1, result
