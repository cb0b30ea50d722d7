"""grid_state node: the step clock. mocap poses in, mapf/state (latched) and mapf/events out.

All step logic lives in core/step_clock.py; this node converts messages, reads the node clock (use_sim_time),
watches the graph's heartbeats (core/liveness.py) and keeps the episode's journal.

- Poses are judged by their header stamps in the graph's clock (a pose older than ``max_pose_age_s`` is stale).
- A node of ``watch_nodes`` silent for ``node_lease_s`` wall seconds, or whose process has exited (nodes on
  this machine, checked by pid: core.liveness), pauses the episode (``node_lost``); its return resumes it
  (``node_back``); past ``lost_grace_s`` the episode fails with reason ``node_lost``. Wall time on purpose: a
  dead simulator stops the graph's clock.
- ``journal``: a JSON file rewritten (atomically) at every change of the episode; a restarted grid_state with
  the same file goes on with the episode where it was, and a killed one leaves its steps and metrics there.
- It listens on its own ``mapf/state`` topic: a state of this fleet that it did not send (forged, or replayed
  from another run) raises ``forged_state``, naming the topic's other publishers as DDS tells them, and the true
  state goes out again at once. The receivers' StepGate (core/step_gate.py) drops what fails its checks.
- Lifelong mode (the fleet's ``mode: lifelong``): each state carries the goals and tasks of task_manager's newest
  ``mapf/goals``; ``mapf/fleet`` commands take a robot out and let it back; the run ends after ``steps`` steps,
  ``duration_s`` graph seconds, or on SIGINT (the final metrics go out before the node exits; SIGTERM only
  exits, and the journal goes on with the run).
"""

from __future__ import annotations

import json
import math
import time
from collections import deque
from pathlib import Path

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import String

import signal

from ..core.step_clock import DONE, WAITING_START, StepClock
from ..core.tpg_clock import PROGRESS_TOPIC, WINDOW_TOPIC, TpgClock

from .common import (LATCHED_QOS, EVENTS_QOS, RELIABLE_QOS, HeartbeatWatch, Throttled, declare, declare_fleet,
                     parse_or_drop, run, stop_signal, to_json_msg, spin_events, wait_acked, write_journal)
from .pose_topics import subscribe_poses

WATCH_HZ = 10.0  # wall-clock rate of the liveness check
SENT_KEPT = 32   # states sent that are still taken for ours when they come back (a late echo of an older one)


