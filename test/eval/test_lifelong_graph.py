"""eval.lifelong_graph: the monitor's task ledger (throughput minutes, final figures, LoRR-like output), the
pictures' titles and the lifelong verdict, fed by hand-made events in the shapes of the message schemas."""

from __future__ import annotations

import pytest

from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.messages import validate
from llm_nar_ros.eval.lifelong_graph import TaskLedger, lifelong_ok, map_name, picture_title

ROBOTS = ["limo1", "limo2", "limo3", "limo4"]


def task_event(name: str, tid, step: int, robot=None, source="topic", **extra) -> dict:
    """A task event as task_manager sends it (checked against the events schema)."""
    task = {"id": tid, "robot": robot, "source": source,
            **{k: v for k, v in extra.items() if k in ("errand", "errands", "reason")}}
    event = {"event": name, "episode": "ep-l", "step": step, "stamp": float(step), "source": "task_manager",
             "task": task, **{k: v for k, v in extra.items() if k == "field"}}
    return validate("events", event)


def state(step: int, tasks, offline=()) -> dict:
    return validate("state", {"episode": "ep-l", "step": step, "stamp": 10.0 + step, "robots": ROBOTS,
                              "positions": [[0, 0], [4, 0], [0, 3], [4, 3]],
                              "goals": [[0, 0], [4, 0], [0, 3], [4, 3]], "t_max": 100000, "done": False,
                              "mode": "lifelong", "tasks": list(tasks), "offline": list(offline)})


def fed_ledger() -> TaskLedger:
    """Three tasks; t1 done in minute 1 and t4 in minute 3; t2 in flight; t3 cancelled; two refusals (a bad
    message naming a field, and the duplicate of t2's id); limo4 offline, its task t2 given to limo2."""
    ledger = TaskLedger(ROBOTS)
    ledger.start(10.0)
    ledger.state(state(0, [None] * 4))
    for tid, errands in (("t1", [[4, 3], [0, 3]]), ("t2", [[1, 1]]), ("t3", [[2, 2]])):
        ledger.task_event(task_event("task_added", tid, 0, errands=errands), now=10.0)
    ledger.task_event(task_event("task_assigned", "t1", 0, "limo1", errand=0), now=10.5)
    ledger.task_event(task_event("task_assigned", "t2", 0, "limo4", errand=0), now=10.5)
    ledger.goals({"fleet": "f", "seq": 1, "step": 0, "stamp": 10.5, "robots": ROBOTS,
                  "goals": [[4, 3], None, None, [1, 1]], "tasks": ["t1", None, None, "t2"]})
    ledger.task_event(task_event("errand_done", "t1", 3, "limo1", errand=0), now=20.0)
    ledger.task_event(task_event("errand_done", "t1", 6, "limo1", errand=1), now=40.0)
    ledger.task_event(task_event("task_done", "t1", 6, "limo1"), now=40.0)
    ledger.task_event(task_event("task_refused", "", 7, field="(json)", reason="not JSON"), now=41.0)
    ledger.task_event(task_event("task_refused", "t2", 7, field="id", reason="duplicate id"), now=41.0)
    ledger.task_event(task_event("task_cancelled", "t3", 7), now=41.0)
    ledger.robot_event(validate("events", {"event": "robot_offline", "episode": "ep-l", "step": 8, "stamp": 50.0,
                                           "robot": "limo4", "cause": "command", "cells": [[4, 3]]}))
    ledger.task_event(task_event("task_reassigned", "t2", 8, "limo2", reason="limo4 offline"), now=50.0)
    ledger.state(state(8, [None, "t2", None, None], offline=["limo4"]))
    ledger.goals({"fleet": "f", "seq": 2, "step": 8, "stamp": 50.0, "robots": ROBOTS,
                  "goals": [None, [1, 1], None, None], "tasks": [None, "t2", None, None]})
    return ledger


def test_a_minute_report_counts_what_was_done_in_that_graph_minute():
    ledger = fed_ledger()
    assert ledger.minutes_due(69.9) == []      # the first minute ends at graph time 10 + 60
    (first,) = ledger.minutes_due(70.0)
    assert (first.minute, first.graph_s, first.tasks_done_last_minute, first.tasks_done) == (1, 60.0, 1, 1)
    assert (first.in_flight, first.queued, first.refused, first.idle_robots) == (1, 0, 2, 2)
    assert first.offline_robots == ("limo4",) and first.tasks_per_minute == 1.0
    assert "throughput minute 1 (graph 60 s): 1 tasks done in the last minute" in first.line()
    assert "offline robots 1 (limo4)" in first.line()
    ledger.task_event(task_event("task_added", "t4", 9, errands=[[3, 3]]), now=80.0)
    assert ledger.queued() == 1
    ledger.task_event(task_event("task_done", "t4", 40), now=189.0)
    # A clock that jumps past two minute ends gives both minutes, each with its own count.
    second, third = ledger.minutes_due(200.0)
    assert (second.minute, second.tasks_done_last_minute, second.tasks_done) == (2, 0, 1)
    assert (third.minute, third.tasks_done_last_minute, third.tasks_done, third.tasks_per_minute) == (3, 1, 2, 0.6667)
    assert ledger.minutes_due(200.0) == []


