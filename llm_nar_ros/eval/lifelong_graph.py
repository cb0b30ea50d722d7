"""What an operator sees of a lifelong run on the node graph: the task ledger behind the monitor's throughput
lines, its final figures, the LoRR-like output and the pictures' titles. ROS-free (nodes/episode_monitor.py
feeds it the messages and its clock's time); the offline side is eval/lifelong.py, whose LoRR format and
throughput plot are reused here.

``TaskLedger`` takes the task events of task_manager (``task_added``, ``task_assigned``, ``errand_done``,
``task_done``, ``task_refused``, ``task_cancelled``, ``task_reassigned``: each with ``task: {id, robot, source,
...}``), grid_state's ``robot_offline`` / ``robot_online``, the states (``tasks``, ``offline``) and task_manager's
``mapf/goals`` (``tasks``). Times are graph seconds (the monitor's clock: sim time under use_sim_time), counted
from the run's start (``start``: the episode_start's stamp, or the first state's).

Its figures:
- ``in_flight``: tasks a robot serves now (the newer of the last state's and the last goals' ``tasks``);
- ``queued``: tasks added and neither done, cancelled, refused by the pool nor in flight (a refusal that names
  a ``field`` is a bad mapf/tasks message and takes no task out: the duplicate of a live id leaves it queued);
- ``idle_robots``: robots online without a task; ``offline_robots``: the last state's ``offline``, updated by
  the robot_offline / robot_online events heard since;
- ``tasks_done``: task ids with a task_done; ``tasks_done_twice``: ids with more than one (must stay 0: a task
  manager restarted from its journal finishes none twice).

``minutes_due(now)`` gives one ``MinuteReport`` per graph minute passed since the last one (the monitor's
``throughput`` event). LoRR-like output (``lorr_output``): LoRR's keys where they apply (``teamSize``,
``start``, ``numTaskFinished``, ``makespan``, ``events`` [[step, robot index, task id, errands of the task done
so far], ...] as ``llm-nar lifelong`` writes them, ``tasks`` [[id, step added, [row, col, ...]], ...]) and what
the graph adds (robot names, each task's source and the step it was done, refusals with their reasons,
cancellations, reassignments, offline and online events, graph seconds, the map, planner and fleet).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional, Sequence

from .lifelong import ACTION_MODEL, lorr_start, lorr_task

# The clean ends of a lifelong run (there is no all-at-goal): --steps, --duration, SIGINT.
LIFELONG_CLEAN_REASONS = ("steps", "duration", "stopped")
TASK_EVENTS = ("task_added", "task_assigned", "errand_done", "task_done", "task_refused", "task_cancelled",
               "task_reassigned")
ROBOT_EVENTS = ("robot_offline", "robot_online")
MINUTE_S = 60.0


def map_name(params_files: Sequence[str]) -> str:
    """The map of a run, as the pictures name it: the first params file's base name without .yaml ('' none).
    The later files are the bring-up's generated overrides (DIR/params/<node>.yaml), never the map."""
    if not params_files:
        return ""
    name = Path(params_files[0]).name
    for suffix in (".yaml", ".yml"):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


def picture_title(what: str, map_label: str, planner: str, fleet_id: str, robots: int) -> str:
    """``what`` on the map, by the planner, of the fleet: every picture of a run is titled this way."""
    return (f"{what}: {map_label or 'unknown map'}, planner {planner or 'unknown'}, fleet {fleet_id} "
            f"({robots} robot{'s' if robots != 1 else ''})")


def lifelong_ok(reason: Optional[str], executed_collisions: int) -> bool:
    """A lifelong run ended cleanly: by --steps, --duration or SIGINT, with no executed collision."""
    return reason in LIFELONG_CLEAN_REASONS and executed_collisions == 0


@dataclass(frozen=True)
class MinuteReport:
    """The figures of one graph minute (the monitor's ``throughput`` event)."""

    minute: int                    # 1 for the first minute of the run
    graph_s: float                 # the minute's end, graph seconds from the start
    tasks_done_last_minute: int
    tasks_done: int
    tasks_per_minute: float        # overall: tasks done / minutes since the start
    in_flight: int
    queued: int
    refused: int
    idle_robots: int
    offline_robots: tuple[str, ...]

    def as_dict(self) -> dict:
        return {**asdict(self), "offline_robots": list(self.offline_robots)}

    def line(self) -> str:
        offline = f" ({', '.join(self.offline_robots)})" if self.offline_robots else ""
        return (f"throughput minute {self.minute} (graph {self.graph_s:.0f} s): {self.tasks_done_last_minute} "
                f"tasks done in the last minute, {self.tasks_per_minute:.2f} per minute overall "
                f"({self.tasks_done} done), in flight {self.in_flight}, queued {self.queued}, refused "
                f"{self.refused}, idle robots {self.idle_robots}, offline robots {len(self.offline_robots)}"
                + offline)


