"""grid_state node: the step clock. mocap poses in, mapf/state (latched) and mapf/events out.

All logic lives in core/step_clock.py; this node converts messages and reads the node clock (use_sim_time).
"""

from __future__ import annotations

import math
import time

from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from std_msgs.msg import String

from ..core.step_clock import StepClock
from .common import (LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS, Throttled, declare, declare_fleet, parse_or_drop,
                     run, to_json_msg)


class GridStateNode(Node):
    def __init__(self):
        super().__init__("grid_state")
        self.config = declare_fleet(self)
        p = dict(
            settle_dist=declare(self, "settle_dist", 0.05, "a robot is on a cell within this distance of its "
                                "centre, metres", low=1e-4, high=10.0),
            settle_speed=declare(self, "settle_speed", 0.03, "and slower than this, m/s", low=1e-4, high=10.0),
            settle_time=declare(self, "settle_time", 0.2, "for this long, seconds", low=0.0, high=60.0),
            collision_dist=declare(self, "collision_dist", 0.2, "robots closer than this (metres) have "
                                   "collided", low=0.0, high=10.0),
            step_timeout_s=declare(self, "step_timeout_s", 20.0, "a robot not settled this long after a joint "
                                   "action ends the episode (robot_timeout), seconds", low=0.1, high=3600.0),
        )
        rate = declare(self, "check_rate_hz", 50.0, "how often the step clock is checked, Hz", low=0.1, high=1000.0)
        # joint_action is reliable but volatile: a dispatcher that has not yet discovered the planner would
        # miss the action of step 0. DDS discovery takes up to a few wall-clock seconds, so wait that long.
        delay = declare(self, "start_delay_s", 3.0, "no state 0 before this many wall-clock seconds after "
                        "start-up (lets the planner and dispatcher discover each other)", low=0.0, high=600.0)
        self.ready_at = time.monotonic() + delay
        episode = declare(self, "episode", "", "episode id; empty: grid_state-<wall-clock seconds>")
        self.clock_core = StepClock(self.config, episode or f"grid_state-{int(time.time())}", **p)
        self.throttled = Throttled(self)
        self.pub_state = self.create_publisher(String, "mapf/state", LATCHED_QOS)
        self.pub_events = self.create_publisher(String, "mapf/events", RELIABLE_QOS)
        for i, robot in enumerate(self.config.robots):
            self.create_subscription(PoseStamped, f"mocap/{robot}/pose",
                                     lambda msg, i=i: self.on_pose(i, msg), SENSOR_QOS)
        self.create_subscription(String, "mapf/joint_action", self.on_joint_action, LATCHED_QOS)
        self.create_timer(1.0 / rate, self.on_timer)
        self.get_logger().info(f"grid_state ready: episode {self.clock_core.episode}, "
                               f"{len(self.config.robots)} robots, t_max {self.config.t_max}")

    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def on_pose(self, index: int, msg: PoseStamped) -> None:
        x, y = msg.pose.position.x, msg.pose.position.y
        if not (math.isfinite(x) and math.isfinite(y)):
            self.throttled.warn(f"dropped mocap/{self.config.robots[index]}/pose: not finite ({x}, {y})")
            return
        self.clock_core.update_pose(index, x, y, self.now())

    def on_joint_action(self, msg: String) -> None:
        payload = parse_or_drop(self.throttled, "joint_action", msg)
        if payload is None:
            return
        states, events, why = self.clock_core.on_joint_action(payload, self.now())
        if why:
            self.throttled.warn(f"dropped mapf/joint_action: {why}")
        self.publish(states, events)

    def on_timer(self) -> None:
        if self.ready_at is not None:
            if time.monotonic() < self.ready_at:
                return
            self.ready_at = None
        self.publish(*self.clock_core.tick(self.now()))

    def publish(self, states: list, events: list) -> None:
        for e in events:
            if e["event"] in ("collision", "robot_timeout", "info"):
                self.get_logger().info(f"{e['event']}: {e.get('detail', '')}")
            elif e["event"] == "episode_finish":
                self.get_logger().info(f"episode_finish: {e['metrics']}")
        # episode_start goes out before state 0, step/finish after the state they report.
        for e in events:
            if e["event"] == "episode_start":
                self.pub_events.publish(to_json_msg(e))
        for s in states:
            self.pub_state.publish(to_json_msg(s))
        for e in events:
            if e["event"] != "episode_start":
                self.pub_events.publish(to_json_msg(e))


def main(args=None) -> int:
    return run(GridStateNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
