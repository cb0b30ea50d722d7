"""task_manager over real DDS, fed mapf/state by the test: bad tasks refused by field while it goes on serving,
a goal pose snapped and served, a tasks file checked at start-up, kill -9 and a restart from the journal."""

import json
import math
import os
import signal
from collections import Counter
from pathlib import Path

import yaml
from geometry_msgs.msg import PoseStamped
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from llm_nar_ros.eval.lifelong_graph import heard_once
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.messages import validate
from llm_nar_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS
from llm_nar_ros.nodes.task_manager import GOAL_POSE_QOS
from support.fleet_inputs import state_payload

ROOT = Path(__file__).resolve().parents[2]
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"
# The room with an obstacle at cell (2, 2) (row 1 from the top): robots start in the corners.
ROWS = [".....", "..@..", ".....", "....."]
WAIT = 60.0  # s: deadline of every wait, reached only when something is broken, not on a busy machine


def lifelong_params(tmp_path: Path, **manager) -> Path:
    doc = yaml.safe_load(ROOM.read_text())
    doc["/**"]["ros__parameters"].update(map_rows=ROWS, mode="lifelong")
    if manager:
        doc["/**/task_manager"] = {"ros__parameters": manager}
    path = tmp_path / "lifelong.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


class Manager:
    """The test's side of one task_manager: mapf/state and mapf/tasks out, events and goals in."""

    def __init__(self, probe, params: Path):
        self.probe, self.params = probe, params
        # Every event of a run, kept until taken: the probe takes one message per spin and stops spinning once
        # the goals of a step are in, so a keep-last reader (RELIABLE_QOS: 50) overflowed after a dozen steps.
        self.events = probe.collect(String, "mapf/events", QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                                                                      history=HistoryPolicy.KEEP_ALL))
        self.goal_msgs = probe.collect(String, "mapf/goals", LATCHED_QOS)
        self.pub_state = probe.node.create_publisher(String, "mapf/state", LATCHED_QOS)
        self.pub_tasks = probe.node.create_publisher(String, "mapf/tasks", RELIABLE_QOS)
        self.pub_pose = probe.node.create_publisher(PoseStamped, "goal_pose", GOAL_POSE_QOS)

    def connect(self, publisher, send, answered, what: str) -> None:
        """Send ``send()`` until ``answered()``: a reliable writer can match before the reader does, and what it
        sends in between is lost. ``send`` must change nothing when repeated (a cancel of an unknown id)."""
        self.probe.wait_for_subscriber(publisher, WAIT)

        def done() -> bool:
            if not answered():
                send()
            return answered()

        self.probe.spin_until(done, WAIT, what)

    def task_events(self) -> list[dict]:
        """Every event heard, a restarted node's replays of events heard before left out (as the monitor does)."""
        return heard_once([validate("events", json.loads(m.data)) for m in self.events])

    def event(self, name: str, task_id: str):
        return next((e for e in self.task_events() if e["event"] == name and e["task"]["id"] == task_id), None)

    def wait_event(self, name: str, task_id: str) -> dict:
        self.probe.spin_until(lambda: self.event(name, task_id), WAIT, f"{name} of {task_id}")
        return self.event(name, task_id)

    def goals(self, step: int | None = None, newer_than: int = 0, episode: str | None = None):
        """The newest mapf/goals (of ``step`` and ``episode``, with a seq above ``newer_than``), or None."""
        found = [validate("goals", json.loads(m.data)) for m in self.goal_msgs]
        found = [g for g in found if (step is None or g["step"] == step) and g["seq"] > newer_than
                 and (episode is None or g.get("episode") == episode)]
        return max(found, key=lambda g: g["seq"]) if found else None

    def state(self, step: int, positions, offline=(), episode: str = "life-1") -> dict:
        payload = state_payload(self.params, step, positions, episode=episode, t_max=100000)
        payload.update(mode="lifelong", offline=list(offline))
        self.pub_state.publish(String(data=json.dumps(payload)))
        self.probe.spin_until(lambda: self.goals(step, episode=episode), WAIT, f"the goals answering step {step}")
        return self.goals(step, episode=episode)

    def task(self, text: str) -> None:
        self.pub_tasks.publish(String(data=text))

    def link_tasks(self, check: str = "link-check") -> None:
        """Until mapf/tasks and mapf/events are linked both ways: a cancel of the unknown id ``check`` answered."""
        self.connect(self.pub_tasks, lambda: self.task(json.dumps({"cancel": check})),
                     lambda: self.event("task_refused", check), "the answer to a cancel of an unknown id")


def goal_pose(x: float, y: float, frame: str = "map") -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y = x, y
    msg.pose.orientation.w = 1.0
    return msg


