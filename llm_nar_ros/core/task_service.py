"""The task service of one lifelong fleet (no ROS here): where tasks come from, who serves which, and the journal.

Tasks come from four sources, each with its ids:

- ``file``: a LoRR problem's tasks through ``core.task_source.TaskPool`` (LoRR's reveal rule); ids ``file-<n>``,
  n the pool's run-wide task id;
- ``generator``: ``core.task_source.RestartGoals`` (POGEMA's restart: every idle online robot always gets one);
  ids ``gen-<n>``;
- ``topic``: mapf/tasks messages (kind "task" of ``core.messages``), each with its own id, errands, an optional
  robot (only it may serve the task) and a priority; or ``{"cancel": id}``;
- ``goal_pose``: one cell (RViz2's goal tool, snapped by the node), given to the nearest idle online robot by
  true path distance; ids ``goal-<n>``.

Who serves what, each time robots are idle (after a state, and after every change from a topic or goal pose):
topic and goal_pose tasks first, higher priority first, then the oldest; a task naming a robot goes to that
robot as soon as it is idle and online, before the unbound ones; the rest through ``core.assignment.assign``
(nearest or batch, by true distance to the current errand). Then tasks taken back from offline robots, then the
file pool's, then the generator's.

``on_state(step, positions, offline)`` is grid_state's state of ``step``: a robot standing on its task's current
errand has done it (``errand_done``; ``task_done`` after the last one, and the file pool reveals the next task,
as ``TaskPool.finished`` does); a robot listed ``offline`` loses its task back to the queue with the errands it
has done (taken by another robot: ``task_reassigned``); idle online robots get tasks. A state of a step already
processed changes nothing, also after a restart from ``snapshot()``: the guarantee of the journal is that no
task is lost and none finishes twice.

Every refusal (a message that is not JSON or breaks its schema, an unknown robot, an errand off the map, on an
obstacle or unreachable, a duplicate id, a cancel of an unknown or finished id) is a ``task_refused`` event
naming the field at fault, and changes nothing else. Events are dicts (``event``, ``step``, ``task``,
``detail``, ...) as mapf/events carries them; the node adds the episode, the stamp and its name.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass
from typing import Iterable, Optional, Sequence

import jsonschema
import numpy as np

from .assignment import ASSIGNERS, assign
from .distance_cache import DistanceCache
from .grid import Cell, GridMap
from .messages import MessageError, parse, validator
from .task_source import RestartGoals, TaskPool
from .tasks import GoalRefused, Task, check_task, goal_refusal

SOURCES = ("file", "topic", "goal_pose", "generator")
QUEUED, ASSIGNED, DONE, REFUSED, CANCELLED = "queued", "assigned", "done", "refused", "cancelled"
OWN_ID_PREFIXES = {"file": "file-", "generator": "gen-", "goal_pose": "goal-"}
SNAPSHOT_FORMAT = 1
TASKS_TOPIC = "mapf/tasks"


class JournalMismatch(ValueError):
    """A snapshot of another fleet, map or task setting than the service it should restore (start afresh)."""


@dataclass
class TaskRecord:
    """One task the service took, whatever became of it. ``robot``: only that robot may serve it; ``serving``:
    the robot serving it now; ``progress``: its errands done; ``left``: the robot it was taken back from."""

    id: str
    source: str
    errands: tuple[Cell, ...]
    priority: int = 0
    robot: Optional[str] = None
    status: str = QUEUED
    serving: Optional[str] = None
    progress: int = 0
    added: int = 0
    assigned: Optional[int] = None
    done: Optional[int] = None
    order: int = 0
    left: Optional[str] = None

    @property
    def errand(self) -> Cell:
        return self.errands[self.progress]

    def to_json(self) -> dict:
        # By hand: dataclasses.asdict deep-copies every field (35 us a record here, 5,000 tasks of a long run
        # 180 ms a journal).
        return {"id": self.id, "source": self.source, "errands": [list(c) for c in self.errands],
                "priority": self.priority, "robot": self.robot, "status": self.status, "serving": self.serving,
                "progress": self.progress, "added": self.added, "assigned": self.assigned, "done": self.done,
                "order": self.order, "left": self.left}

    @property
    def finished(self) -> bool:
        return self.status in (DONE, CANCELLED)

    @classmethod
    def from_json(cls, data: dict) -> "TaskRecord":
        return cls(**{**data, "errands": tuple(tuple(int(v) for v in c) for c in data["errands"])})


def _map_digest(grid: GridMap) -> str:
    return hashlib.sha1(np.packbits(grid.blocked).tobytes() + f"{grid.width}x{grid.height}".encode()).hexdigest()[:16]


def _tasks_digest(tasks: Sequence[Task]) -> str:
    return hashlib.sha1(repr([t.errands for t in tasks]).encode()).hexdigest()[:16]


def _message_field(exc: MessageError, text: str) -> tuple[str, str]:
    """(field, reason) of a refused mapf/tasks message. The schema is a oneOf (a task or a cancel), for which
    jsonschema names only the top level: the payload is checked again against the branch it meant (a cancel
    when it has "cancel"), so a missing or unknown key is named by itself."""
    message = str(exc)
    found = re.match(r"task message: field '([^']*)': (.*)$", message, re.S)
    if found is None:
        if "over the limit" in message:
            return "(size)", message.removeprefix("task message: ")
        return "(json)", message.removeprefix("task message: ")
    field, reason = found.groups()
    if field != "(top level)":
        return field, reason
    payload = json.loads(text)
    branches = validator("task").schema["oneOf"]
    branch = branches[1] if "cancel" in payload else branches[0]
    error = jsonschema.exceptions.best_match(jsonschema.Draft202012Validator(branch).iter_errors(payload))
    if error is None:
        return field, reason
    if error.validator == "required":
        missing = re.match(r"'([^']+)'", error.message)
        return (missing.group(1) if missing else field), error.message
    if error.validator == "additionalProperties":
        extra = sorted(set(payload) - set(branch["properties"]))
        return (extra[0] if extra else field), error.message
    return "/".join(str(p) for p in error.absolute_path) or field, error.message


class TaskService:
    """The tasks of one fleet: ``grid``, ``robots`` (names, in the order of the states' positions), ``starts``
    (the cells assumed before the first state, for the reachability of a new task)."""

    def __init__(self, grid: GridMap, robots: Sequence[str], *, fleet_id: str = "default",
                 starts: Optional[Sequence[Cell]] = None, file_tasks: Sequence[Task] = (), reveal: int = 1,
                 generator: bool = False, seed: int = 0, assignment: str = "nearest"):
        if assignment not in ASSIGNERS:
            raise ValueError(f"unknown assignment {assignment!r} (known: {', '.join(ASSIGNERS)})")
        self.grid, self.robots, self.fleet_id = grid, tuple(robots), fleet_id
        self.index = {name: i for i, name in enumerate(self.robots)}
        self.settings = {"file_tasks": len(file_tasks), "file_digest": _tasks_digest(file_tasks),
                         "reveal": int(reveal), "generator": bool(generator), "seed": int(seed),
                         "assignment": assignment}
        self.assignment = assignment
        self.cache = DistanceCache(grid, max_bytes=64 << 20)
        self.components = grid.components()
        self.rng = np.random.default_rng([int(seed), 27])   # the queue's tie-breaks; the pool has its own
        self.pool = TaskPool(grid, file_tasks, reveal, self.cache, assignment, seed) if file_tasks else None
        self.generator = RestartGoals(grid, len(self.robots), seed) if generator else None
        self.tasks: dict[str, TaskRecord] = {}
        self.refused: list[dict] = []        # {id, source, field, reason, step}
        self.queue: list[str] = []           # open tasks outside the file pool (topic, goal_pose, taken back)
        self.task_of: list[Optional[str]] = [None] * len(self.robots)
        self.positions: list[Cell] = [tuple(map(int, c)) for c in (starts or [])]
        self.offline: set[str] = set()
        self.step: Optional[int] = None      # the last state processed
        self.episode: Optional[str] = None
        self.goals_seq = 0                   # of the node's mapf/goals messages, kept across restarts
        self.order = 0
        self.next_goal = 0
        self.foreign = 0                     # mapf/tasks messages of another fleet, ignored
        self._pool_refused = 0
        self._finished_text: dict[str, str] = {}   # journal text of finished tasks (they never change again)

    # -- events -------------------------------------------------------------------------------------
    def _step(self) -> int:
        return self.step if self.step is not None else 0

    def _event(self, name: str, rec: TaskRecord, detail: str, step: Optional[int] = None, **task) -> dict:
        robot = rec.serving or rec.robot
        payload = {"id": rec.id, "robot": robot, "source": rec.source, **task}
        event = {"event": name, "step": self._step() if step is None else step, "task": payload, "detail": detail}
        if robot is not None:
            event["robots"] = [robot]
        return event

    def refuse(self, source: str, field: str, reason: str, task_id: str = "", where: str = TASKS_TOPIC) -> dict:
        """Record a refusal and return its ``task_refused`` event (the node refuses a goal pose's frame here)."""
        self.refused.append({"id": task_id, "source": source, "field": field, "reason": reason,
                             "step": self._step()})
        return {"event": "task_refused", "step": self._step(), "field": field,
                "detail": f"{where}: field '{field}': {reason}"[:2000],
                "task": {"id": task_id, "robot": None, "source": source, "reason": reason[:500]}}

    # -- input --------------------------------------------------------------------------------------
    def submit(self, text: str, limit: Optional[int] = None) -> list[dict]:
        """A mapf/tasks message: its events (task_added or task_cancelled and what they set off, or one
        task_refused). A message of another fleet is ignored (``foreign`` counts them)."""
        try:
            payload = parse("task", text, limit)
        except MessageError as exc:
            field, reason = _message_field(exc, text)
            return [self.refuse("topic", field, reason, self._id_in(text))]
        if payload.get("fleet", self.fleet_id) != self.fleet_id:
            self.foreign += 1
            return []
        if "cancel" in payload:
            return self.cancel(payload["cancel"])
        return self._add_topic(payload)

    @staticmethod
    def _id_in(text: str) -> str:
        """The id of a refused message, when it has one to name (a string under "id" or "cancel")."""
        try:
            payload = json.loads(text)
        except (ValueError, TypeError, RecursionError):
            return ""
        if isinstance(payload, dict):
            for key in ("id", "cancel"):
                if isinstance(payload.get(key), str):
                    return payload[key][:128]
        return ""

    def _reach_refusal(self, cell: Cell, robot: Optional[str]) -> Optional[str]:
        """Why no robot that may serve a task could reach its first errand ``cell`` from where it was last seen
        (None: one can, or nothing is known of the robots yet)."""
        if not self.positions:
            return None
        if robot is not None:
            return goal_refusal(self.grid, cell, self.positions[self.index[robot]], self.components)
        starts = self.positions
        label = self.components[cell[1], cell[0]]
        if any(self.components[s[1], s[0]] == label for s in starts):
            return None
        return f"{tuple(cell)} is unreachable from every robot's cell"

    def _add_topic(self, payload: dict) -> list[dict]:
        task_id, robot = payload["id"], payload.get("robot")
        errands = tuple(tuple(c) for c in payload["errands"])
        known = self.tasks.get(task_id)
        if known is not None:
            return [self.refuse("topic", "id", f"task {task_id!r} is already known ({known.status})", task_id)]
        own = [p for p in OWN_ID_PREFIXES.values() if task_id.startswith(p)]
        if own:
            return [self.refuse("topic", "id", f"ids starting with {own[0]!r} are the task manager's own "
                                f"({', '.join(OWN_ID_PREFIXES.values())})", task_id)]
        if robot is not None and robot not in self.index:
            return [self.refuse("topic", "robot", f"no robot {robot!r} in this fleet (robots: "
                                f"{', '.join(self.robots[:16])}{' ...' if len(self.robots) > 16 else ''})", task_id)]
        try:
            check_task(self.grid, Task(0, errands), self.components)
        except GoalRefused as exc:
            return [self.refuse("topic", f"errands/{exc.errand}", exc.reason, task_id)]
        reason = self._reach_refusal(errands[0], robot)
        if reason is not None:
            return [self.refuse("topic", "errands/0", reason, task_id)]
        rec = TaskRecord(task_id, "topic", errands, int(payload.get("priority", 0)), robot)
        return self._queue_new(rec)

    def add_goal(self, cell: Cell, where: str = "goal_pose") -> list[dict]:
        """A goal pose snapped to ``cell``: a task ``goal-<n>`` of one errand, for the nearest idle robot."""
        cell = tuple(int(v) for v in cell)
        reason = goal_refusal(self.grid, cell) or self._reach_refusal(cell, None)
        if reason is not None:
            return [self.refuse("goal_pose", "pose.position", reason, where=where)]
        rec = TaskRecord(f"goal-{self.next_goal}", "goal_pose", (cell,))
        self.next_goal += 1
        return self._queue_new(rec)

    def _queue_new(self, rec: TaskRecord) -> list[dict]:
        rec.added, rec.order = self._step(), self.order
        self.order += 1
        self.tasks[rec.id] = rec
        self.queue.append(rec.id)
        for_robot = f" for {rec.robot}" if rec.robot else ""
        events = [self._event("task_added", rec, f"{rec.source} task {rec.id}{for_robot}: errands "
                              f"{[list(c) for c in rec.errands]}, priority {rec.priority}",
                              errands=[list(c) for c in rec.errands], priority=rec.priority)]
        return events + self._assign()

    def cancel(self, task_id: str) -> list[dict]:
        rec = self.tasks.get(task_id)
        if rec is None or rec.status not in (QUEUED, ASSIGNED):
            why = "no such task" if rec is None else f"it is {rec.status} already"
            return [self.refuse(rec.source if rec else "topic", "cancel", f"cannot cancel {task_id!r}: {why}",
                                task_id)]
        events = []
        if rec.status == ASSIGNED:
            self.task_of[self.index[rec.serving]] = None
            detail = f"{rec.id} cancelled: {rec.serving} is idle"
        elif task_id in self.queue:
            self.queue.remove(task_id)
            detail = f"{rec.id} cancelled while queued"
        else:   # revealed by the file pool, not taken yet: the pool reveals the next one in its place
            pool_id = int(rec.id.removeprefix("file-"))
            self.pool.open = [t for t in self.pool.open if t.id != pool_id]
            detail = f"{rec.id} cancelled while revealed"
        events.append(self._event("task_cancelled", rec, detail))
        rec.status, rec.serving = CANCELLED, None
        if rec.source == "file" and self.pool is not None:
            self.pool.finished(Task(0, rec.errands), self._step())
            events += self._sync_pool(self._step())
        return events + self._assign()

    # -- the state ----------------------------------------------------------------------------------
    def on_state(self, step: int, positions: Sequence[Cell], offline: Iterable[str] = ()) -> list[dict]:
        """grid_state's state of ``step``: errands done, tasks of offline robots back to the queue, idle robots
        served. A step at or before the last one processed changes nothing (returns no event)."""
        if self.step is not None and step <= self.step:
            return []
        if len(positions) != len(self.robots):
            raise ValueError(f"{len(positions)} positions for {len(self.robots)} robots")
        self.positions = [tuple(int(v) for v in c) for c in positions]
        self.offline = {r for r in offline if r in self.index}
        first, self.step = self.step is None, step
        events: list[dict] = []
        if first and self.pool is not None:   # LoRR reveals the first tasks at the start of the run
            self.pool.start(step)
            events += self._sync_pool(step)
        for i, robot in enumerate(self.robots):
            task_id = self.task_of[i]
            if task_id is None:
                continue
            rec = self.tasks[task_id]
            if robot in self.offline:
                self._take_back(i, rec)
                continue
            while rec.progress < len(rec.errands) and rec.errand == self.positions[i]:
                rec.progress += 1
                events.append(self._event("errand_done", rec, f"{robot} did errand {rec.progress - 1} of {rec.id} "
                                          f"at {list(self.positions[i])}", errand=rec.progress - 1))
            if rec.progress == len(rec.errands):
                rec.status, rec.done = DONE, step
                self.task_of[i] = None
                events.append(self._event("task_done", rec, f"{robot} finished {rec.id} ({len(rec.errands)} "
                                          f"errands, {step - rec.added} steps after it was added)"))
                if rec.source == "file":
                    self.pool.finished(Task(0, rec.errands), step)
                    events += self._sync_pool(step)
        return events + self._assign()

    def _take_back(self, i: int, rec: TaskRecord) -> None:
        """The task of an offline robot goes back to the queue with the errands it has done."""
        rec.status, rec.left, rec.serving = QUEUED, self.robots[i], None
        self.task_of[i] = None
        self.queue.append(rec.id)

    def _sync_pool(self, step: int) -> list[dict]:
        """Records and events of what the file pool revealed or refused since the last call."""
        events = []
        for task in self.pool.open:
            if f"file-{task.id}" not in self.tasks:
                rec = TaskRecord(f"file-{task.id}", "file", task.errands, added=step, order=self.order)
                self.order += 1
                self.tasks[rec.id] = rec
                events.append(self._event("task_added", rec, f"file task {rec.id} revealed: errands "
                                          f"{[list(c) for c in rec.errands]}", step,
                                          errands=[list(c) for c in rec.errands]))
        for index, reason in self.pool.refused[self._pool_refused:]:
            self.refused.append({"id": f"file#{index}", "source": "file", "field": "", "reason": reason,
                                 "step": step})
            events.append({"event": "task_refused", "step": step, "detail": f"task {index} of the file: {reason}",
                           "task": {"id": f"file#{index}", "robot": None, "source": "file", "reason": reason}})
        self._pool_refused = len(self.pool.refused)
        return events

    # -- assignment ---------------------------------------------------------------------------------
    def _assign(self) -> list[dict]:
        """Hand open tasks to idle online robots (in the order of the module docstring); nothing before the
        first state (where the robots are is not known)."""
        if self.step is None:
            return []
        idle = {i: self.positions[i] for i, t in enumerate(self.task_of)
                if t is None and self.robots[i] not in self.offline}
        events: list[dict] = []
        if not idle:
            return events
        queued = sorted((self.tasks[t] for t in self.queue),
                        key=lambda r: (r.source not in ("topic", "goal_pose"), -r.priority, r.order))
        for rec in queued:
            if rec.robot is not None and self.index[rec.robot] in idle:
                events.append(self._give(self.index[rec.robot], rec))
                del idle[self.index[rec.robot]]
        unbound = [r for r in queued if r.robot is None and r.status == QUEUED]
        if idle and unbound:
            got = assign(self.assignment, self.cache, idle, [Task(k, r.errands[r.progress:])
                                                               for k, r in enumerate(unbound)], self.rng)
            for robot, task in sorted(got.items()):
                events.append(self._give(robot, unbound[task.id]))
                del idle[robot]
        if self.pool is not None and idle:
            for robot, task in sorted(self.pool.take(idle, self.step).items()):
                events.append(self._give(robot, self.tasks[f"file-{task.id}"]))
                del idle[robot]
        if self.generator is not None and idle:
            for robot, task in sorted(self.generator.take(idle, self.step).items()):
                rec = TaskRecord(f"gen-{task.id}", "generator", task.errands, added=self.step, order=self.order)
                self.order += 1
                self.tasks[rec.id] = rec
                events.append(self._event("task_added", rec, f"generated {rec.id}: errand "
                                          f"{list(task.errands[0])}", errands=[list(task.errands[0])]))
                events.append(self._give(robot, rec))
        return events

    def _give(self, i: int, rec: TaskRecord) -> dict:
        robot = self.robots[i]
        if rec.id in self.queue:
            self.queue.remove(rec.id)
        rec.status, rec.serving, rec.assigned = ASSIGNED, robot, self.step
        self.task_of[i] = rec.id
        if rec.left is not None:
            left, rec.left = rec.left, None
            return self._event("task_reassigned", rec, f"{rec.id} to {robot} (left {left}, offline), "
                               f"{rec.progress} of {len(rec.errands)} errands done",
                               reason=f"left {left}: offline")
        return self._event("task_assigned", rec, f"{rec.id} to {robot}: next errand {list(rec.errand)}",
                           errand=rec.progress)

    # -- what the node publishes --------------------------------------------------------------------
    def goals(self) -> list[tuple[Optional[Cell], Optional[str]]]:
        """Per robot: (its current errand, its task id), (None, None) when it has no task."""
        return [(self.tasks[t].errand, t) if t is not None else (None, None) for t in self.task_of]

    def counts(self) -> dict:
        status = [r.status for r in self.tasks.values()]
        idle = sum(1 for i, t in enumerate(self.task_of) if t is None and self.robots[i] not in self.offline)
        return {"done": status.count(DONE), "in_flight": status.count(ASSIGNED), "queued": status.count(QUEUED),
                "refused": len(self.refused), "cancelled": status.count(CANCELLED), "idle": idle}

    # -- journal ------------------------------------------------------------------------------------
    def snapshot(self) -> dict:
        """Everything ``restore`` needs, JSON-ready: every task with its status, the last step processed, the
        pool's and the generator's positions (numpy generator states included)."""
        return {**self.snapshot_without_tasks(), "tasks": [r.to_json() for r in self.tasks.values()]}

    def snapshot_without_tasks(self) -> dict:
        pool = None
        if self.pool is not None:
            p = self.pool
            pool = {"next_index": p.next_index, "next_id": p.next_id, "open": [t.id for t in p.open],
                    "refused": [list(r) for r in p.refused], "assigned_count": p.assigned_count,
                    "rng": p.rng.bit_generator.state}
        gen = None
        if self.generator is not None:
            g = self.generator
            gen = {"next_id": g.next_id, "assigned_count": g.assigned_count,
                   "rngs": [r.bit_generator.state for r in g.rngs]}
        return {"format": SNAPSHOT_FORMAT, "fleet": self.fleet_id, "robots": list(self.robots),
                "map": _map_digest(self.grid), "settings": dict(self.settings), "episode": self.episode,
                "step": self.step, "goals_seq": self.goals_seq, "positions": [list(c) for c in self.positions],
                "offline": sorted(self.offline), "order": self.order, "next_goal": self.next_goal,
                "rng": self.rng.bit_generator.state, "queue": list(self.queue), "refused": list(self.refused),
                "pool": pool, "generator": gen}

    def journal_text(self) -> str:
        """``json.dumps(self.snapshot())`` (compact), with each finished task serialised once: a long run's journal
        is mostly finished tasks, rewritten at every state."""
        snap = self.snapshot_without_tasks()
        parts = []
        for rec in self.tasks.values():
            text = self._finished_text.get(rec.id)
            if text is None:
                text = json.dumps(rec.to_json(), separators=(",", ":"))
                if rec.finished:
                    self._finished_text[rec.id] = text
            parts.append(text)
        head = json.dumps(snap, separators=(",", ":"))
        return f'{head[:-1]},"tasks":[{",".join(parts)}]}}'

    @classmethod
    def restore(cls, snap: dict, grid: GridMap, robots: Sequence[str], **settings) -> "TaskService":
        """The service of ``snapshot()``, for the same fleet and settings as the constructor's (else
        ``JournalMismatch`` saying what differs)."""
        service = cls(grid, robots, **settings)
        if not isinstance(snap, dict) or snap.get("format") != SNAPSHOT_FORMAT:
            raise JournalMismatch(f"not a task journal of format {SNAPSHOT_FORMAT}")
        mine = {"fleet": service.fleet_id, "robots": list(service.robots), "map": _map_digest(grid),
                "settings": service.settings}
        for key, value in mine.items():
            if snap.get(key) != value:
                raise JournalMismatch(f"its {key} {snap.get(key)!r} is not this service's {value!r}")
        try:
            service._load(snap)
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise JournalMismatch(f"it does not load ({type(exc).__name__}: {exc})") from None
        return service

    def _load(self, snap: dict) -> None:
        self.tasks = {r["id"]: TaskRecord.from_json(r) for r in snap["tasks"]}
        self.refused = list(snap["refused"])
        self.queue = list(snap["queue"])
        self.task_of = [None] * len(self.robots)
        for rec in self.tasks.values():
            if rec.status == ASSIGNED:
                self.task_of[self.index[rec.serving]] = rec.id
        self.positions = [tuple(c) for c in snap["positions"]]
        self.offline = set(snap["offline"])
        self.step, self.episode, self.goals_seq = snap["step"], snap["episode"], snap["goals_seq"]
        self.order, self.next_goal = snap["order"], snap["next_goal"]
        self.rng.bit_generator.state = snap["rng"]
        if self.pool is not None:
            p, s = self.pool, snap["pool"]
            p.next_index, p.next_id, p.assigned_count = s["next_index"], s["next_id"], s["assigned_count"]
            p.open = [Task(i, self.tasks[f"file-{i}"].errands, self.tasks[f"file-{i}"].added) for i in s["open"]]
            p.revealed = list(p.open)
            p.refused = [(int(i), str(r)) for i, r in s["refused"]]
            p.rng.bit_generator.state = s["rng"]
            self._pool_refused = len(p.refused)
        if self.generator is not None:
            g, s = self.generator, snap["generator"]
            g.next_id, g.assigned_count = s["next_id"], s["assigned_count"]
            for rng, state in zip(g.rngs, s["rngs"], strict=True):
                rng.bit_generator.state = state
