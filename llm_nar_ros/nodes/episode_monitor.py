"""episode_monitor node: waits for an episode's finish event, prints its metrics, draws the mocap tracks.

Used by scripts/bringup.sh. Its last line of output is one JSON object with at least success_rate,
average_step, csr, steps and executed_collisions (plus where the picture went). Exits 0 when the episode
finished, 3 when ``timeout_s`` (wall clock) passed first.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import String

from .common import RELIABLE_QOS, SENSOR_QOS, Throttled, declare, declare_fleet, parse_or_drop, run


class EpisodeMonitor(Node):
    def __init__(self):
        super().__init__("episode_monitor")
        self.config = declare_fleet(self)
        self.timeout_s = declare(self, "timeout_s", 300.0, "give up after this many wall-clock seconds",
                                 low=1.0, high=86400.0)
        self.picture = declare(self, "picture", "", "PNG file for the robots' mocap tracks ('' for none)")
        self.tracks: dict[str, list[tuple[float, float]]] = {r: [] for r in self.config.robots}
        self.finish = None
        self.replans = 0
        self.started = time.monotonic()
        self.throttled = Throttled(self)
        self.create_subscription(String, "mapf/events", self.on_event, RELIABLE_QOS)
        for robot in self.config.robots:
            self.create_subscription(PoseStamped, f"mocap/{robot}/pose",
                                     lambda msg, r=robot: self.tracks[r].append((msg.pose.position.x,
                                                                                 msg.pose.position.y)),
                                     SENSOR_QOS)
        # A wall-clock timer: under use_sim_time a ROS timer would stop with a dead simulator.
        self.create_timer(0.1, self.check_timeout, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_event(self, msg: String) -> None:
        event = parse_or_drop(self.throttled, "events", msg)
        if event is None:
            return
        if event["event"] == "replan":
            self.replans += 1
        if event["event"] != "step":
            self.get_logger().info(f"event {event['event']} (episode {event['episode']}, step {event['step']})"
                                   + (f": {event['detail']}" if event.get("detail") else ""))
        if event["event"] == "episode_finish":
            self.finish = event
            raise SystemExit(0)

    def check_timeout(self) -> None:
        if time.monotonic() - self.started > self.timeout_s:
            raise SystemExit(3)

    def report(self) -> dict:
        out = {"finished": self.finish is not None}
        if self.finish is not None:
            out.update(self.finish["metrics"])
            out["episode"] = self.finish["episode"]
        out["replans"] = self.replans
        if self.picture and any(self.tracks.values()):
            from ..eval.plots import plot_tracks

            plot_tracks(self.config, self.tracks, self.picture,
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