STARTS = [(0, 0), (4, 0), (0, 3), (4, 3)]
BAD_TASKS = [
    ('{"id": "x1", "errands": [[1, 1]', "(json)", "not JSON"),
    (json.dumps({"id": "x2", "errands": [[1, 1]], "robot": "limo9"}), "robot", "no robot 'limo9'"),
    (json.dumps({"id": "x3", "errands": [[1, 1], [7, 1]]}), "errands/1", "(7, 1) is outside the 5x4 map"),
    (json.dumps({"id": "x4", "errands": [[2, 2]]}), "errands/0", "(2, 2) is on an obstacle"),
    (json.dumps({"id": "pick-1", "errands": [[1, 2]]}), "id", "task 'pick-1' is already known"),
    (json.dumps({"cancel": "never-sent"}), "cancel", "cannot cancel 'never-sent': no such task"),
]


def test_bad_tasks_are_refused_naming_the_field_and_the_node_keeps_serving(launch, probe, tmp_path):
    params = lifelong_params(tmp_path)
    node = launch("task_manager", params=params)
    m = Manager(probe, params)
    probe.spin_until(lambda: "task_manager ready: 4 robots" in node.output(), WAIT, "the ready line")
    m.state(0, STARTS)
    m.link_tasks()
    m.task(json.dumps({"id": "pick-1", "errands": [[3, 1], [0, 2]], "priority": 1}))
    assert m.wait_event("task_assigned", "pick-1")["task"]["robot"] == "limo2"   # (4, 0): 2 cells from (3, 1)
    for bad in BAD_TASKS:
        m.task(bad[0])

    def refusals() -> list[dict]:   # (the link check was sent until it was answered: maybe more than once)
        return [e for e in m.task_events() if e["event"] == "task_refused" and e["task"]["id"] != "link-check"]

    probe.spin_until(lambda: len(refusals()) == len(BAD_TASKS), WAIT, "a refusal of every bad task")
    refused = refusals()
    for event, (text, field, reason) in zip(refused, BAD_TASKS):
        assert event["field"] == field and reason in event["detail"], (event, text)
        assert event["source"] == "task_manager" and event["episode"] == "life-1" and event["task"]["source"] == "topic"
    assert node.proc.poll() is None
    # still serving: a good task after the bad ones is taken by the nearest idle robot
    m.task(json.dumps({"id": "pick-2", "errands": [[1, 3]]}))
    assert m.wait_event("task_assigned", "pick-2")["task"]["robot"] == "limo3"
    probe.spin_until(lambda: m.goals()["tasks"][2] == "pick-2", WAIT, "the goals with pick-2")
    goals = m.goals()
    assert goals["tasks"] == [None, "pick-1", "pick-2", None] and goals["goals"][1:3] == [[3, 1], [1, 3]]
    assert "task refused: mapf/tasks: field" in node.output()   # (throttled: the first of a burst)


def test_a_goal_pose_is_snapped_to_its_cell_and_served_by_the_nearest_idle_robot(launch, probe, tmp_path):
    params = lifelong_params(tmp_path)
    node = launch("task_manager", params=params)
    m = Manager(probe, params)
    m.state(0, STARTS)
    # another frame is refused by its field (and changes nothing, so it can be sent until the link is up)
    m.connect(m.pub_pose, lambda: m.pub_pose.publish(goal_pose(1.0, 1.0, frame="odom")),
              lambda: any(e["event"] == "task_refused" for e in m.task_events()), "the refusal of a pose in odom")
    refused = next(e for e in m.task_events() if e["event"] == "task_refused")
    assert refused["field"] == "header.frame_id" and refused["task"]["source"] == "goal_pose"
    # 0.6 m cells: (2.0, 0.7) m lies in cell (3, 1), 2 cells from limo2 at (4, 0)
    m.pub_pose.publish(goal_pose(2.0, 0.7))
    assert m.wait_event("task_assigned", "goal-0")["task"]["robot"] == "limo2"
    probe.spin_until(lambda: m.goals()["tasks"][1] == "goal-0", WAIT, "the goals with goal-0")
    assert m.goals()["goals"] == [None, [3, 1], None, None]
    assert "goal_pose (2.00, 0.70) m is cell [3, 1]" in node.output()
    m.state(1, [(0, 0), (4, 1), (0, 3), (4, 3)])
    m.state(2, [(0, 0), (3, 1), (0, 3), (4, 3)])
    assert m.wait_event("task_done", "goal-0")["step"] == 2
    assert m.goals(2)["tasks"] == [None] * 4


