"""The fault verdicts on recorded runs (no ROS, fast): each accepts its own fault's record and rejects every other.

test/data/faults/records/<fault>.json are RunRecords that ``python bench/faults.py --records
test/data/faults/records`` wrote from real bring-ups (what test/faults/test_faults.py judges live). A verdict is a
pure function of a record, so it can be re-applied: applied to the record of another fault it must fail, else it
would pass on the wrong fault. Two sets of faults truly look alike in what is recorded (``ALIKE``):
- the ten forged states (next/later/earlier step x off-map/obstacle/far cell, and a copy of the live
  state with the step bumped): the README promises one answer
  to all of them (grid_state's forged_state naming the publisher, the true state again, the true outcome);
  which step and cell was forged is what the test injected, and a verdict reading that would judge the test;
- SIGINT and SIGTERM to bring-up: one trap (`exit 130`), one teardown by process group, nothing printed apart.
Each of them still has to reject the record of every fault outside its set.
"""

import json
from dataclasses import replace
from pathlib import Path

import pytest

from llm_nar_ros.core.cbs import solve_cbs
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.instance import MAPFInstance
from llm_nar_ros.core.params_file import read_params
from llm_nar_ros.eval.fault_verdicts import RunRecord, names_node, pose_ages
from llm_nar_ros.eval.faults import (ALIKE, FLEET, FORGED_CELLS, FORGED_OBSTACLE, FORGED_OVERRIDES, ROBOTS,
                                     SCENARIOS, alike, forged_cell, judge, write_params)

RECORDS = Path(__file__).resolve().parents[1] / "data" / "faults" / "records"
MAKE = f"python bench/faults.py --faults <fault> --records {RECORDS.relative_to(RECORDS.parents[3])}"


def _load() -> dict[str, RunRecord]:
    return {f.stem: RunRecord.from_json(json.loads(f.read_text())) for f in sorted(RECORDS.glob("*.json"))}


_RECORDS = _load()


def _record(fault: str) -> RunRecord:
    assert fault in _RECORDS, f"no recorded run of {fault} in {RECORDS} (make one: {MAKE.replace('<fault>', fault)})"
    return _RECORDS[fault]


def test_every_record_is_of_a_scenario():
    unknown = sorted(set(_RECORDS) - set(SCENARIOS))
    assert not unknown, f"records of faults no scenario has: {unknown}"
    assert all(r.fault == name for name, r in _RECORDS.items()), "a record's file name is not its fault"


@pytest.mark.parametrize("fault", list(SCENARIOS))
def test_verdict_accepts_its_own_record(fault):
    failed = [k for k, ok in judge(fault, _record(fault)).items() if not ok]
    assert not failed, f"{fault}'s verdict rejects its own recorded run: {failed}"


@pytest.mark.parametrize("fault", list(SCENARIOS))
def test_verdict_rejects_every_other_record(fault):
    accepted = [other for other, record in _RECORDS.items()
                if other != fault and not alike(fault, other) and all(judge(fault, record).values())]
    assert not accepted, f"{fault}'s verdict passes on the recorded run of another fault: {accepted}"


def test_alike_faults_share_one_promise():
    """The faults ALIKE lets pass on each other's records are judged by the same checks, on any record."""
    for group in ALIKE:
        for record in _RECORDS.values():
            checks = {f: judge(f, record) for f in group}
            assert len({tuple(c.items()) for c in checks.values()}) == 1, \
                f"{group}: verdicts that differ on the record of {record.fault} cannot be alike"


@pytest.mark.parametrize("fault", list(SCENARIOS))
def test_a_wrong_reason_fails_the_verdict(fault):
    """The episode's end is compared: the same record with another reason (a kill that ended in robot_timeout,
    a simulator restart that ended in t_max; a finished episode after a signal) fails the verdict."""
    record = _record(fault)
    reason = record.report.get("reason")
    wrong = {"finished": True, "reason": "t_max", "executed_collisions": 0, "steps": record.report.get("steps")} \
        if reason is None else {**record.report, "reason": "t_max" if reason != "t_max" else "robot_timeout"}
    assert all(judge(fault, record).values())
    failed = [k for k, ok in judge(fault, replace(record, report=wrong)).items() if not ok]
    assert failed, f"{fault}'s verdict passes with the reason {wrong['reason']!r}"


@pytest.mark.parametrize("node", ["dispatcher", "grid_state", "mocap", "expert"])
def test_kill_verdicts_need_the_node_named(node):
    """A kill's record whose events name another node (any node_lost, stall or node_back) fails its verdict."""
    record = _record(f"kill_{node}")
    def rename(e):
        return {**e, **{k: e[k].replace(node, "some_node") for k in ("node", "detail") if k in e}}
    renamed = replace(record, events=tuple(rename(e) for e in record.events))
    assert all(judge(f"kill_{node}", record).values())
    assert not all(judge(f"kill_{node}", renamed).values())


def test_names_node():
    assert names_node({"node": "/dispatcher"}, "dispatcher")
    assert names_node({"detail": "/expert is lost: its process (pid 1) has exited"}, "expert")
    assert not names_node({"detail": "/expert_2 is lost"}, "expert")
    assert not names_node({"node": "/mocap", "detail": "/mocap is back"}, "dispatcher")


def test_pose_ages():
    detail = ("not settled: limo1: pose 1.04 s old, max_pose_age_s 0.5; limo2: 0.1 m from the centre; "
              "limo3: pose 12 s old")
    assert pose_ages(detail) == {"limo1": 1.04, "limo3": 12.0}


def test_forged_cells():
    grid = GridMap.from_rows(FORGED_OVERRIDES[FLEET]["map_rows"])
    positions = [(1, 0), (4, 1), (0, 2), (3, 3)]
    robot, cell = forged_cell(grid, positions, "offmap")
    assert not grid.in_bounds(cell) and min(cell) >= 0 and cell == (5, 1) and positions[robot] == (4, 1)
    robot, cell = forged_cell(grid, positions, "obstacle")
    assert cell == FORGED_OBSTACLE and not grid.is_free(cell)
    robot, cell = forged_cell(grid, positions, "far")
    assert grid.is_free(cell) and cell not in positions and \
        abs(cell[0] - positions[robot][0]) + abs(cell[1] - positions[robot][1]) == 3
    assert set(FORGED_CELLS) == {"offmap", "obstacle", "far"}
    with pytest.raises(ValueError, match="forged cell kind"):
        forged_cell(grid, positions, "nowhere")


def test_forged_room_keeps_the_plan(tmp_path):
    """The forged states' room has one obstacle no robot needs: the expert's CBS still finds the 7-step plan
    (sum of costs 28), within the group's t_max, so the true outcome is all_at_goal."""
    config = read_params(write_params(tmp_path / "p.yaml", "faults-test", FORGED_OVERRIDES))[1]
    assert int(config.grid.blocked.sum()) == 1 and config.robots == ROBOTS
    result = solve_cbs(MAPFInstance(config.grid, config.starts, config.goals))
    assert result.solved and result.makespan == 7 and result.soc == 28
    assert config.t_max > result.makespan
    assert all(SCENARIOS[n].overrides == FORGED_OVERRIDES for n in ALIKE[0])
