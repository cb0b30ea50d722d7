"""cmd_vel's QoS (llm_nar_ros/qos.COMMAND_QOS, reliable, depth 1) on the real dispatcher: a robot that falls
behind acts on the newest command, never on a queue of old ones (README, "Data age slows, then stops").

The slow robot is a subscriber in this process with the simulator's QoS (kinematic_sim subscribes cmd_vel
with COMMAND_QOS) whose callback blocks while the dispatcher sends more commands: once it is let go, the
first command it gets must be one of the newest. With a deeper queue it would get the one after the command
it blocked on, then all the rest in turn. The commands are told apart by their values: with a low
``max_accel`` the dispatcher ramps limo1's speed up by 0.0004 m/s per control period for a minute, so every
command is new (a second subscription of the probe, reliable and kept up with, logs them all in order).
"""

from __future__ import annotations

import threading

import pytest
from geometry_msgs.msg import Twist

from llm_nar_ros.qos import COMMAND_QOS
from test_dispatcher import World, write_params

QUEUED = 25          # commands sent while the slow robot's callback is blocked


class SlowRobot:
    """A cmd_vel subscriber (COMMAND_QOS) spun by its own executor thread; ``block_next()`` makes its next
    callback wait until ``release()``, as a starved robot base or simulator falls behind."""

    def __init__(self, probe, topic: str):
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.node = Node("slow_robot")
        self.received: list[float] = []          # linear.x of every command it got, in order
        self.blocked_on: float | None = None      # the command its callback is blocked on
        self._arm, self._blocked, self._release = threading.Event(), threading.Event(), threading.Event()
        self.node.create_subscription(Twist, topic, self._on_cmd, COMMAND_QOS)
        self.executor = SingleThreadedExecutor(context=self.node.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, name="slow_robot", daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def _on_cmd(self, msg: Twist) -> None:
        self.received.append(msg.linear.x)
        if self._arm.is_set():
            self._arm.clear()
            self.blocked_on = msg.linear.x
            self._blocked.set()
            self._release.wait()

    def block_next(self) -> None:
        self._arm.set()

    @property
    def blocked(self) -> bool:
        return self._blocked.is_set()

    def release(self) -> None:
        self._release.set()

    def close(self) -> None:
        self._release.set()
        self._stop.set()
        self.thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()


@pytest.fixture
def slow_robot(probe):
    robot = SlowRobot(probe, "limo1/cmd_vel")
    yield robot
    robot.close()


def test_a_robot_that_falls_behind_gets_the_newest_command_not_a_queue(probe, launch, tmp_path, slow_robot):
    # max_accel 0.02 m/s^2: 0.0004 m/s more per period at 50 Hz up to 1 m/s (k_p 2 x 0.5 m), a ramp of a minute;
    # stale_timeout_s 30: however late this busy process feeds the poses, the speed is not scaled down.
    params = write_params(tmp_path / "p.yaml", [0, 0, 4, 3], max_speed="1.0", stale_timeout="30.0")
    launch("dispatcher", "-p", "max_accel:=0.02", params=params)
    w = World(probe, [(0, 0), (4, 3)])
    sent = w.twists["limo1"]                  # every command of limo1, in order (the probe keeps up with them)
    w.start([4, 0])
    w.spin_until(lambda: sent and sent[-1].linear.x > 0.0 and slow_robot.received, what="limo1 being driven")

    slow_robot.block_next()
    w.spin_until(lambda: slow_robot.blocked, what="the slow robot's callback to block")
    mark = len(sent)
    w.spin_until(lambda: len(sent) >= mark + QUEUED, what=f"{QUEUED} more commands while it is blocked")
    newest = len(sent)
    slow_robot.release()
    got = len(slow_robot.received)
    w.spin_until(lambda: len(slow_robot.received) > got, what="the slow robot's next command")
    first = slow_robot.received[got]
    w.spin_until(lambda: any(t.linear.x == first for t in sent), what="its command among those sent")

    values = [t.linear.x for t in sent]
    blocked_at, first_at = values.index(slow_robot.blocked_on), values.index(first)
    ramp = values[blocked_at:newest]
    assert all(a < b for a, b in zip(ramp, ramp[1:])), f"the ramp restarted (a hold?): commands must differ: {ramp}"
    # One of the newest (the probe may have seen one more a moment before the slow robot's reader had it),
    # never the command after the one it blocked on.
    assert first_at >= newest - 2, (f"after falling behind it got command {first_at}, the one after the blocked "
                                    f"one is {blocked_at + 1}, the newest {newest - 1}: it worked through a queue")