class GridStateNode(Node):
    def __init__(self):
        super().__init__("grid_state")
        self.config = declare_fleet(self)
        # The step clock's tolerances and timeouts change at run time (`ros2 param set /grid_state
        # action_timeout_s 5.0`); the check rate, start delay, watched nodes, journal and episode are fixed.
        knob = self._knob
        p = dict(
            settle_dist=declare(self, "settle_dist", 0.05, "a robot is on a cell within this distance of its "
                                "centre, metres", low=1e-4, high=10.0, live=knob("settle_dist")),
            settle_speed=declare(self, "settle_speed", 0.03, "and slower than this, m/s", low=1e-4, high=10.0,
                                 live=knob("settle_speed")),
            settle_time=declare(self, "settle_time", 0.2, "for this long, seconds", low=0.0, high=60.0,
                                live=knob("settle_time")),
            collision_dist=declare(self, "collision_dist", 0.2, "robots closer than this (metres) have "
                                   "collided", low=0.0, high=10.0, live=knob("collision_dist")),
            step_timeout_s=declare(self, "step_timeout_s", 20.0, "a robot not settled this long after a joint "
                                   "action ends the episode (robot_timeout), seconds", low=0.1, high=3600.0,
                                   live=knob("step_timeout_s")),
            max_pose_age_s=declare(self, "max_pose_age_s", 0.5, "a pose older than this by its stamp (graph "
                                   "clock) is stale: no robot is taken as settled on it, seconds",
                                   low=0.01, high=60.0, live=knob("max_pose_age_s")),
            action_timeout_s=declare(self, "action_timeout_s", 60.0, "no joint action this long after a state "
                                     "ends the episode (action_timeout), seconds", low=0.1, high=3600.0,
                                     live=knob("action_timeout_s")),
            start_timeout_s=declare(self, "start_timeout_s", 10.0, "robots missing or not settled on their "
                                    "start cells this long after start-up: a stall event, seconds",
                                    low=0.1, high=3600.0, live=knob("start_timeout_s")),
            stop_on_collision=declare(self, "stop_on_collision", True, "an executed collision ends the "
                                      "episode (reason collision)", live=knob("stop_on_collision")),
        )
        rate = declare(self, "check_rate_hz", 50.0, "how often the step clock is checked, Hz", low=0.1, high=1000.0)
        # joint_action is reliable but volatile: a dispatcher that has not yet discovered the planner would
        # miss the action of step 0. DDS discovery takes up to a few wall-clock seconds, so wait that long.
        delay = declare(self, "start_delay_s", 3.0, "no state 0 before this many wall-clock seconds after "
                        "start-up (lets the planner and dispatcher discover each other)", low=0.0, high=600.0)
        lease = declare(self, "node_lease_s", 1.0, "a watched node silent this long (wall clock) is lost: the "
                        "episode pauses, seconds", low=0.05, high=600.0,
                        live=lambda v: setattr(self.watch.watch, "lease_s", v))
        self.lost_grace_s = declare(self, "lost_grace_s", 15.0, "a node lost this long (wall clock) ends the "
                                    "episode (node_lost), seconds", low=0.0, high=3600.0, live=True)
        watch = declare(self, "watch_nodes", [""], "nodes that must be alive (fully qualified names, e.g. "
                        "/dispatcher); scripts/bringup.sh names every node it starts")
        self.journal = declare(self, "journal", "", "JSON file of the episode's progress; a restarted "
                               "grid_state goes on from it ('' for none)")
        self.ready_at = time.monotonic() + delay
        episode = declare(self, "episode", "", "episode id; empty: grid_state-<wall-clock seconds>")
        # Declared in both modes (one parameter list per node, README); read in lifelong mode only.
        life = dict(
            max_steps=declare(self, "steps", 0, "lifelong: the run ends after this many steps (0: no limit)",
                              low=0, high=10**9),
            duration_s=declare(self, "duration_s", 0.0, "lifelong: the run ends this many graph seconds after "
                               "state 0 (0: no limit)", low=0.0, high=1e9),
            offline_after_s=declare(self, "offline_after_s", 2.0, "lifelong: a robot whose mocap pose is this "
                                    "old (graph clock) goes offline, seconds", low=0.05, high=3600.0,
                                    live=knob("offline_after_s")),
            idle_step_s=declare(self, "idle_step_s", 1.0, "lifelong: a step where nothing moves lasts this long "
                                "unless task_manager's goals change first, seconds", low=0.0, high=3600.0,
                                live=knob("idle_step_s")),
        )
        life = {**life, "lifelong": True} if self.config.lifelong else {}
        # Declared in both executions as well; read with execution: tpg only.
        tpg = dict(
            window=declare(self, "window", 16, "execution tpg: the plan steps of every window asked for",
                           low=1, high=10000, live=knob("window")),
            remake_share=declare(self, "remake_share", 0.5, "execution tpg: the next window is asked for once "
                                 "this share of the window's moves is done", low=0.01, high=1.0,
                                 live=knob("remake_share")),
            pin_after_s=declare(self, "pin_after_s", 0.0, "execution tpg, one episode: a robot this long on one move "
                                "that others wait for is routed round in the next windows, graph seconds (0: never)",
                                low=0.0,
                                high=3600.0, live=knob("pin_after_s")),
            step_time_s=declare(self, "step_time_s", 4.0, "execution tpg, one episode: graph seconds one step of "
                                "t_max stands for (the episode ends t_max * step_time_s after state 0)", low=0.01,
                                high=3600.0, live=knob("step_time_s")),
            footprint_m=declare(self, "footprint_m", 0.2, "execution tpg: a robot's cell is free for the next robot "
                                "once its centre is half a cell plus this far from the cell's centre, metres (the "
                                "robot's radius; 0: once its centre has left the cell)", low=0.0, high=10.0,
                                live=knob("footprint_m")),
        )
        self.tpg = self.config.execution == "tpg"
        clock = TpgClock if self.tpg else StepClock
        self.clock_core = clock(self.config, episode or f"grid_state-{int(time.time())}",
                                fleet_id=self.config.fleet_id, **p, **life, **(tpg if self.tpg else {}))
        self.throttled = Throttled(self)
        self.pub_state = self.create_publisher(String, "mapf/state", LATCHED_QOS)
        self.pub_events = self.create_publisher(String, "mapf/events", EVENTS_QOS)
        self.sent: deque = deque(maxlen=SENT_KEPT)   # the texts of the states this node published
        self.forged = 0
        self.create_subscription(String, "mapf/state", self.on_state_topic, LATCHED_QOS)
        subscribe_poses(self, self.config, "mocap", self.on_pose)
        if self.tpg:
            self.pub_progress = self.create_publisher(String, PROGRESS_TOPIC, LATCHED_QOS)
            self.create_subscription(String, WINDOW_TOPIC, self.on_window, LATCHED_QOS)
        else:
            self.create_subscription(String, "mapf/joint_action", self.on_joint_action, LATCHED_QOS)
        if self.config.lifelong:
            self.create_subscription(String, "mapf/goals", self.on_goals, LATCHED_QOS)
            self.create_subscription(String, "mapf/fleet", self.on_fleet_command, RELIABLE_QOS)
        self.watch = HeartbeatWatch(self, [n for n in watch if n], lease)
        self.missing_reported = False
        self.create_timer(1.0 / rate, self.on_timer)
        # Steady clock: the liveness check must run when the graph's clock has stopped.
        self.create_timer(1.0 / WATCH_HZ, self.on_watch, clock=Clock(clock_type=ClockType.STEADY_TIME))
        # The journal is read at the first tick of the graph's clock, after start_delay_s: under sim time the
        # clock is 0 until /clock arrives, and the deadlines of a resumed step count from a valid time.
        self.resume_pending = bool(self.journal)
        self.early_action = None
        self.get_logger().info(f"grid_state ready: episode {self.clock_core.episode}, fleet {self.config.fleet_id}, "
                               f"{len(self.config.robots)} robots, t_max {self.config.t_max}")

    def _knob(self, name: str):
        """The apply hook of a live step-clock parameter. A deadline already set (a step's robot timeout) keeps
        its old value; waits measured at every check (action, start, pose age) use the new one at once."""
        return lambda value: setattr(self.clock_core, name, value)

    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # -- journal ------------------------------------------------------------------------------------
    def _resume_from_journal(self) -> bool:
        if not self.journal or not Path(self.journal).is_file():
            return False
        try:
            snap = json.loads(Path(self.journal).read_text())
        except (OSError, ValueError) as exc:
            self.get_logger().warning(f"journal {self.journal} unreadable ({exc}): a new episode starts")
            return False
        if snap.get("fleet") != self.config.fleet_id or snap.get("phase") == DONE or not snap.get("positions"):
            return False
        try:
            self.clock_core.restore(snap, self.now())
        except (KeyError, TypeError, ValueError) as exc:
            self.get_logger().warning(f"journal {self.journal} does not fit ({exc}): a new episode starts")
            return False
        now = self.now()
        state = self.clock_core.state(now)
        self.publish([state], [self.clock_core.event("info", now, f"grid_state restarted: episode "
                                                     f"{self.clock_core.episode} goes on at step {state['step']} "
                                                     f"from its journal")])
        return True

    def _write_journal(self) -> None:
        if not self.journal:
            return
        write_journal(self.journal, json.dumps(self.clock_core.snapshot()))

    # -- input --------------------------------------------------------------------------------------
    def on_pose(self, index: int, pose: Pose, stamp_msg: Time) -> None:
        x, y = pose.position.x, pose.position.y
        stamp = stamp_msg.sec + 1e-9 * stamp_msg.nanosec
        if not (math.isfinite(x) and math.isfinite(y)):
            self.throttled.warn(f"dropped a mocap pose of {self.config.robots[index]}: not finite ({x}, {y})")
            return
        # A bridge that does not stamp (0) is taken at arrival; anything else is judged by its capture time.
        self.clock_core.update_pose(index, x, y, stamp if stamp > 0 else self.now())

    def on_goals(self, msg: String) -> None:
        goals = parse_or_drop(self.throttled, "goals", msg)
        if goals is None:
            return
        if list(goals["robots"]) != list(self.config.robots) or len(goals["goals"]) != len(goals["robots"]) \
                or len(goals["tasks"]) != len(goals["robots"]):
            self.throttled.warn("dropped mapf/goals: its robots are not this fleet's, in this order")
            return
        self.clock_core.set_goals(goals["goals"], goals["tasks"])

    def on_fleet_command(self, msg: String) -> None:
        command = parse_or_drop(self.throttled, "fleet_command", msg, absent_is_ours=True)
        if command is None:
            return
        now = self.now()
        if command["robot"] not in self.config.robots:
            detail = (f"mapf/fleet: field 'robot': {command['robot']!r} is not a robot of this fleet "
                      f"({', '.join(self.config.robots)}): nothing changes")
            self.get_logger().warning(detail)
            self.pub_events.publish(to_json_msg(self.clock_core.event("refused", now, detail)))
            return
        events = self.clock_core.command(self.config.robots.index(command["robot"]), command["command"], now)
        self.publish([], events)
        self._write_journal()

    def on_shutdown(self) -> None:
        """SIGINT ends a lifelong run: its final metrics and a done state go out (SIGTERM only exits)."""
        if not (self.config.lifelong and stop_signal() == signal.SIGINT and not self.clock_core.done):
            return
        events = self.clock_core.stop(self.now())
        self.publish([], events)
        wait_acked([self.pub_events, self.pub_state], timeout_s=2.0)

    def on_joint_action(self, msg: String) -> None:
        payload = parse_or_drop(self.throttled, "joint_action", msg)
        if payload is None:
            return
        if self.resume_pending:
            self.early_action = payload  # latched, it came before the journal was read: offered after it
            return
        self._offer_action(payload)

    def _offer_action(self, payload: dict) -> None:
        phase = self.clock_core.phase
        states, events, why = self.clock_core.on_joint_action(payload, self.now())
        if why:
            self.throttled.warn(f"dropped mapf/joint_action: {why}")
        self.publish(states, events)
        if self.clock_core.phase != phase:
            self._write_journal()  # the step's action is part of the episode: a restart must know it

    def on_state_topic(self, msg: String) -> None:
        """Every mapf/state on the topic, ours included: one we did not send is forged (or another run's)."""
        if msg.data in self.sent:
            return
        state = parse_or_drop(self.throttled, "state", msg)
        if state is None:
            return  # another fleet's, or malformed: dropped (and counted) like everywhere else
        self.forged += 1
        others = self.other_publishers()
        who = ", ".join(others) if others else "a publisher DDS no longer lists"
        truth = self.sent[-1] if self.sent else None
        detail = (f"a mapf/state this node did not publish (episode {state['episode']!r}, step {state['step']}) "
                  f"came from {who}; " + ("the true state re-published" if truth else "no state published yet")
                  + f" ({self.forged} so far)")
        self.get_logger().error(f"forged_state: {detail}")
        event = {**self.clock_core.event("forged_state", self.now(), detail, value=self.forged), "publishers": others}
        if truth is not None:
            # The same text again: a receiver that took the forged state as this step's answers the truth.
            self.pub_state.publish(String(data=truth))
        self.pub_events.publish(to_json_msg(event))

    def other_publishers(self) -> list[str]:
        """The nodes besides this one that publish on our mapf/state (DDS graph; a second node of our name is
        listed too, by the count)."""
        topic = self.resolve_topic_name("mapf/state")
        me = (self.get_name(), self.get_namespace())
        names = [(i.node_name, i.node_namespace) for i in self.get_publishers_info_by_topic(topic)]
        others = [f"{ns.rstrip('/')}/{name}" for name, ns in names if (name, ns) != me]
        if names.count(me) > 1:
            others.append(f"{names.count(me) - 1} other publisher(s) named {self.get_fully_qualified_name()}")
        return others

    def on_timer(self) -> None:
        if self.ready_at is not None:
            if time.monotonic() < self.ready_at:
                return
            self.ready_at = None
        if self.resume_pending:
            self.resume_pending = False
            if self._resume_from_journal():
                self.get_logger().info(f"resumed episode {self.clock_core.episode} at step {self.clock_core.step} "
                                       f"from {self.journal}")
            early, self.early_action = self.early_action, None
            if early is not None:
                self._offer_action(early)
        self.publish(*self.clock_core.tick(self.now()))
        if self.tpg:
            self.publish_progress(self.clock_core.take_progress(self.now()))

    def on_window(self, msg: String) -> None:
        """execution tpg: a planner's window for the open request (core/tpg_clock.py checks it)."""
        window = parse_or_drop(self.throttled, "plan", msg)
        if window is None:
            return
        if self.resume_pending:
            return   # a latched window of before the restart: the resumed episode asks for a new one
        states, progress, events, why = self.clock_core.on_window(window, self.now())
        if why:
            self.throttled.warn(f"dropped mapf/window: {why}")
        self.publish(states, events)
        for p in progress:
            self.publish_progress(p)
        if progress:
            self._write_journal()

    def publish_progress(self, progress) -> None:
        if progress is not None:
            self.pub_progress.publish(to_json_msg(progress))

    def on_watch(self) -> None:
        lost, back = self.watch.poll()
        now, core = self.now(), self.clock_core
        events, states = [], []
        # Nodes not heard yet: the episode does not start without them (a stall event past start_timeout_s).
        core.waiting_for = self.watch.watch.missing()
        if core.waiting_for and core.phase == WAITING_START:
            waited = time.monotonic() - self.watch.watch.started
            if waited > core.start_timeout_s and not self.missing_reported:
                self.missing_reported = True
                events.append(core.event("stall", now, f"no heartbeat of {', '.join(core.waiting_for)} "
                                         f"{waited:.1f} s after start-up: the episode does not start", value=waited))
        for node in lost:
            silent = self.watch.watch.silent_for(node, time.monotonic())
            why = self.watch.watch.why_lost(node, time.monotonic())
            events.append({**core.event("node_lost", now, f"{node} {why}: episode paused, robots held",
                                        value=silent), "node": node})
            events.extend(core.pause(f"{node} lost", now))
        for node in back:
            restarted = node in self.watch.restarted
            events.append({**core.event("node_back", now, f"{node} is back" + (" (a new process)" if restarted
                                                                              else "")), "node": node})
            s, e = core.resume(f"{node} lost", now)
            states += s
            events += e
        self.watch.restarted = [n for n in self.watch.restarted if n not in back]
        longest = self.watch.watch.lost_longest(time.monotonic())
        if self.watch.watch.lost and longest > self.lost_grace_s and not core.done:
            names = ", ".join(sorted(self.watch.watch.lost))
            events.extend(core.fail("node_lost", f"{names} lost for {longest:.1f} s (lost_grace_s "
                                    f"{self.lost_grace_s}): the episode ends", now, event="stall"))
        if events or states:
            self.publish(states, events)

    def publish(self, states: list, events: list) -> None:
        for e in events:
            if e["event"] == "episode_finish":
                self.get_logger().info(f"episode_finish: {e['metrics']}")
            elif e["event"] != "step":
                self.get_logger().info(f"{e['event']}: {e.get('detail', '')}")
        # episode_start goes out before state 0, step/finish after the state they report.
        for e in events:
            if e["event"] == "episode_start":
                self.pub_events.publish(to_json_msg(e))
        for s in states:
            self.publish_state(s)
        for e in events:
            if e["event"] != "episode_start":
                self.pub_events.publish(to_json_msg(e))
        if states or any(e["event"] in ("episode_finish", "collision", "step") for e in events):
            self._write_journal()
        if any(e["event"] == "episode_finish" for e in events) and not states:
            # A failure ends the episode between states: say so on mapf/state too (done), so every
            # planner and the dispatcher stop acting on the last one.
            self.publish_state(self.clock_core.state(self.now()))

    def publish_state(self, state: dict) -> None:
        msg = to_json_msg(state)
        self.sent.append(msg.data)   # before it goes out: it comes back to on_state_topic
        self.pub_state.publish(msg)


def main(args=None) -> int:
    return run(GridStateNode, args, body=spin_events)


if __name__ == "__main__":
    raise SystemExit(main())
