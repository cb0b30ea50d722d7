"""task_manager node: the tasks of a lifelong fleet. mapf/state, mapf/tasks and RViz2's goal pose in; mapf/goals
(latched) and the task events out. All task logic lives in core/task_service.py; this node converts messages,
reads the node clock and keeps the journal.

- Tasks come from a LoRR problem file (``tasks_file``: its team size must be the fleet's robot count and its map
  the fleet's), the seeded generator (``generator``), ``mapf/tasks`` (std_msgs/String JSON, msg_schemas/
  mapf_task.schema.json: a task, or ``{"cancel": id}``) and ``goal_pose_topic`` (geometry_msgs/PoseStamped in
  the map frame, snapped to its cell, for the nearest idle robot; the QoS of RViz2's "2D Goal Pose" tool).
- Every mapf/tasks message is answered on mapf/events: ``task_added`` (then ``task_assigned`` when a robot is
  idle), ``task_cancelled``, or ``task_refused`` naming the field at fault. A bad message never stops the node.
- After every state it processed (core/step_gate.py decides which it takes) and every change from a task or a
  goal pose it publishes ``mapf/goals``: each robot's current errand and task; grid_state carries them in its
  next state.
- ``journal``: a JSON file rewritten atomically before anything is published of a change; a restarted
  task_manager with the same file goes on where it was: a state already processed is not processed again, so no
  task is lost and none finishes twice. The journal also keeps the events of its last change (``outbox``): a
  restarted task_manager sends them again, marked ``replayed``, since a kill between the write and the publishing
  would lose them; a reader that heard one already ignores it (at least once, never counted twice). A journal of
  another fleet, map, task setting or episode is set aside with a warning.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Optional

from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from ..core.assignment import ASSIGNERS
from ..core.errors import ConfigError, MapError
from ..core.lorr import read_lorr_problem
from ..core.messages import max_bytes
from ..core.step_gate import StepGate
from ..core.task_service import TASKS_TOPIC, JournalMismatch, TaskService
from .common import (EVENTS_QOS, LATCHED_QOS, RELIABLE_QOS, Throttled, declare, declare_fleet, params_source,
                     parse_or_drop, run, to_json_msg, write_journal)
from .pose_topics import FRAME_ID

GOALS_TOPIC = "mapf/goals"
DISCOVERY_S = 5.0   # wall seconds a starting node waits at most for a reader of its events
# RViz2's goal tool publishes with rclcpp::QoS(5) (rviz_default_plugins goal_tool.cpp): reliable, volatile,
# keep last 5. The same here: a reliable reader matches it, and a transient-local one would not match.
GOAL_POSE_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                           history=HistoryPolicy.KEEP_LAST)


class TaskManagerNode(Node):
    def __init__(self):
        super().__init__("task_manager")
        self.config = declare_fleet(self)
        tasks_file = declare(self, "tasks_file", "", "LoRR problem JSON whose tasks the fleet serves (its teamSize "
                             "is the fleet's robot count, its map the fleet's map); '' none")
        generator = declare(self, "generator", False, "give every idle online robot a random errand of its own "
                            "connected component (POGEMA's restart), seeded by `seed`")
        seed = declare(self, "seed", 0, "seed of the generator and of the assignment's tie-breaks", low=0,
                       high=2**31 - 1)
        assignment = declare(self, "assignment", "nearest", "nearest (oldest task first, to the nearest idle robot "
                             "by true distance) or batch (least summed distance)", choices=ASSIGNERS)
        self.journal = declare(self, "journal", "", "JSON file of every task and the last state processed, "
                               "rewritten at every change; a restart with it goes on where it was ('' none)")
        self.goal_topic = declare(self, "goal_pose_topic", "goal_pose", "geometry_msgs/PoseStamped goals in the "
                                  "map frame (RViz2's 2D Goal Pose tool); '' none")
        if not self.config.lifelong:
            raise ConfigError(f"{params_source(self)}: parameter 'mode': task_manager serves a lifelong fleet, "
                              f"the fleet's mode is {self.config.mode!r} (set mode: lifelong)")
        file_tasks, reveal = self._read_tasks(tasks_file)
        self.settings = dict(fleet_id=self.config.fleet_id, starts=self.config.starts, file_tasks=file_tasks,
                             reveal=reveal, generator=generator, seed=seed, assignment=assignment)
        self.throttled = Throttled(self)
        self.outbox: list[dict] = []   # the journal's last events, sent again (replayed) once a reader is there
        self.started, self.discovered, self.held = time.monotonic(), False, None
        self.create_timer(0.1, self._held_state, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.service, opened = self._open_journal()
        self.gate = StepGate(self.config.robots, self.config.grid)
        self.pub_goals = self.create_publisher(String, GOALS_TOPIC, LATCHED_QOS)
        self.pub_events = self.create_publisher(String, "mapf/events", EVENTS_QOS)
        self.create_subscription(String, "mapf/state", self.on_state, LATCHED_QOS)
        self.create_subscription(String, TASKS_TOPIC, self.on_task, RELIABLE_QOS)
        if self.goal_topic:
            self.create_subscription(PoseStamped, self.goal_topic, self.on_goal_pose, GOAL_POSE_QOS)
        self.commit([], goals=True)
        if self.outbox:
            self.replay_timer = self.create_timer(0.2, self._replay, clock=Clock(clock_type=ClockType.STEADY_TIME))
            self.replay_deadline = time.monotonic() + 10.0
        sources = [f"file {tasks_file} ({len(file_tasks)} tasks, {reveal} revealed)"] if file_tasks else []
        sources += ["the generator"] if generator else []
        sources += [TASKS_TOPIC] + ([self.goal_topic] if self.goal_topic else [])
        self.get_logger().info(f"task_manager ready: {len(self.config.robots)} robots, tasks from "
                               f"{', '.join(sources)}; assignment {assignment}; journal {self.journal or 'none'}"
                               f" ({opened})")

    def _read_tasks(self, path: str) -> tuple[tuple, int]:
        if not path:
            return (), 1
        def fail(why: str) -> ConfigError:
            return ConfigError(f"{params_source(self)}: parameter 'tasks_file': {why}")
        try:
            problem = read_lorr_problem(path)
        except MapError as exc:
            raise fail(str(exc)) from None
        grid, n = self.config.grid, len(self.config.robots)
        if problem.team_size != n:
            raise fail(f"{path} is a team of {problem.team_size} robots (teamSize), the fleet has {n}")
        if (problem.grid.width, problem.grid.height) != (grid.width, grid.height):
            raise fail(f"{path} is a {problem.grid.width}x{problem.grid.height} map, the fleet's map is "
                       f"{grid.width}x{grid.height}")
        if (problem.grid.blocked != grid.blocked).any():
            raise fail(f"{path}: its map's obstacles are not the fleet's (map_rows)")
        return problem.tasks, problem.reveal_count

    # -- journal ------------------------------------------------------------------------------------
    def fresh(self) -> TaskService:
        return TaskService(self.config.grid, self.config.robots, **self.settings)

    def _open_journal(self) -> tuple[TaskService, str]:
        """The service of the journal, or a fresh one (with a warning when the journal does not fit)."""
        if not self.journal or not Path(self.journal).is_file():
            return self.fresh(), "new"
        try:
            snap = json.loads(Path(self.journal).read_text())
            self.outbox = list(snap.pop("outbox", None) or []) if isinstance(snap, dict) else []
            service = TaskService.restore(snap, self.config.grid, self.config.robots, **self.settings)
        except (OSError, ValueError, JournalMismatch) as exc:
            self.get_logger().warning(f"journal {self.journal} set aside ({exc}): the tasks start afresh")
            return self.fresh(), "set aside, afresh"
        c = service.counts()
        return service, (f"restored: episode {service.episode}, step {service.step}, {c['done']} done, "
                         f"{c['in_flight']} in flight, {c['queued']} queued")

    def _write_journal(self, outbox: list[dict] = ()) -> None:
        if not self.journal:
            return
        text = self.service.journal_text()
        # The journal is one JSON object: the outbox goes in as one more key, written in the same atomic step.
        write_journal(self.journal, text[:-1] + ',"outbox":' + json.dumps(list(outbox), separators=(",", ":")) + "}")

    # -- output -------------------------------------------------------------------------------------
    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def commit(self, events: list[dict], goals: bool) -> None:
        """Journal first, then publish (the events before the goals they led to): a kill in between loses these
        messages, never repeats a change."""
        if goals:
            self.service.goals_seq += 1
        stamp, episode = self.now(), self.service.episode or ""
        out = [{**event, "episode": episode, "stamp": stamp, "source": "task_manager"} for event in events]
        self._write_journal(self.outbox + out)   # replays not yet sent stay in the outbox
        for event in out:
            if event["event"] == "task_refused":
                self.throttled.warn(f"task refused: {event['detail']}")
            self.pub_events.publish(to_json_msg(event))
        if goals:
            cells, tasks = zip(*self.service.goals())
            payload = {"fleet": self.config.fleet_id, "seq": self.service.goals_seq,
                       "step": self.service.step or 0, "stamp": stamp, "done": self.service.counts()["done"],
                       "robots": list(self.config.robots),
                       "goals": [None if c is None else list(c) for c in cells], "tasks": list(tasks)}
            if self.service.episode is not None:
                payload["episode"] = self.service.episode
            self.pub_goals.publish(to_json_msg(payload))

    def _replay(self) -> None:
        """The events of the journal's last change again, marked ``replayed``, once mapf/events has a reader (or
        after 10 s): the process before this one may have been killed between its journal and its publishing."""
        if self.pub_events.get_subscription_count() == 0 and time.monotonic() < self.replay_deadline:
            return
        self.replay_timer.cancel()
        for event in self.outbox:
            self.pub_events.publish(to_json_msg({**event, "replayed": True}))
        self.get_logger().info(f"replayed the {len(self.outbox)} events of the journal's last change")
        self.outbox = []

    # -- input --------------------------------------------------------------------------------------
    def _readers_found(self) -> bool:
        """mapf/events has a reader, or DISCOVERY_S passed: until then a (re)started node holds its first states
        back, since a reliable volatile writer drops what it sends before its readers are matched (measured: a
        restarted task_manager's errand_done / task_done for the latched state never reached the monitor)."""
        if self.discovered:
            return True
        self.discovered = (self.pub_events.get_subscription_count() > 0
                           or time.monotonic() - self.started > DISCOVERY_S)
        return self.discovered

    def _held_state(self) -> None:
        if self.held is not None and self._readers_found():
            msg, self.held = self.held, None
            self.on_state(msg)

    def on_state(self, msg: String) -> None:
        if not self._readers_found():
            self.held = msg   # the newest (latched) state, taken once readers are there
            return
        state = parse_or_drop(self.throttled, "state", msg)
        if state is None:
            return
        admission = self.gate.admit(state)
        if admission.reason:
            self.throttled.warn(admission.reason)
        if admission.kind not in ("go", "done"):   # a done state still counts the errands of its cells
            return
        episode = state["episode"]
        if self.service.episode is None:
            self.service.episode = episode
        elif self.service.episode != episode:
            self.get_logger().warning(f"state of episode {episode!r}, the tasks are of episode "
                                      f"{self.service.episode!r}: the tasks start afresh")
            self.service = self.fresh()
            self.service.episode = episode
        before = self.service.step
        events = self.service.on_state(state["step"], [tuple(p) for p in state["positions"]],
                                       state.get("offline", ()))
        self.gate.record(admission)
        if self.service.step != before:
            self.commit(events, goals=True)

    def on_task(self, msg: String) -> None:
        foreign = self.service.foreign
        events = self.service.submit(msg.data, max_bytes("task", len(self.config.robots)))
        if self.service.foreign != foreign:
            self.throttled.warn(f"ignored a {TASKS_TOPIC} message of another fleet (this is {self.config.fleet_id!r})")
            return
        self.commit(events, goals=any(e["event"] != "task_refused" for e in events))

    def on_goal_pose(self, msg: PoseStamped) -> None:
        where = self.goal_topic
        x, y = msg.pose.position.x, msg.pose.position.y
        events: Optional[list[dict]] = None
        if msg.header.frame_id != FRAME_ID:
            events = [self.service.refuse("goal_pose", "header.frame_id", f"frame {msg.header.frame_id!r} is not the "
                                          f"map frame {FRAME_ID!r}", where=where)]
        elif not (math.isfinite(x) and math.isfinite(y)):
            events = [self.service.refuse("goal_pose", "pose.position", f"({x}, {y}) is not finite", where=where)]
        else:
            cell = self.config.grid.cell_at((x, y))
            events = self.service.add_goal(cell, where=where)
            self.get_logger().info(f"{where} ({x:.2f}, {y:.2f}) m is cell {list(cell)}")
        self.commit(events, goals=any(e["event"] != "task_refused" for e in events))


def main(args=None) -> int:
    return run(TaskManagerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
