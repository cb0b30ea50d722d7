"""The task service of a lifelong fleet (core/task_service.py): assignment, refusals naming the field, cancel,
priority, offline robots, the journal round trip, and the file pool against LifelongEnv's task order."""

import json
from pathlib import Path

import pytest

from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.task_service import JournalMismatch, TaskService
from llm_nar_ros.core.tasks import Task

ROOT = Path(__file__).resolve().parents[2]
MAZE = ROOT / "data/lorr/example_problems/maze.domain/maze-example_40.json"
# 6 x 3, y north; an obstacle at (2, 1); (5, y) is a pocket of its own behind the wall at x = 4.
ROOM = GridMap.from_rows(["....@.", "..@.@.", "....@."])
ROBOTS = ("a", "b", "c")
STARTS = [(0, 0), (3, 0), (0, 2)]


def service(**kw) -> TaskService:
    return TaskService(ROOM, ROBOTS, starts=STARTS, **kw)


def task(task_id, *errands, **extra) -> str:
    return json.dumps({"id": task_id, "errands": [list(c) for c in errands], **extra})


def names(events) -> list[tuple]:
    return [(e["event"], e["task"]["id"], e["task"]["robot"]) for e in events]


def test_a_topic_task_goes_to_the_nearest_idle_robot_and_is_done_errand_by_errand():
    s = service()
    s.on_state(0, STARTS)
    events = s.submit(task("pick-1", (3, 2), (0, 1)))
    # True distance: c at (0, 2) is 3 cells away, b at (3, 0) 2 cells; a at (0, 0) 5.
    assert names(events) == [("task_added", "pick-1", None), ("task_assigned", "pick-1", "b")]
    assert events[0]["task"]["errands"] == [[3, 2], [0, 1]] and events[0]["task"]["source"] == "topic"
    assert s.goals() == [(None, None), ((3, 2), "pick-1"), (None, None)]
    assert s.on_state(1, [(0, 0), (3, 1), (0, 2)]) == []
    events = s.on_state(2, [(0, 0), (3, 2), (0, 2)])
    assert names(events) == [("errand_done", "pick-1", "b")] and events[0]["task"]["errand"] == 0
    assert s.goals()[1] == ((0, 1), "pick-1")
    events = s.on_state(3, [(0, 0), (0, 1), (0, 2)])   # (a teleport: the service judges cells, not moves)
    assert names(events) == [("errand_done", "pick-1", "b"), ("task_done", "pick-1", "b")]
    assert all(e["step"] == 3 for e in events)
    assert s.goals()[1] == (None, None)
    assert s.counts() == {"done": 1, "in_flight": 0, "queued": 0, "refused": 0, "cancelled": 0, "idle": 3}


def test_batch_assignment_minimises_the_summed_distance():
    s = service(assignment="batch")
    s.submit(task("t1", (1, 0)))
    s.submit(task("t2", (0, 1)))
    events = s.on_state(0, STARTS)
    # nearest (oldest first) would give t1 to a (1 cell) and t2 to c (1 cell): both 1; batch agrees here, and
    # with a on t1, c on t2 the sum is 2.
    assert sorted(names(events)) == [("task_assigned", "t1", "a"), ("task_assigned", "t2", "c")]


BAD_TASKS = [
    ("{not json", "(json)", "not JSON"),
    ("[1, 2]", "(json)", "expected a JSON object"),
    (json.dumps({"id": "x", "errands": [[1, "y"]]}), "errands/0/1", "is not of type 'integer'"),
    (json.dumps({"id": "x"}), "errands", "'errands' is a required property"),
    (json.dumps({"id": "x", "errands": [[1, 1]], "prio": 2}), "prio", "'prio' was unexpected"),
    (json.dumps({"id": "x", "errands": [[1, 1]], "priority": 1.5}), "priority", "is not of type 'integer'"),
    (task("x", (1, 1), robot="zed"), "robot", "no robot 'zed' in this fleet"),
    (task("x", (1, 1), (9, 1)), "errands/1", "(9, 1) is outside the 6x3 map"),
    (task("x", (2, 1)), "errands/0", "(2, 1) is on an obstacle"),
    (task("x", (1, 1), (5, 1)), "errands/1", "(5, 1) is unreachable from (1, 1)"),
    (task("x", (5, 0)), "errands/0", "(5, 0) is unreachable from every robot's cell"),
    (task("held", (1, 1)), "id", "task 'held' is already known (assigned)"),
    (task("gen-7", (1, 1)), "id", "are the task manager's own"),
    (json.dumps({"cancel": "nobody"}), "cancel", "cannot cancel 'nobody': no such task"),
    (json.dumps({"cancel": 3}), "cancel", "is not of type 'string'"),
    ("x" * 20000, "(size)", "over the limit"),
]


