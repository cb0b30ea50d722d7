"""episode_monitor node: waits for an episode's finish event, prints its metrics, draws the mocap tracks.

Used by scripts/bringup.sh. Its last line of output is one JSON object with at least finished, ok, reason,
success_rate, average_step, csr, steps and executed_collisions, the counts of the incidents raised
(``events``), how far any robot got outside the map (``max_outside_map_m``) and where the picture and logs
went. A finish is accepted only from this fleet (the fleet id), for the episode whose start it heard, and
only when its step is the last state's: a forged finish of another episode is ignored and logged.

Exit status: 0 the episode finished by its rules (all at goal or T_max) with no executed collision and no
failure; 1 it ended in a failure (collision, robot_timeout, geofence, node_lost, ...) or passed ``timeout_s``
after it started (lifelong: only the start is bounded); 3 no episode started within ``timeout_s`` (wall clock).

Lifelong mode (fleet parameter ``mode: lifelong``; the bookkeeping is eval/lifelong_graph.py's TaskLedger): it
also hears task_manager's task events and ``mapf/goals``, grid_state's robot_offline / robot_online and the
states' ``tasks`` and ``offline``. Once a graph minute (its clock: sim time under use_sim_time, counted from the
episode's start) it logs a ``throughput minute ...`` line and publishes a ``throughput`` event: ``value`` is the
tasks done in that minute, ``throughput`` holds the minute's figures (tasks done in the last minute and overall,
tasks per minute, in flight, queued, refused, idle robots, offline robots). Task events are counted, not logged
one by one (refusals, cancellations and reassignments are). The run ends with grid_state's episode_finish and
task_manager's answer to the final state (its goals of that step, and every task_done they count: at most
FINAL_WAIT_S wall seconds later, then a warning); ``ok`` is the monitor's own verdict: a clean end (reason
steps, duration or stopped) with no executed collision.
The final JSON line adds tasks_done, throughput (tasks per step), tasks_per_minute, in_flight, queued, refused,
cancelled, reassigned, offline_events, tasks_done_twice (must be 0) and graph_seconds; ``log_dir`` gets
lorr_output.json (LoRR-like) and, unless ``picture`` is '', throughput.png (tasks done over steps and over
graph time) beside the tracks picture.

Pictures are titled with the map (the first params file's name), the ``planner`` parameter (bringup.sh passes
it) and the fleet (its id and robot count).
"""

from __future__ import annotations

import json
import time
from collections import Counter
from pathlib import Path

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import String

from ..core.step_gate import DONE, GO, StepGate
from ..eval.lifelong_graph import ROBOT_EVENTS, TASK_EVENTS, TaskLedger, lifelong_ok, map_name, picture_title
from .common import (LATCHED_QOS, EVENTS_QOS, Throttled, count_drop, declare, declare_fleet, params_files,
                     parse_or_drop, run, to_json_msg)
from .pose_topics import subscribe_poses

# Lifelong: after the final metrics the monitor listens until task_manager's goals of the final step and every
# task_done they count have come (TaskLedger.all_heard), at most FINAL_WAIT_S wall seconds.
FINAL_WAIT_S = 20.0
INCIDENTS = ("collision", "robot_timeout", "stale", "refused", "geofence", "node_lost", "node_back", "stall",
             "episode_paused", "episode_resumed", "replan", "llm_fallback", "fusion_degraded", "dropped_message",
             "robot_displaced", "forged_state", "robot_delayed", "robot_released")
# Lifelong task events too frequent to log one by one (counted, and summed up once a graph minute).
QUIET_TASK_EVENTS = ("task_added", "task_assigned", "errand_done", "task_done")
# kinematic_sim's holds (core/delays.py): counted, not logged one by one (a delayed fleet of 150 has several a second)
QUIET_INCIDENTS = ("robot_delayed", "robot_released")