def lorr_problem(tmp_path: Path, team: int, rows=ROWS) -> Path:
    """A LoRR problem of the room: its map, the fleet's starts, three tasks."""
    grid = GridMap.from_rows(rows)
    (tmp_path / "room.map").write_text(f"type octile\nheight {len(rows)}\nwidth {len(rows[0])}\nmap\n"
                                       + "\n".join(rows) + "\n")

    def loc(c):
        return (grid.height - 1 - c[1]) * grid.width + c[0]

    (tmp_path / "room.agents").write_text(f"{team}\n" + "".join(f"{loc(c)}\n" for c in STARTS[:team]))
    tasks = [[(1, 1)], [(3, 2), (0, 0)], [(2, 3)]]
    (tmp_path / "room.tasks").write_text(f"{len(tasks)}\n" + "".join(",".join(str(loc(c)) for c in t) + "\n"
                                                                       for t in tasks))
    path = tmp_path / f"room-{team}.json"
    path.write_text(json.dumps({"mapFile": "room.map", "agentFile": "room.agents", "taskFile": "room.tasks",
                                "teamSize": team, "numTasksReveal": 0.5}))
    return path


def test_a_tasks_file_is_served_in_file_order_and_a_wrong_one_stops_the_node(launch, probe, tmp_path):
    wrong_team = tmp_path / "team"
    wrong_team.mkdir()
    wrong_map = tmp_path / "map"
    wrong_map.mkdir()
    bad_team = launch("task_manager", params=lifelong_params(wrong_team, tasks_file=str(lorr_problem(wrong_team, 3))),
                      name="bad_team")
    bad_map = launch("task_manager", params=lifelong_params(
        wrong_map, tasks_file=str(lorr_problem(wrong_map, 4, rows=["....."] * 4))), name="bad_map")
    episode = tmp_path / "episode.yaml"
    doc = yaml.safe_load(ROOM.read_text())
    episode.write_text(yaml.safe_dump(doc))
    bad_mode = launch("task_manager", params=episode, name="bad_mode")
    params = lifelong_params(tmp_path, tasks_file=str(lorr_problem(tmp_path, 4)))
    node = launch("task_manager", params=params)
    m = Manager(probe, params)
    m.state(0, STARTS)
    # 0.5 x 4 robots: two tasks revealed; file-0 (1, 1) to limo1 (2 cells), file-1 (3, 2) to limo4 (2 cells)
    assert m.wait_event("task_assigned", "file-0")["task"]["robot"] == "limo1"
    assert m.wait_event("task_assigned", "file-1")["task"]["robot"] == "limo4"
    assert m.event("task_added", "file-2") is None
    m.state(1, [(0, 1), (4, 0), (0, 3), (4, 3)])
    m.state(2, [(1, 1), (4, 0), (0, 3), (4, 3)])       # file-0 done: file-2 revealed, to the nearest idle robot
    assert m.wait_event("task_done", "file-0")["task"]["source"] == "file"
    assert m.wait_event("task_assigned", "file-2")["task"]["robot"] == "limo3"   # (0, 3): 2 cells from (2, 3)
    for proc, why in ((bad_team, "is a team of 3 robots (teamSize), the fleet has 4"),
                      (bad_map, "its map's obstacles are not the fleet's"),
                      (bad_mode, "parameter 'mode': task_manager serves a lifelong fleet")):
        assert proc.proc.wait(timeout=WAIT) == 2, proc.output()
        assert why in proc.output() and ("parameter 'tasks_file'" in proc.output() or "mode" in why)
    assert node.proc.poll() is None


def journal_events(journal: Path) -> Counter:
    """The task events a journal accounts for (no robot went offline here: each task assigned once), refusals
    aside (a link check sent before the link was up may be answered while the events reader is not)."""
    tasks = json.loads(journal.read_text())["tasks"]
    return Counter({"task_added": len(tasks), "task_assigned": sum(t["assigned"] is not None for t in tasks),
                    "errand_done": sum(t["progress"] for t in tasks),
                    "task_done": sum(t["status"] == "done" for t in tasks)})


def task_event_counts(events) -> Counter:
    return Counter(e["event"] for e in events if e["event"] != "task_refused")


def step_towards(grid: GridMap, cell, goal):
    """One cell along a shortest path from ``cell`` to ``goal`` (``cell`` when there or without a goal)."""
    if goal is None or tuple(goal) == tuple(cell):
        return tuple(cell)
    dist = grid.distance_list(tuple(goal))
    return min(grid.neighbours(tuple(cell)), key=lambda c: dist[grid.index(c)])