@pytest.mark.parametrize("text,field,reason", BAD_TASKS, ids=[b[1] + ":" + b[2][:20] for b in BAD_TASKS])
def test_every_bad_task_is_refused_naming_its_field_and_changes_nothing_else(text, field, reason):
    s = service()
    s.on_state(0, STARTS)
    s.submit(task("held", (3, 2)))
    before = s.snapshot()
    events = s.submit(text, limit=16384)
    assert len(events) == 1, events
    event = events[0]
    assert event["event"] == "task_refused" and event["field"] == field, event
    assert reason in event["task"]["reason"] and reason in event["detail"], event
    assert event["detail"].startswith(f"mapf/tasks: field '{field}': ")
    assert event["task"]["source"] == "topic" and event["task"]["robot"] is None
    after = s.snapshot()
    assert after.pop("refused") == before.pop("refused") + [
        {"id": event["task"]["id"], "source": "topic", "field": field, "reason": event["task"]["reason"], "step": 0}]
    assert after == before
    assert s.counts()["refused"] == 1


def test_a_done_or_cancelled_id_is_refused_again_and_cannot_be_cancelled():
    s = service()
    s.on_state(0, STARTS)
    s.submit(task("t", (3, 0)))                         # b stands on it
    assert names(s.on_state(1, STARTS))[-1] == ("task_done", "t", "b")
    assert s.submit(task("t", (1, 1)))[0]["field"] == "id"
    refused = s.submit(json.dumps({"cancel": "t"}))[0]
    assert refused["field"] == "cancel" and "it is done already" in refused["task"]["reason"]
    s.submit(task("u", (1, 1), robot="a"))
    assert names(s.submit(json.dumps({"cancel": "u"}))) == [("task_cancelled", "u", "a")]
    assert "it is cancelled already" in s.submit(json.dumps({"cancel": "u"}))[0]["task"]["reason"]


def test_cancel_of_a_queued_task_and_of_one_in_flight():
    s = service()
    s.submit(task("early", (1, 1)))                     # before any state: queued
    assert names(s.submit(json.dumps({"cancel": "early"}))) == [("task_cancelled", "early", None)]
    s.on_state(0, STARTS)
    s.submit(task("far", (0, 1), robot="b"))
    s.submit(task("next", (1, 2), robot="b"))           # waits for b
    assert s.goals()[1] == ((0, 1), "far")
    events = s.submit(json.dumps({"cancel": "far"}))
    # b is idle again and takes the task that waited for it
    assert names(events) == [("task_cancelled", "far", "b"), ("task_assigned", "next", "b")]
    assert s.goals()[1] == ((1, 2), "next")
    assert s.counts()["cancelled"] == 2
    assert s.on_state(1, [(0, 0), (0, 1), (0, 2)]) == []   # the cancelled errand counts for nothing


def test_higher_priority_first_then_oldest_and_a_robot_bound_task_waits_for_its_robot():
    s = service()
    s.on_state(0, STARTS)
    s.submit(task("busy-a", (1, 0), robot="a"))
    s.submit(task("busy-b", (3, 1), robot="b"))
    s.submit(task("busy-c", (0, 1), robot="c"))
    s.submit(task("low", (1, 1)))
    s.submit(task("high", (1, 1), priority=5))
    s.submit(task("old-high", (1, 1), priority=5))      # same priority as "high", younger
    s.submit(task("for-c", (3, 2), robot="c"))
    # a is done: the highest priority, oldest first
    assert names(s.on_state(1, [(1, 0), (3, 0), (0, 2)]))[-1] == ("task_assigned", "high", "a")
    # b is done: the other priority-5 task
    assert names(s.on_state(2, [(1, 0), (3, 1), (0, 2)]))[-1] == ("task_assigned", "old-high", "b")
    # c is done: its own task before the unbound "low"
    assert names(s.on_state(3, [(1, 0), (3, 1), (0, 1)]))[-1] == ("task_assigned", "for-c", "c")
    assert s.counts()["queued"] == 1


def test_topic_tasks_come_before_the_generator_and_every_idle_robot_has_a_generated_one():
    s = service(generator=True, seed=3)
    s.submit(task("mine", (1, 1)))
    events = s.on_state(0, STARTS)
    assigned = {e["task"]["robot"]: e["task"]["id"] for e in events if e["event"] == "task_assigned"}
    assert assigned["a"] == "mine" or assigned["c"] == "mine"
    assert sorted(assigned.values()) == ["gen-0", "gen-1", "mine"]
    assert all(t is not None for _, t in s.goals())
    added = [e for e in events if e["event"] == "task_added" and e["task"]["source"] == "generator"]
    assert len(added) == 2 and all(ROOM.is_free(tuple(e["task"]["errands"][0])) for e in added)