def heard_once(events: Sequence[dict]) -> list[dict]:
    """``events`` without the replays of task events already there (a restarted task_manager sends its journal's
    last events again, marked ``replayed``): what a reader of mapf/events counts."""
    seen: set = set()
    out = []
    for e in events:
        task = e.get("task") or {}
        key = (e["event"], task.get("id"), task.get("robot"), task.get("errand"), e.get("step"))
        if e.get("replayed") and key in seen:
            continue
        seen.add(key)
        out.append(e)
    return out


class TaskLedger:
    """The tasks and robots of one lifelong run as the monitor heard them (module docstring)."""

    def __init__(self, robots: Sequence[str]):
        self.robots = list(robots)
        self.index = {r: i for i, r in enumerate(self.robots)}
        self.start_s: Optional[float] = None
        self.minutes_reported = 0
        self.added: dict[str, dict] = {}          # id -> {"step", "source", "errands"}
        self.done: dict[str, list] = {}           # id -> [(step, robot, graph s), ...] one per task_done heard
        self.cancelled: set[str] = set()
        self.pool_refused: set[str] = set()
        self.refusals: list[list] = []            # [step, id or None, field or None, reason]
        self.cancellations: list[list] = []       # [step, id]
        self.reassignments: list[list] = []       # [step, id, robot, reason]
        self.errand_events: list[list] = []       # LoRR: [step, robot index, id, errands done]
        self.offline_log: list[list] = []         # [step, robot, cause]
        self.online_log: list[list] = []          # [step, robot]
        self.state_tasks: list = [None] * len(self.robots)
        self.state_step = -1
        self.goals_tasks: Optional[list] = None
        self.goals_step = -1
        self.goals_done = 0                       # task_manager's count of tasks done, with its newest goals
        self.offline: set[str] = set()
        self.heard: set[tuple] = set()            # (event, id, robot, errand, step) of every task event heard

    def start(self, stamp: float) -> None:
        """The run started at graph time ``stamp`` (the first call wins)."""
        if self.start_s is None:
            self.start_s = float(stamp)

    def since_start(self, now: float) -> float:
        return max(0.0, now - self.start_s) if self.start_s is not None else 0.0

    # --- what comes in -------------------------------------------------------------------------------------
    def task_event(self, event: dict, now: float) -> None:
        """One task event of task_manager, heard at graph time ``now``."""
        name, task, step = event["event"], event.get("task") or {}, int(event.get("step", 0))
        tid = task.get("id") or None   # a message refused before its id was read names the task ""
        key = (name, tid, task.get("robot"), task.get("errand"), step)
        if event.get("replayed") and key in self.heard:
            return   # a restarted task_manager's replay of an event heard before it was killed
        self.heard.add(key)
        if name == "task_refused":
            reason = task.get("reason") or event.get("detail", "")
            self.refusals.append([step, tid, event.get("field"), reason])
            if tid is not None and "field" not in event:
                self.pool_refused.add(tid)   # the pool gave up an added task (a bad message adds none)
            return
        if tid is None:
            return
        if name == "task_added":
            self.added.setdefault(tid, {"step": step, "source": task.get("source"),
                                        "errands": [list(c) for c in task.get("errands") or []]})
        elif name == "errand_done":
            robot = self.index.get(task.get("robot"), -1)
            self.errand_events.append([step, robot, tid, int(task.get("errand", 0)) + 1])
        elif name == "task_done":
            self.done.setdefault(tid, []).append((step, task.get("robot"), self.since_start(now)))
        elif name == "task_cancelled":
            self.cancelled.add(tid)
            self.cancellations.append([step, tid])
        elif name == "task_reassigned":
            self.reassignments.append([step, tid, task.get("robot"), task.get("reason") or event.get("detail", "")])

    def robot_event(self, event: dict) -> None:
        robot, step = event.get("robot") or (event.get("robots") or [None])[0], int(event.get("step", 0))
        if robot is None:
            return
        if event["event"] == "robot_offline":
            self.offline.add(robot)
            self.offline_log.append([step, robot, event.get("cause")])
        else:
            self.offline.discard(robot)
            self.online_log.append([step, robot])

    def state(self, state: dict) -> None:
        """A declared state: its tasks and offline robots (lifelong fields; absent: none)."""
        tasks = state.get("tasks")
        self.state_tasks = list(tasks) if tasks is not None else [None] * len(self.robots)
        self.state_step = int(state["step"])
        self.offline = set(state.get("offline") or [])

    def goals(self, goals: dict) -> None:
        """task_manager's mapf/goals: each robot's task, newer than the state it answers."""
        self.goals_tasks, self.goals_step = list(goals["tasks"]), int(goals["step"])
        self.goals_done = int(goals.get("done", 0))

    def all_heard(self, step: int) -> bool:
        """task_manager answered the state of ``step`` and every task_done it counts has been heard: what the
        monitor waits for after the final metrics (its last events may still be on their way)."""
        return self.goals_step >= step and len(self.done) >= self.goals_done

    # --- figures -------------------------------------------------------------------------------------------
    def current_tasks(self) -> list:
        if self.goals_tasks is not None and self.goals_step >= self.state_step:
            return self.goals_tasks
        return self.state_tasks

    def in_flight(self) -> set[str]:
        return {t for t in self.current_tasks() if t is not None}

    def queued(self) -> int:
        gone = set(self.done) | self.cancelled | self.pool_refused | self.in_flight()
        return sum(1 for t in self.added if t not in gone)

    def idle_robots(self) -> int:
        return sum(1 for r, t in zip(self.robots, self.current_tasks()) if t is None and r not in self.offline)

    def tasks_done_twice(self) -> list[str]:
        return sorted(t for t, done in self.done.items() if len(done) > 1)

    def done_times(self) -> list[float]:
        """Graph seconds from the start of each task's (first) task_done."""
        return sorted(done[0][2] for done in self.done.values())

    def minutes_due(self, now: float) -> list[MinuteReport]:
        """One report per graph minute that ended by ``now`` since the last call (several after a clock jump)."""
        if self.start_s is None:
            return []
        out = []
        while self.since_start(now) >= MINUTE_S * (self.minutes_reported + 1):
            self.minutes_reported += 1
            k = self.minutes_reported
            times = self.done_times()
            end = MINUTE_S * k
            # Minute k is [end - 60, end): a task done at its very end is the next minute's.
            done_by_end = sum(1 for t in times if t < end)
            out.append(MinuteReport(
                minute=k, graph_s=end,
                tasks_done_last_minute=sum(1 for t in times if end - MINUTE_S <= t < end),
                tasks_done=done_by_end, tasks_per_minute=round(done_by_end / k, 4),
                in_flight=len(self.in_flight()), queued=self.queued(), refused=len(self.refusals),
                idle_robots=self.idle_robots(), offline_robots=tuple(sorted(self.offline))))
        return out

    def figures(self, steps: int, graph_seconds: float) -> dict:
        """The lifelong figures of the final report (the monitor's last JSON line)."""
        done = len(self.done)
        return {
            "tasks_done": done,
            "throughput": round(done / steps, 6) if steps else 0.0,
            "tasks_per_minute": round(done / (graph_seconds / MINUTE_S), 4) if graph_seconds > 0 else 0.0,
            "in_flight": len(self.in_flight()),
            "queued": self.queued(),
            "refused": len(self.refusals),
            "cancelled": len(self.cancelled),
            "reassigned": len(self.reassignments),
            "offline_events": len(self.offline_log),
            "tasks_done_twice": len(self.tasks_done_twice()),
            "graph_seconds": round(graph_seconds, 3),
        }

    def finished_per_step(self, steps: int) -> list[int]:
        """Tasks done at each step 1..steps (LifelongCounters.finished_per_step's shape, for the plot)."""
        counts = [0] * max(steps, 0)
        for done in self.done.values():
            step = done[0][0]
            if 1 <= step <= len(counts):
                counts[step - 1] += 1
        return counts

    def lorr_output(self, grid, starts, steps: int, graph_seconds: float, *, map_label: str = "",
                    planner: str = "", fleet_id: str = "") -> dict:
        """The run in LoRR's output shape where it applies, and what the graph adds (module docstring)."""
        tasks = [lorr_task(grid, tid, rec["step"], rec["errands"]) for tid, rec in self.added.items()]
        figures = self.figures(steps, graph_seconds)
        return {
            "actionModel": ACTION_MODEL,
            "teamSize": len(self.robots),
            **lorr_start(grid, starts),
            "numTaskFinished": figures["tasks_done"],
            "makespan": steps,
            "events": self.errand_events,
            "tasks": tasks,
            # What the graph adds.
            "robots": self.robots,
            "taskSources": {tid: rec["source"] for tid, rec in self.added.items()},
            "tasksDone": [[done[0][0], self.index.get(done[0][1], -1), tid, round(done[0][2], 3)]
                          for tid, done in self.done.items()],
            "tasksDoneTwice": self.tasks_done_twice(),
            "refused": self.refusals,
            "cancelled": self.cancellations,
            "reassigned": self.reassignments,
            "offline": self.offline_log,
            "online": self.online_log,
            "graphSeconds": figures["graph_seconds"],
            "tasksPerMinute": figures["tasks_per_minute"],
            "throughputPerStep": figures["throughput"],
            "map": map_label,
            "planner": planner,
            "fleet": fleet_id,
        }
