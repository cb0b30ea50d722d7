"""What node tests feed a graph in place of its own nodes: the mapf/state message (grid_state's) and the pose
stream (mocap's or the simulator's). One builder and one feeder for every test, not a copy in each file.

- ``state_payload(params, step, positions)``: a mapf/state payload of the fleet in the params file ``params``
  (its robots and goals; ``positions`` defaults to its starts, ``t_max`` to the fleet's), checked against the
  message schema; a dict, to change or publish as it is.
- ``state_message(...)``: the same payload as a std_msgs/String, ready to publish on mapf/state.
- ``PoseFeeder(probe, robots)``: publishes every robot's PoseStamped at ``rate_hz`` from a timer of the
  probe's node, so it runs whenever the probe spins (``probe.spin_until``) and never sleeps. ``set`` the
  robots' points (metres, map frame); optional stamps ``stamp_age`` seconds in the past (by the probe's
  clock), a ``drift`` added after every sample (a robot moving at constant speed), ``paused`` to go quiet
  (a dead mocap); ``sent`` keeps every message published.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional, Sequence


def state_payload(params: str | Path, step: int = 0, positions: Optional[Sequence] = None, *,
                  episode: str = "ep-1", done: bool = False, t_max: Optional[int] = None,
                  stamp: float = 0.0) -> dict:
    """A valid mapf/state payload of the fleet of ``params`` at ``step`` (see the module docstring)."""
    from llm_nar_ros.core.messages import validate
    from llm_nar_ros.core.params_file import read_params

    _, cfg = read_params(params)
    cells = cfg.instance.starts if positions is None else positions
    payload = {"episode": episode, "step": step, "stamp": stamp, "robots": list(cfg.robots),
               "positions": [list(p) for p in cells], "goals": [list(g) for g in cfg.instance.goals],
               "t_max": cfg.t_max if t_max is None else t_max, "done": done}
    return validate("state", payload)


def state_message(params: str | Path, step: int = 0, positions: Optional[Sequence] = None, **kw):
    """``state_payload(...)`` as a std_msgs/String for mapf/state."""
    from std_msgs.msg import String

    return String(data=json.dumps(state_payload(params, step, positions, **kw)))


class PoseFeeder:
    """Every robot's PoseStamped on ``topic`` (``{robot}`` filled in) at ``rate_hz`` while the probe spins.

    A robot whose point is None sends nothing. ``stamp_age``: None leaves the header stamp zero (nodes then
    judge a pose by its arrival); a number stamps each sample that many seconds before the probe's clock.
    ``drift``: (dx, dy) added to every point after each sample."""

    def __init__(self, probe, robots: Sequence[str] = ("limo1", "limo2"), *, topic: str = "mocap/{robot}/pose",
                 rate_hz: float = 50.0, frame: str = "map", stamp_age: Optional[float] = None,
                 drift: tuple[float, float] = (0.0, 0.0)):
        from geometry_msgs.msg import PoseStamped

        from llm_nar_ros.nodes.common import SENSOR_QOS

        self.probe, self.frame, self.stamp_age, self.drift = probe, frame, stamp_age, drift
        self._msg_type = PoseStamped
        self.pubs = [probe.node.create_publisher(PoseStamped, topic.format(robot=r), SENSOR_QOS) for r in robots]
        self.points: list[Optional[tuple[float, float]]] = [None] * len(robots)
        self.paused = False
        self.sent: list = []
        self.timer = probe.node.create_timer(1.0 / rate_hz, self.tick)

    def set(self, *points) -> None:
        """One (x, y) per robot, or None for a robot that sends nothing."""
        self.points = [None if p is None else (float(p[0]), float(p[1])) for p in points]

    def tick(self) -> None:
        if self.paused:
            return
        stamp = None
        if self.stamp_age is not None:
            now = self.probe.node.get_clock().now().nanoseconds - round(self.stamp_age * 1e9)
            stamp = (now // 10**9, now % 10**9)
        for pub, point in zip(self.pubs, self.points):
            if point is None:
                continue
            msg = self._msg_type()
            msg.header.frame_id = self.frame
            if stamp is not None:
                msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
            msg.pose.position.x, msg.pose.position.y = point
            msg.pose.orientation.w = 1.0
            pub.publish(msg)
            self.sent.append(msg)
        dx, dy = self.drift
        if dx or dy:
            self.points = [None if p is None else (p[0] + dx, p[1] + dy) for p in self.points]

    def wait_matched(self, timeout: float = 60.0) -> None:
        """Until every robot's pose publisher has a subscriber (the node under test found them)."""
        for pub in self.pubs:
            self.probe.wait_for_subscriber(pub, timeout)
