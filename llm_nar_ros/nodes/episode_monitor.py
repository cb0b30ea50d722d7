"""episode_monitor node: waits for an episode's finish event, prints its metrics, draws the mocap tracks.

Used by scripts/bringup.sh. Its last line of output is one JSON object with at least finished, ok, reason,
success_rate, average_step, csr, steps and executed_collisions, the counts of the incidents raised
(``events``), how far any robot got outside the map (``max_outside_map_m``) and where the picture and logs
went. A finish is accepted only from this fleet (the fleet id), for the episode whose start it heard, and
only when its step is the last state's: a forged finish of another episode is ignored and logged.

Exit status: 0 the episode finished by its rules (all at goal or T_max) with no executed collision and no
failure; 1 it ended in a failure (collision, robot_timeout, geofence, node_lost, ...) or passed ``timeout_s``
after it started; 3 no episode started within ``timeout_s`` (wall clock).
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
from .common import LATCHED_QOS, RELIABLE_QOS, Throttled, declare, declare_fleet, parse_or_drop, run
from .pose_topics import subscribe_poses

INCIDENTS = ("collision", "robot_timeout", "stale", "refused", "geofence", "node_lost", "node_back", "stall",
             "episode_paused", "episode_resumed", "replan", "llm_fallback", "fusion_degraded", "dropped_message",
             "robot_displaced", "forged_state")


class EpisodeMonitor(Node):
    def __init__(self):
        super().__init__("episode_monitor")
        self.config = declare_fleet(self)
        self.timeout_s = declare(self, "timeout_s", 300.0, "give up after this many wall-clock seconds",
                                 low=1.0, high=86400.0, live=True)
        self.picture = declare(self, "picture", "", "PNG file for the robots' mocap tracks ('' for none)")
        self.log_dir = declare(self, "log_dir", "", "directory for events.jsonl and tracks.json, the "
                               "episode's record ('' for none)")
        self.tracks: dict[str, list[tuple[float, float, float]]] = {r: [] for r in self.config.robots}
        self.finish = None
        self.episode = None          # the episode whose start this monitor heard
        self.last_state_step = None
        # Only states that could follow the ones before count (a forged one of a later step must not make the
        # true finish look forged). By cells: the true state of a step whose plausible forgery came first is
        # taken too, or the next step would be measured from the forged cells and dropped.
        self.gate = StepGate(self.config.robots, self.config.grid, by_cells=True)
        self.counts: Counter = Counter()
        self.ignored = 0
        self.started = time.monotonic()
        self.throttled = Throttled(self)
        self.events_file = None
        if self.log_dir:
            Path(self.log_dir).mkdir(parents=True, exist_ok=True)
            self.events_file = open(Path(self.log_dir) / "events.jsonl", "a")
        self.create_subscription(String, "mapf/events", self.on_event, RELIABLE_QOS)
        self.create_subscription(String, "mapf/state", self.on_state, LATCHED_QOS)
        subscribe_poses(self, self.config, "mocap", self.on_pose)
        # A wall-clock timer: under use_sim_time a ROS timer would stop with a dead simulator.
        self.create_timer(0.1, self.check_timeout, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_pose(self, index: int, pose: Pose, stamp: Time) -> None:
        t = stamp.sec + 1e-9 * stamp.nanosec
        self.tracks[self.config.robots[index]].append((t, pose.position.x, pose.position.y))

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
            raise SystemExit(0 if event["metrics"].get("ok", False) else 1)
        if self.episode is not None and event["episode"] not in (self.episode, ""):
            return
        if name in INCIDENTS:
            self.counts[name] += 1
        if name != "step":
            self.get_logger().info(f"event {name} (episode {event['episode']}, step {event['step']})"
                                   + (f": {event['detail']}" if event.get("detail") else ""))

    def check_timeout(self) -> None:
        if time.monotonic() - self.started > self.timeout_s:
            self.get_logger().warning(f"no finished episode within timeout_s {self.timeout_s} s"
                                      + ("" if self.episode else " (no episode started)"))
            raise SystemExit(1 if self.episode is not None else 3)

    def report(self) -> dict:
        out = {"finished": self.finish is not None, "fleet": self.config.fleet_id}
        if self.finish is not None:
            out.update(self.finish["metrics"])
            out.setdefault("ok", False)
            out["episode"] = self.finish["episode"]
        else:
            # No finish came: the collisions grid_state raised are all the graph knows of (the metrics always
            # carry the figure).
            out.update({"ok": False, "reason": "monitor_timeout" if self.episode else "no_episode",
                        "episode": self.episode, "executed_collisions": self.counts.get("collision", 0)})
        out["events"] = dict(sorted(self.counts.items()))
        out["replans"] = self.counts.get("replan", 0)
        out["ignored_finishes"] = self.ignored
        out["max_outside_map_m"] = round(max((self.config.outside_map(x, y) for tr in self.tracks.values()
                                              for _, x, y in tr), default=0.0), 4)
        if self.log_dir:
            (Path(self.log_dir) / "tracks.json").write_text(json.dumps(self.tracks))
            out["log_dir"] = self.log_dir
        if self.picture and any(self.tracks.values()):
            from ..eval.plots import plot_tracks

            plot_tracks(self.config, {r: [(x, y) for _, x, y in tr] for r, tr in self.tracks.items()},
                        self.picture,
                        title=f"mocap tracks, {len(self.config.robots)} robots ({Path(self.config.source).name})")
            out["picture"] = self.picture
        return out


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