def test_final_figures_and_a_task_done_twice():
    ledger = fed_ledger()
    figures = ledger.figures(steps=10, graph_seconds=120.0)
    assert figures == {"tasks_done": 1, "throughput": 0.1, "tasks_per_minute": 0.5, "in_flight": 1, "queued": 0,
                       "refused": 2, "cancelled": 1, "reassigned": 1, "offline_events": 1, "tasks_done_twice": 0,
                       "graph_seconds": 120.0}
    ledger.task_event(task_event("task_done", "t1", 9, "limo1"), now=60.0)   # a restarted manager's repeat
    assert ledger.figures(10, 120.0)["tasks_done_twice"] == 1 and ledger.figures(10, 120.0)["tasks_done"] == 1
    # A pool refusal (no field) of an added task takes it out of the queue; a bad message's does not.
    ledger.task_event(task_event("task_added", "t5", 9, errands=[[3, 3]]), now=61.0)
    ledger.task_event(task_event("task_refused", "t5", 9, field="errands/0", reason="unreachable"), now=61.0)
    assert ledger.queued() == 1
    ledger.task_event(task_event("task_refused", "t5", 9, reason="no robot can reach it"), now=61.0)
    assert ledger.queued() == 0


def test_idle_and_in_flight_come_from_the_newer_of_state_and_goals():
    ledger = fed_ledger()
    ledger.state(state(9, ["t1", None, "t9", None], offline=[]))   # newer than the goals of step 8
    assert ledger.in_flight() == {"t1", "t9"} and ledger.idle_robots() == 2 and ledger.offline == set()
    ledger.robot_event({"event": "robot_online", "step": 9, "robot": "limo4"})
    assert ledger.online_log == [[9, "limo4"]]


def test_lorr_output_has_lorrs_shape_and_what_the_graph_adds():
    grid = GridMap.empty(5, 4)
    ledger = fed_ledger()
    out = ledger.lorr_output(grid, [(0, 0), (4, 0), (0, 3), (4, 3)], steps=10, graph_seconds=120.0,
                             map_label="room-5x4_agents-4", planner="pibt", fleet_id="f1")
    assert out["teamSize"] == 4 and out["numTaskFinished"] == 1 and out["makespan"] == 10
    assert out["start"] == [[3, 0], [3, 4], [0, 0], [0, 4]]          # [row, col], row 0 on top
    # [step, robot index, task, errands of the task done so far], as `llm-nar lifelong` writes them
    assert out["events"] == [[3, 0, "t1", 1], [6, 0, "t1", 2]]
    assert out["tasks"] == [["t1", 0, [0, 4, 0, 0]], ["t2", 0, [2, 1]], ["t3", 0, [1, 2]]]
    assert out["tasksDone"] == [[6, 0, "t1", 30.0]] and out["tasksDoneTwice"] == []
    assert out["refused"] == [[7, None, "(json)", "not JSON"], [7, "t2", "id", "duplicate id"]]
    assert out["cancelled"] == [[7, "t3"]] and out["reassigned"] == [[8, "t2", "limo2", "limo4 offline"]]
    assert out["offline"] == [[8, "limo4", "command"]] and out["taskSources"]["t1"] == "topic"
    assert (out["map"], out["planner"], out["fleet"], out["graphSeconds"]) == ("room-5x4_agents-4", "pibt", "f1",
                                                                               120.0)
    assert ledger.finished_per_step(10) == [0, 0, 0, 0, 0, 1, 0, 0, 0, 0]


def test_titles_name_the_map_the_planner_and_the_fleet_never_a_generated_file():
    # bringup.sh starts each node with the params file, then its generated DIR/params/<node>.yaml
    files = ["/x/params/room-5x4_agents-4.yaml", "/tmp/run/params/episode_monitor.yaml"]
    assert map_name(files) == "room-5x4_agents-4" and map_name([]) == ""
    assert picture_title("mocap tracks", map_name(files), "lacam", "room-4-77", 4) == \
        "mocap tracks: room-5x4_agents-4, planner lacam, fleet room-4-77 (4 robots)"
    assert picture_title("x", "", "", "default", 1) == "x: unknown map, planner unknown, fleet default (1 robot)"


@pytest.mark.parametrize("reason, collisions, ok", [("steps", 0, True), ("duration", 0, True), ("stopped", 0, True),
                                                    ("steps", 1, False), ("node_lost", 0, False),
                                                    ("all_at_goal", 0, False), (None, 0, False)])
def test_a_lifelong_run_is_ok_only_on_a_clean_end_without_collisions(reason, collisions, ok):
    assert lifelong_ok(reason, collisions) is ok


def test_the_throughput_picture_is_titled_and_has_the_graph_time_panel(tmp_path):
    from PIL import Image

    from llm_nar_ros.eval.lifelong import plot_throughput

    out = plot_throughput([0, 1, 0, 2], tmp_path / "t.png", "3 tasks: room, planner pibt, fleet f (4 robots)",
                          finished_at_s=[10.0, 70.0, 75.0])
    with Image.open(out) as img:
        assert img.info["Title"] == "3 tasks: room, planner pibt, fleet f (4 robots)"
        wide = img.size[0]
    with Image.open(plot_throughput([0, 1, 0, 2], tmp_path / "o.png", "offline")) as img:
        assert img.size[0] < wide     # the offline plot keeps its two panels