def test_an_offline_robot_loses_its_task_with_its_progress_and_another_robot_takes_it_over():
    s = service()
    s.on_state(0, STARTS)
    s.submit(task("two", (3, 1), (0, 1)))
    assert s.goals()[1] == ((3, 1), "two")
    s.on_state(1, [(0, 0), (3, 1), (0, 2)])             # b did errand 0
    assert s.goals()[1] == ((0, 1), "two")
    events = s.on_state(2, [(0, 0), (3, 1), (0, 2)], offline=["b"])
    # b's task goes back and the nearest online idle robot to its next errand (0, 1) takes it over: a or c are
    # both 1 cell away
    assert len(events) == 1 and events[0]["event"] == "task_reassigned"
    taker = events[0]["task"]["robot"]
    assert taker in ("a", "c") and events[0]["task"]["reason"] == "left b: offline"
    goals = s.goals()
    assert goals[1] == (None, None) and goals[ROBOTS.index(taker)] == ((0, 1), "two")
    assert s.counts()["idle"] == 1                      # b offline is not idle
    rec = s.tasks["two"]
    assert rec.progress == 1 and rec.serving == taker
    # b back online: idle, nothing open
    assert s.on_state(3, [(0, 0), (3, 1), (0, 2)]) == [] and s.counts()["idle"] == 2


def test_a_robot_bound_task_of_an_offline_robot_waits_for_it():
    s = service()
    s.on_state(0, STARTS)
    s.submit(task("own", (1, 2), robot="b"))
    assert s.on_state(1, STARTS, offline=["b"]) == []
    assert s.counts()["queued"] == 1 and s.goals()[1] == (None, None)
    assert names(s.on_state(2, STARTS)) == [("task_reassigned", "own", "b")]


def test_a_goal_pose_goes_to_the_nearest_idle_robot_or_waits_for_one():
    s = service()
    s.on_state(0, STARTS)
    assert names(s.add_goal((3, 2))) == [("task_added", "goal-0", None), ("task_assigned", "goal-0", "b")]
    s.submit(task("ta", (1, 0), robot="a"))
    s.submit(task("tc", (0, 1), robot="c"))
    assert names(s.add_goal((1, 1))) == [("task_added", "goal-1", None)]   # nobody idle: queued
    assert names(s.on_state(1, [(1, 0), (3, 0), (0, 2)]))[-1] == ("task_assigned", "goal-1", "a")
    refused = s.add_goal((4, 1))
    assert refused[0]["field"] == "pose.position" and "obstacle" in refused[0]["detail"]
    assert refused[0]["task"]["source"] == "goal_pose" and refused[0]["detail"].startswith("goal_pose: ")


def test_a_step_already_processed_changes_nothing():
    s = service()
    s.on_state(0, STARTS)
    s.submit(task("t", (1, 0)))
    snap = s.snapshot()
    assert s.on_state(0, [(1, 0), (3, 0), (0, 2)]) == [] and s.snapshot() == snap


def scripted_run(svc: TaskService, states, messages, start: int = 0):
    """Feed ``states`` (step -> (positions, offline)) and ``messages`` (step -> mapf/tasks texts, sent after
    that step's state) from ``start`` on; the events."""
    events = []
    for step in range(start, len(states)):
        positions, offline = states[step]
        events += svc.on_state(step, positions, offline)
        for text in messages.get(step, []):
            events += svc.submit(text)
        # the node's journal: the snapshot, with finished tasks serialised once
        assert json.loads(svc.journal_text()) == svc.snapshot()
    return events


def walk_states(steps: int):
    """Robots that walk round the free cells of the left room (so they pass over errands), b offline a while."""
    ring = [(0, 0), (1, 0), (2, 0), (3, 0), (3, 1), (3, 2), (2, 2), (1, 2), (0, 2), (0, 1)]
    return [([ring[(k + 3 * i) % len(ring)] for i in range(3)], ["b"] if 12 <= k < 16 else [])
            for k in range(steps)]


