"""dispatcher node: mapf/joint_action of the current step -> <robot>/cmd_vel to the next cell centres.

It re-checks every joint action with the environment's rules (core/env.py) against the latest mapf/state,
keeps offending robots in place, and drives with core/cell_drive.py. Zero twists without a plan, with mocap
older than stale_timeout_s, and once a robot has arrived.
"""

from __future__ import annotations

import math

from geometry_msgs.msg import PoseStamped, Twist
from rclpy.node import Node
from std_msgs.msg import String

from ..core.cell_drive import CellDrive, yaw_from_quaternion
from ..core.env import resolve_joint_action
from .common import (LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS, Throttled, declare, declare_fleet, parse_or_drop,
                     run, to_json_msg)


class DispatcherNode(Node):
    def __init__(self):
        super().__init__("dispatcher")
        self.config = declare_fleet(self)
        drive = dict(
            max_speed=declare(self, "max_speed", 0.3, "speed limit of the commanded velocity, m/s",
                              low=0.001, high=5.0),
            max_accel=declare(self, "max_accel", 0.8, "limit on the change of the commanded velocity, m/s^2",
                              low=0.0, high=20.0),
            arrival_tol=declare(self, "arrival_tol", 0.02, "closer than this to the cell centre: zero command, "
                                "metres", low=0.0, high=1.0),
            k_p=declare(self, "k_p", 2.0, "proportional gain on the position error, 1/s", low=0.0, high=50.0),
        )
        rate = declare(self, "control_rate_hz", 50.0, "control loop rate, Hz", low=1.0, high=1000.0)
        self.stale_timeout = declare(self, "stale_timeout_s", 1.0, "mocap older than this: zero twist, seconds",
                                     low=0.01, high=60.0)
        n = len(self.config.robots)
        self.drives = [CellDrive(**drive) for _ in range(n)]
        self.poses: list = [None] * n           # (x, y, yaw, receipt time)
        self.stale = [False] * n
        self.state = None                       # latest valid mapf/state
        self.plan = None                        # (episode, step, target centres)
        self.pending_action = None              # a joint action that arrived before its state
        self.dt = 1.0 / rate
        self.throttled = Throttled(self)
        self.pub_cmd = [self.create_publisher(Twist, f"{r}/cmd_vel", RELIABLE_QOS) for r in self.config.robots]
        self.pub_events = self.create_publisher(String, "mapf/events", RELIABLE_QOS)
        for i, robot in enumerate(self.config.robots):
            self.create_subscription(PoseStamped, f"mocap/{robot}/pose",
                                     lambda msg, i=i: self.on_pose(i, msg), SENSOR_QOS)
        self.create_subscription(String, "mapf/state", self.on_state, LATCHED_QOS)
        self.create_subscription(String, "mapf/joint_action", self.on_joint_action, LATCHED_QOS)
        self.create_timer(self.dt, self.on_timer)
        self.get_logger().info(f"dispatcher ready: {n} robots, {drive}")

    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def event(self, name: str, episode: str, step: int, detail: str) -> None:
        self.pub_events.publish(to_json_msg({"event": name, "episode": episode, "step": step, "stamp": self.now(),
                                             "source": "dispatcher", "detail": detail}))

    def on_pose(self, index: int, msg: PoseStamped) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        if not all(math.isfinite(v) for v in (p.x, p.y, q.z, q.w)) or (q.z == 0.0 and q.w == 0.0):
            self.throttled.warn(f"dropped mocap/{self.config.robots[index]}/pose: not a finite planar pose")
            return
        self.poses[index] = (p.x, p.y, yaw_from_quaternion(q.z, q.w), self.now())

    def on_state(self, msg: String) -> None:
        state = parse_or_drop(self.throttled, "state", msg)
        if state is None:
            return
        if state["robots"] != list(self.config.robots) or len(state["positions"]) != len(self.config.robots):
            self.throttled.warn(f"dropped mapf/state: robots {state['robots']} are not {list(self.config.robots)}")
            return
        self.state = state
        # A new state ends the step being driven: hold still until its joint action arrives.
        if self.plan is not None and (self.plan[0], self.plan[1]) != (state["episode"], state["step"]):
            self.plan = None
        # State and joint action come from different publishers, so on a loaded machine the planner's
        # answer to this state can arrive before the state itself: it was held, apply it now.
        pending, self.pending_action = self.pending_action, None
        if pending is not None and (pending["episode"], pending["step"]) == (state["episode"], state["step"]):
            self._apply(pending)
        elif pending is not None and pending["episode"] == state["episode"] and pending["step"] > state["step"]:
            self.pending_action = pending  # still ahead of us

    def on_joint_action(self, msg: String) -> None:
        action = parse_or_drop(self.throttled, "joint_action", msg)
        if action is None:
            return
        st = self.state
        if st is None or (action["episode"] == st["episode"] and action["step"] > st["step"]):
            self.pending_action = action  # its state is still on the way (see on_state)
            return
        if (action["episode"], action["step"]) != (st["episode"], st["step"]):
            self.throttled.warn(f"dropped mapf/joint_action of episode {action['episode']!r} step "
                                f"{action['step']}: the state is episode {st['episode']!r} step {st['step']}")
            return
        self._apply(action)

    def _apply(self, action: dict) -> None:
        """Drive the joint action of the current state (episode and step already matched)."""
        st = self.state
        if st["done"]:
            self.throttled.warn(f"dropped mapf/joint_action of step {action['step']}: the episode is done")
            return
        positions = [tuple(c) for c in st["positions"]]
        acts = action["actions"]
        if len(acts) != len(positions):
            self.throttled.warn(f"dropped mapf/joint_action: {len(acts)} actions for {len(positions)} robots")
            return
        nxt, _, invalid, reverted = resolve_joint_action(self.config.grid, positions, acts)
        if invalid or reverted:
            names = self.config.robots
            detail = "re-check of the joint action: " + "; ".join(
                part for part in (f"invalid moves of {', '.join(names[i] for i in invalid)}" if invalid else "",
                                  f"conflicts revert {', '.join(names[i] for i in reverted)}" if reverted else "")
                if part) + " (they stay)"
            self.get_logger().warning(detail)
            self.event("info", st["episode"], st["step"], detail)
        self.plan = (st["episode"], st["step"], [self.config.grid.cell_centre(c) for c in nxt])
        for d in self.drives:
            d.reset()

    def on_timer(self) -> None:
        now = self.now()
        for i, pub in enumerate(self.pub_cmd):
            pose = self.poses[i]
            stale = pose is None or now - pose[3] > self.stale_timeout
            if stale and not self.stale[i] and pose is not None and self.plan is not None:
                self.event("stale", self.plan[0], self.plan[1],
                           f"mocap of {self.config.robots[i]} is older than {self.stale_timeout} s: stopped")
            self.stale[i] = stale
            twist = Twist()
            if stale or self.plan is None:
                self.drives[i].reset()
            else:
                tx, ty = self.plan[2][i]
                vx, vy, wz = self.drives[i].command(pose[0], pose[1], pose[2], tx, ty, self.dt)
                twist.linear.x, twist.linear.y, twist.angular.z = vx, vy, wz
            pub.publish(twist)


def main(args=None) -> int:
    return run(DispatcherNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