class EpisodeMonitor(Node):
    def __init__(self):
        super().__init__("episode_monitor")
        self.config = declare_fleet(self)
        self.timeout_s = declare(self, "timeout_s", 300.0, "give up after this many wall-clock seconds",
                                 low=1.0, high=86400.0, live=True)
        self.picture = declare(self, "picture", "", "PNG file for the robots' mocap tracks ('' for none)")
        self.log_dir = declare(self, "log_dir", "", "directory for events.jsonl and tracks.json, the "
                               "episode's record ('' for none)")
        self.planner = declare(self, "planner", "", "the planner the graph runs, for the pictures' titles "
                               "('' unknown)")
        self.map_label = map_name(params_files())
        self.tracks: dict[str, list[tuple[float, float, float]]] = {r: [] for r in self.config.robots}
        self.max_outside = 0.0   # metres beyond the map, over every mocap sample heard
        self.track_step_sq = (0.5 * self.config.grid.cell_size) ** 2
        self.ledger = None   # lifelong mode: the task ledger (made below)
        self.finish = None
        self.finish_by = None        # lifelong: the wall time the monitor ends at after the finish, at the latest
        self.episode = None          # the episode whose start this monitor heard
        self.last_state_step = None
        # Only states that could follow the ones before count (a forged one of a later step must not make the
        # true finish look forged). By cells: the true state of a step whose plausible forgery came first is
        # taken too, or the next step would be measured from the forged cells and dropped.
        self.gate = StepGate(self.config.robots, self.config.grid, by_cells=True)
        self.counts: Counter = Counter()
        self.ignored = 0
        self.tpg_refusals = 0        # execution tpg: targets of the temporal plan graph the dispatcher refused
        self.started = time.monotonic()
        self.throttled = Throttled(self)
        self.events_file = None
        if self.log_dir:
            Path(self.log_dir).mkdir(parents=True, exist_ok=True)
            self.events_file = open(Path(self.log_dir) / "events.jsonl", "a")
        # with history: what a node said before this reader was matched with it is kept too (qos.EVENTS_QOS)
        self.create_subscription(String, "mapf/events", self.on_event, EVENTS_QOS)
        self.create_subscription(String, "mapf/state", self.on_state, LATCHED_QOS)
        if self.config.lifelong:
            self.ledger = TaskLedger(self.config.robots)
            self.pub_events = self.create_publisher(String, "mapf/events", EVENTS_QOS)
            self.create_subscription(String, "mapf/goals", self.on_goals, LATCHED_QOS)
        subscribe_poses(self, self.config, "mocap", self.on_pose)
        # A wall-clock timer: under use_sim_time a ROS timer would stop with a dead simulator.
        self.create_timer(0.1, self.check_timeout, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_pose(self, index: int, pose: Pose, stamp: Time) -> None:
        t = stamp.sec + 1e-9 * stamp.nanosec
        x, y = pose.position.x, pose.position.y
        self.max_outside = max(self.max_outside, self.config.outside_map(x, y))
        track = self.tracks[self.config.robots[index]]
        # A lifelong run lasts hours: every mocap sample (64 robots at 100 Hz, 23 million an hour) would take
        # gigabytes. It keeps a sample once the robot is half a cell from the last one kept: enough to draw
        # its moves from cell to cell. An episode keeps every sample, as before.
        if self.ledger is not None and track:
            _, px, py = track[-1]
            if (x - px) ** 2 + (y - py) ** 2 < self.track_step_sq:
                return
        track.append((t, x, y))

    def on_state(self, msg: String) -> None:
        state = parse_or_drop(self.throttled, "state", msg)
        if state is None:
            return
        admission = self.gate.admit(state)
        if admission.reason:
            self.throttled.warn(admission.reason)
        if admission.kind not in (GO, DONE):
            return
        self.gate.record(admission)
        if self.episode is None:
            self.episode = state["episode"]  # the start event was missed (a late match): the state says it
        if state["episode"] == self.episode:
            self.last_state_step = state["step"]
            if self.ledger is not None:
                self.ledger.start(state["stamp"])
                self.ledger.state(state)

    def on_goals(self, msg: String) -> None:
        goals = parse_or_drop(self.throttled, "goals", msg)
        if goals is None:
            return
        if goals["robots"] != list(self.config.robots) or len(goals["tasks"]) != len(self.config.robots):
            count_drop(self.throttled, "mapf/goals", f"robots {goals['robots'][:8]} are not the fleet's "
                       f"{list(self.config.robots)[:8]}")
            return
        if self.episode is not None and goals.get("episode", self.episode) != self.episode:
            return
        self.ledger.goals(goals)

    def on_event(self, msg: String) -> None:
        event = parse_or_drop(self.throttled, "events", msg)
        if event is None:
            return
        if self.events_file is not None:
            self.events_file.write(json.dumps({**event, "wall": time.time()}) + "\n")
            self.events_file.flush()
        name = event["event"]
        if name == "episode_start" and event.get("source") == "grid_state" and self.episode is None:
            self.episode = event["episode"]
        if name == "episode_start" and self.ledger is not None and event["episode"] == self.episode:
            self.ledger.start(event["stamp"])
        if name == "episode_finish":
            why = None
            if event["episode"] != self.episode:
                why = f"its episode {event['episode']!r} is not the one that started ({self.episode!r})"
            elif (self.last_state_step is not None and "metrics" in event
                  and event["metrics"]["steps"] != self.last_state_step):
                why = f"it reports {event['metrics']['steps']} steps, the last state is step {self.last_state_step}"
            elif "metrics" not in event:
                why = "it carries no metrics"
            if why is not None:
                self.ignored += 1
                self.get_logger().warning(f"ignored an episode_finish from {event.get('source', '?')}: {why}")
                return
            self.finish = event
            self.get_logger().info(f"event episode_finish (episode {event['episode']}, step {event['step']}): "
                                   f"{event.get('detail', '')}")
            if self.ledger is None:
                raise SystemExit(0 if self.finish_ok() else 1)
            # Lifelong: task_manager answers the final state with its last task events, which may come after this
            # finish (another writer): the monitor ends once it heard them (check_timeout), so the figures and
            # lorr_output.json count them.
            self.finish_by = time.monotonic() + FINAL_WAIT_S
            return
        if self.episode is not None and event["episode"] not in (self.episode, ""):
            return
        if name == "refused" and event.get("cause") == "tpg":
            self.tpg_refusals += 1
        if name in INCIDENTS:
            self.counts[name] += 1
            if name in QUIET_INCIDENTS:
                return
        if self.ledger is not None:
            if name == "throughput" and event.get("source") == self.get_name():
                return  # our own, logged when it was sent
            if name in TASK_EVENTS or name in ROBOT_EVENTS:
                self.counts[name] += 1
                if name in TASK_EVENTS:
                    self.ledger.task_event(event, self.graph_now())
                else:
                    self.ledger.robot_event(event)
                if name in QUIET_TASK_EVENTS:
                    return
        if name != "step":
            self.get_logger().info(f"event {name} (episode {event['episode']}, step {event['step']})"
                                   + (f": {event['detail']}" if event.get("detail") else ""))

    def finish_ok(self) -> bool:
        """The verdict of the finish heard: grid_state's ``ok`` in episode mode; in lifelong mode a clean end
        (steps, duration, stopped) with no executed collision, decided here."""
        metrics = self.finish["metrics"]
        if self.ledger is None:
            return bool(metrics.get("ok", False))
        return lifelong_ok(metrics.get("reason"), metrics["executed_collisions"])

    def graph_now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def report_minutes(self) -> None:
        """Log and publish one throughput event per graph minute passed (lifelong mode)."""
        now = self.graph_now()
        if now <= 0.0:
            return  # sim time before the first /clock
        for minute in self.ledger.minutes_due(now):
            line = minute.line()
            self.get_logger().info(line)
            self.pub_events.publish(to_json_msg({
                "event": "throughput", "episode": self.episode or "", "step": max(self.last_state_step or 0, 0),
                "stamp": now, "source": self.get_name(), "value": minute.tasks_done_last_minute, "detail": line,
                "robots": list(minute.offline_robots), "throughput": minute.as_dict()}))

    def check_timeout(self) -> None:
        if self.finish is not None and self.finish_by is not None:
            step = self.finish["metrics"]["steps"]
            if self.ledger.all_heard(step):
                raise SystemExit(0 if self.finish_ok() else 1)
            if time.monotonic() >= self.finish_by:
                self.get_logger().warning(
                    f"task_manager's last task events not all heard {FINAL_WAIT_S:.0f} s after the finish (its goals "
                    f"answer step {self.ledger.goals_step} of {step}, {self.ledger.goals_done} tasks done by them, "
                    f"{len(self.ledger.done)} task_done heard): the figures count what was heard")
                raise SystemExit(0 if self.finish_ok() else 1)
            return
        if self.ledger is not None:
            self.report_minutes()
        if self.config.lifelong and self.episode is not None:
            return   # a lifelong run ends by its steps, its duration or SIGINT: timeout_s bounds only its start
        if time.monotonic() - self.started > self.timeout_s:
            self.get_logger().warning(f"no finished episode within timeout_s {self.timeout_s} s"
                                      + ("" if self.episode else " (no episode started)"))
            raise SystemExit(1 if self.episode is not None else 3)

    def report(self) -> dict:
        out = {"finished": self.finish is not None, "fleet": self.config.fleet_id}
        if self.finish is not None:
            out.update(self.finish["metrics"])
            out.setdefault("ok", False)
            if self.ledger is not None:
                out["ok"] = self.finish_ok()
            out["episode"] = self.finish["episode"]
        else:
            # No finish came: the collisions grid_state raised are all the graph knows of (the metrics always
            # carry the figure).
            out.update({"ok": False, "reason": "monitor_timeout" if self.episode else "no_episode",
                        "episode": self.episode, "executed_collisions": self.counts.get("collision", 0)})
        out["events"] = dict(sorted(self.counts.items()))
        out["replans"] = self.counts.get("replan", 0)
        out["ignored_finishes"] = self.ignored
        if self.config.execution == "tpg":
            out["tpg_refusals"] = self.tpg_refusals
        out["max_outside_map_m"] = round(self.max_outside, 4)
        if self.ledger is not None:
            out.update(self.lifelong_report(out))
        if self.log_dir:
            (Path(self.log_dir) / "tracks.json").write_text(json.dumps(self.tracks))
            out["log_dir"] = self.log_dir
        if self.picture and any(self.tracks.values()):
            from ..eval.plots import plot_tracks

            plot_tracks(self.config, {r: [(x, y) for _, x, y in tr] for r, tr in self.tracks.items()},
                        self.picture, title=self.title("mocap tracks"), goals=self.ledger is None)
            out["picture"] = self.picture
        return out

    def title(self, what: str) -> str:
        return picture_title(what, self.map_label, self.planner, self.config.fleet_id, len(self.config.robots))

    def lifelong_report(self, out: dict) -> dict:
        """The lifelong figures of the final line; lorr_output.json and throughput.png in log_dir."""
        steps = int(out.get("steps") or self.last_state_step or 0)
        end = self.finish["stamp"] if self.finish is not None else self.graph_now()
        graph_seconds = self.ledger.since_start(end)
        figures = self.ledger.figures(steps, graph_seconds)
        if self.log_dir:
            lorr = Path(self.log_dir) / "lorr_output.json"
            lorr.write_text(json.dumps(self.ledger.lorr_output(
                self.config.grid, self.config.starts, steps, graph_seconds, map_label=self.map_label,
                planner=self.planner, fleet_id=self.config.fleet_id)))
            figures["lorr_output"] = str(lorr)
            if self.picture:
                from ..eval.lifelong import plot_throughput

                png = Path(self.log_dir) / "throughput.png"
                plot_throughput(self.ledger.finished_per_step(steps), png,
                                self.title(f"{figures['tasks_done']} tasks in {steps} steps, "
                                           f"{graph_seconds / 60:.1f} graph min"),
                                finished_at_s=self.ledger.done_times())
                figures["throughput_picture"] = str(png)
        return figures


def main(args=None) -> int:
    holder = {}

    def make():
        holder["node"] = EpisodeMonitor()
        return holder["node"]

    code = run_until_exit(make, args)
    node = holder.get("node")
    if node is not None:
        print(json.dumps(node.report()), flush=True)
    return code


def run_until_exit(make, args) -> int:
    """run() that also ends on SystemExit raised from a callback (the monitor's way to stop spinning)."""
    import rclpy

    try:
        return run(make, args)
    except SystemExit as exc:
        rclpy.try_shutdown()
        return int(exc.code or 0)


if __name__ == "__main__":
    raise SystemExit(main())