def test_the_journal_round_trip_loses_no_task_and_finishes_none_twice():
    """An uninterrupted run against one restored from a JSON snapshot in the middle, with the last states fed
    again (a restarted node gets the latched state again): the same events from the cut on, every task done once."""
    states = walk_states(60)
    messages = {2: [task("p1", (3, 2), (1, 0))], 5: [task("p2", (0, 1), priority=2), task("p3", (2, 2))],
                13: [task("p4", (1, 2), robot="b")], 17: [json.dumps({"cancel": "p4"})]}
    file_tasks = [Task(i, e) for i, e in enumerate([((1, 0),), ((3, 2), (0, 0)), ((2, 0),), ((0, 1), (3, 1))])]
    settings = dict(starts=STARTS, file_tasks=file_tasks, reveal=2, generator=True, seed=5)
    straight = TaskService(ROOM, ROBOTS, **settings)
    whole = scripted_run(straight, states, messages)

    cut = 14                                              # b offline, p4 waiting for it
    first = TaskService(ROOM, ROBOTS, **settings)
    before = scripted_run(first, states[:cut], messages)
    snap = json.loads(first.journal_text())
    restored = TaskService.restore(snap, ROOM, ROBOTS, **settings)
    assert restored.snapshot() == first.snapshot()
    after = scripted_run(restored, states, {k: v for k, v in messages.items() if k >= cut}, start=cut - 3)
    assert before + after == whole
    assert restored.snapshot() == straight.snapshot()
    done = [e["task"]["id"] for e in whole if e["event"] == "task_done"]
    assert len(done) == len(set(done)) >= 10
    kinds = {e["event"] for e in whole}
    assert {"task_added", "task_assigned", "errand_done", "task_done", "task_cancelled", "task_reassigned"} <= kinds
    sources = {e["task"]["source"] for e in whole if e["event"] == "task_done"}
    assert sources == {"file", "topic", "generator"}
    # every task the service took is done, in flight, queued or cancelled: none lost
    counts = straight.counts()
    assert counts["done"] + counts["in_flight"] + counts["queued"] + counts["cancelled"] == len(straight.tasks)


def test_a_journal_of_another_fleet_or_setting_is_not_restored():
    snap = service(seed=1).snapshot()
    with pytest.raises(JournalMismatch, match="settings"):
        TaskService.restore(snap, ROOM, ROBOTS, starts=STARTS, seed=2)
    with pytest.raises(JournalMismatch, match="fleet"):
        TaskService.restore(snap, ROOM, ROBOTS, starts=STARTS, seed=1, fleet_id="other")
    with pytest.raises(JournalMismatch, match="robots"):
        TaskService.restore(snap, ROOM, ("a", "b", "d"), starts=STARTS, seed=1)
    with pytest.raises(JournalMismatch, match="map"):
        TaskService.restore(snap, GridMap.empty(6, 3), ROBOTS, starts=STARTS, seed=1)
    with pytest.raises(JournalMismatch, match="format"):
        TaskService.restore({"tasks": []}, ROOM, ROBOTS, starts=STARTS, seed=1)


@pytest.mark.parametrize("source", ["file", "generator"])
def test_the_service_serves_the_same_tasks_as_the_lifelong_env(source):
    """The LoRR maze example (8 robots) driven by PIBT in LifelongEnv, with the file pool or the generator, and the
    service fed the env's positions state by state: the same task on every robot at every step, the same
    errands and tasks done at the same steps."""
    from llm_nar_ros.core.distance_cache import DistanceCache
    from llm_nar_ros.core.lifelong_env import LifelongEnv
    from llm_nar_ros.core.lorr import read_lorr_problem
    from llm_nar_ros.core.task_source import RestartGoals, TaskPool
    from llm_nar_ros.planners.lifelong import PibtLifelong

    problem = read_lorr_problem(MAZE, team_size=8)
    grid, starts = problem.grid, problem.starts
    robots = [f"r{i}" for i in range(len(starts))]
    if source == "file":
        env_source = TaskPool(grid, problem.tasks, problem.reveal_count, DistanceCache(grid), seed=4)
        settings = dict(file_tasks=problem.tasks, reveal=problem.reveal_count, seed=4)
        prefix = "file-"
    else:
        env_source = RestartGoals(grid, len(starts), seed=4)
        settings = dict(generator=True, seed=4)
        prefix = "gen-"
    env = LifelongEnv(grid, starts, env_source)
    svc = TaskService(grid, robots, starts=starts, **settings)
    svc.on_state(0, starts)
    planner = PibtLifelong(seed=0)
    planner.reset(grid, starts)
    done_env, done_svc = [], []
    for step in range(1, 121):
        assert [(g, None if t is None else f"{prefix}{t.id}") for g, t in zip(env.goals(), env.task)] == svc.goals()
        result = env.step(planner.act(env.positions, env.goals(), step - 1))
        done_env += [(step, robots[r], f"{prefix}{t}") for r, t in result.tasks_done]
        done_svc += [(e["step"], e["task"]["robot"], e["task"]["id"]) for e in svc.on_state(step, env.positions)
                     if e["event"] == "task_done"]
    assert done_svc == done_env and len(done_env) >= 8