def test_killed_and_restarted_from_its_journal_it_loses_no_task_and_finishes_none_twice(launch, probe, tmp_path):
    """The generator and topic tasks, robots walking to their goals state by state; kill -9 after a state and a
    restart with the journal: the same journal and goals, the latched state not processed again, the run goes
    on, and every task done once."""
    journal = tmp_path / "tasks.json"
    params = lifelong_params(tmp_path, generator=True, seed=7, journal=str(journal))
    grid = GridMap.from_rows(ROWS)
    node = launch("task_manager", params=params, name="first")
    m = Manager(probe, params)
    positions = list(STARTS)
    goals = m.state(0, positions)
    m.link_tasks()
    m.task(json.dumps({"id": "dock", "errands": [[2, 1]], "robot": "limo1", "priority": 3}))
    m.wait_event("task_added", "dock")
    for step in range(1, 9):
        positions = [step_towards(grid, p, g) for p, g in zip(positions, goals["goals"])]
        goals = m.state(step, positions)
    before = json.loads(journal.read_text())
    assert before["step"] == 8 and before["goals_seq"] == goals["seq"]
    # every event the journal accounts for has arrived (the events of a step go out before its goals, but on
    # another topic: DDS does not order the two)
    probe.spin_until(lambda: task_event_counts(m.task_events()) == journal_events(journal), WAIT,
                     "the events of the journal")
    os.killpg(node.proc.pid, signal.SIGKILL)
    node.proc.wait(timeout=WAIT)
    seen = len(m.events)

    again = launch("task_manager", params=params, name="again")
    probe.spin_until(lambda: m.goals(newer_than=goals["seq"]), WAIT, "the restarted node's goals")
    restarted = m.goals(newer_than=goals["seq"])
    assert (restarted["step"], restarted["goals"], restarted["tasks"]) == (8, goals["goals"], goals["tasks"])
    probe.spin_until(lambda: "task_manager ready" in again.output(), WAIT, "the restarted node's ready line")
    assert "(restored: episode life-1, step 8, " in again.output()
    after = json.loads(journal.read_text())
    assert after.pop("goals_seq") == before.pop("goals_seq") + 1 and after == before
    # The latched state of step 8 reaches the new node too: not processed again, nothing published for it.
    m.link_tasks("link-check-2")
    for step in range(9, 25):
        positions = [step_towards(grid, p, g) for p, g in zip(positions, goals["goals"])]
        goals = m.state(step, positions)
    probe.spin_until(lambda: task_event_counts(m.task_events()) == journal_events(journal), WAIT,
                     "the events of the journal, each once")
    # one goals message per state since the restart: the latched state 8 (delivered to the new reader when it
    # matched) changed nothing
    assert goals["seq"] == restarted["seq"] + 16
    events = m.task_events()
    # nothing of step 8 again: the new node's first events are of step 9 (its link check's refusals aside)
    assert {e["task"]["id"] for e in events[seen:] if e["step"] <= 8} <= {"link-check", "link-check-2"}
    done = [e["task"]["id"] for e in events if e["event"] == "task_done"]
    assert len(done) == len(set(done)) and "dock" in done and len(done) >= 8
    final = json.loads(journal.read_text())
    statuses = {t["id"]: t["status"] for t in final["tasks"]}
    assert set(done) == {i for i, s in statuses.items() if s == "done"}
    assert all(s in ("done", "assigned", "queued") for s in statuses.values())
    assert again.proc.poll() is None and math.isfinite(restarted["stamp"])
    # The last change's events were sent again, marked replayed (a kill between the journal and the publishing
    # would have lost them), and counted once above.
    replayed = [json.loads(x.data) for x in m.events[seen:] if json.loads(x.data).get("replayed")]
    key = lambda e: (e["event"], e["task"]["id"], e["step"])  # noqa: E731
    assert before["outbox"] and sorted(map(key, replayed)) == sorted(map(key, before["outbox"]))


def test_a_journal_of_another_episode_is_set_aside_with_a_warning(launch, probe, tmp_path):
    journal = tmp_path / "tasks.json"
    params = lifelong_params(tmp_path, journal=str(journal))
    first = launch("task_manager", params=params, name="first")
    m = Manager(probe, params)
    m.state(0, STARTS)
    m.link_tasks()
    m.task(json.dumps({"id": "old", "errands": [[1, 1]]}))
    m.wait_event("task_assigned", "old")
    first.proc.send_signal(signal.SIGINT)
    assert first.proc.wait(timeout=WAIT) == 0
    assert [t["id"] for t in json.loads(journal.read_text())["tasks"]] == ["old"]
    second = launch("task_manager", params=params, name="second")
    probe.spin_until(lambda: "(restored: episode life-1, step 0, " in second.output(), WAIT, "the restored journal")
    goals = m.state(0, STARTS, episode="life-2")
    assert goals["episode"] == "life-2" and goals["tasks"] == [None] * 4
    assert "state of episode 'life-2', the tasks are of episode 'life-1': the tasks start afresh" in second.output()
    snap = json.loads(journal.read_text())
    assert (snap["episode"], snap["step"], snap["tasks"]) == ("life-2", 0, [])
