"""dispatcher node: the fleet's safety layer. mapf/joint_action of the current step -> <robot>/cmd_vel.

It is not a relay. A robot is driven only toward a cell that is free, inside the map and at most one cell
from where the robot is *by its own fresh mocap pose*, for the current step of the current episode of this
fleet (core/dispatch_guard.py); anything else is refused, counted, named in a ``refused`` event, and the
robot holds. Every robot is stopped (zero twists, published every control period) when:

- there is no plan for the current state, the state is done, or the episode finished or failed;
- any robot's pose is stale: older than ``stale_timeout_s`` by its stamp in the graph's clock, or none
  arrived for ``stale_timeout_s`` wall seconds (a dead simulator also stops sim time) - ``stale`` event;
- a robot is beyond the geofence (the map plus ``geofence_margin``) - ``geofence`` event, whatever the plan;
- a robot has left the cells of its move (pushed, or a restarted simulator put it elsewhere) - ``refused``;
- a watched node is lost (no heartbeat for ``node_lease_s`` wall seconds, or its process on this machine exited) -
  grid_state raises ``node_lost``;
- another fleet's heartbeat comes from a node of ours by name (a second graph on the domain) - ``stall``;
- on SIGINT/SIGTERM, before it exits (``on_shutdown``: zero twists sent several times, acknowledged).

Lifelong mode (the fleet's ``mode: lifelong``): a robot whose pose is stale is held alone (the others keep
driving: grid_state takes it offline), an offline robot of the state gets zero twists, and nobody is driven into
a blocked cell; geofence, lost nodes, failures and shutdown still stop every robot.

A robot whose move would take it closer than GUARD_CELLS cells to another robot ahead of it stops until that one has
gone on (a robot held by something else - a person in front of it, kinematic_sim's delays - does not leave its
cell on time, and the robot following it must not drive into it).

Execution tpg (the fleet's ``execution: tpg``): the robots drive by ``mapf/progress`` (grid_state's temporal plan
graph, core/tpg_clock.py) instead of joint actions: each robot to its own target when it has one, each checked
alone (core/dispatch_guard.guard_target: a free cell next to its own, outside the blocked cells, with no other
robot's pose in it). The graph never asks for an occupied cell: a refusal is counted and named (``refused``,
``cause: tpg``) and the robot holds until the guard lets it go.

Driving is core/cell_drive.py (bounded speed and acceleration). A robot slows down as its pose ages past half
``stale_timeout_s`` (core/stamps.speed_scale), so it is already braking when the bound stops it.
"""

from __future__ import annotations

import math
import time

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, Twist
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import String

from ..core.cell_drive import CellDrive, yaw_from_quaternion
from ..core.dispatch_guard import approaching, cells_apart, guard_step, guard_target
from ..core.messages import state_digest
from ..core.stamps import describe_age, fresh, replaces, speed_scale
from ..core.step_gate import DROP, REPEAT, StepGate
from .common import (COMMAND_QOS, LATCHED_QOS, EVENTS_QOS, RELIABLE_QOS, HeartbeatWatch, Throttled, declare,
                     declare_fleet, parse_or_drop, run, to_json_msg, wait_acked, spin_events)
from .pose_topics import subscribe_poses
from ..core.tpg_clock import PROGRESS_TOPIC

STOP_REPEATS = 5          # zero twists sent on shutdown (reliable, and acknowledged)
WATCH_HZ = 10.0           # wall-clock rate of the liveness and topic checks
# Lifelong: a robot whose move ends next to another robot ahead of it (head-on into adjacent cells, or behind one)
# drives at this share of max_speed, and one closer than GUARD_CELLS cells to a robot in its direction of travel
# stops: on a busy 2-core host (64 robots, sim time x2) late control periods let two robots meeting head-on in
# adjacent cells overshoot into each other (0.168 m apart, an executed collision in the soak).
APPROACH_SCALE = 0.5
GUARD_CELLS = 0.7
ZERO_EVERY = 5            # a robot held still gets a zero twist every this many control periods (50 Hz: 10 Hz)
FAILURES = ("collision", "geofence", "robot_timeout")  # events that stop the fleet at once


class DispatcherNode(Node):
    def __init__(self):
        super().__init__("dispatcher")
        self.config = declare_fleet(self)
        # Driving limits, gain and timeouts change at run time (`ros2 param set /dispatcher max_speed 0.1`);
        # the control rate and the watched nodes are fixed.
        drive_knob = self._drive_knob
        drive = dict(
            max_speed=declare(self, "max_speed", 0.3, "speed limit of the commanded velocity, m/s",
                              low=0.001, high=5.0, live=drive_knob("max_speed")),
            max_accel=declare(self, "max_accel", 0.8, "limit on speeding up the commanded velocity, m/s^2 (braking "
                              "is not limited)",
                              low=0.0, high=20.0, live=drive_knob("max_accel")),
            arrival_tol=declare(self, "arrival_tol", 0.02, "closer than this to the cell centre: zero command, "
                                "metres", low=0.0, high=1.0, live=drive_knob("arrival_tol")),
            k_p=declare(self, "k_p", 2.0, "proportional gain on the position error, 1/s", low=0.0, high=50.0,
                        live=drive_knob("k_p")),
        )
        rate = declare(self, "control_rate_hz", 50.0, "control loop rate, Hz", low=1.0, high=1000.0)
        self.log_step_timing = declare(self, "log_step_timing", False, "log one line per step: when its joint "
                                       "action arrived and when every robot it moves had a drive command, after "
                                       "the state's stamp (graph clock; bench/graph.py reads it)", live=True)
        self.step_timing: dict | None = None    # the step being timed (log_step_timing)
        self.zero_sent = [0] * len(self.config.robots)  # periods each robot has been commanded zero in a row
        self.in_control = False                 # inside a control period (on_timer)
        self.stale_timeout = declare(self, "stale_timeout_s", 0.4, "a pose older than this by its stamp (graph "
                                     "clock), or none for this many wall seconds: every robot stops, seconds",
                                     low=0.01, high=60.0, live=lambda v: setattr(self, "stale_timeout", v))
        lease = declare(self, "node_lease_s", 1.0, "a watched node silent this long (wall clock) is lost: every "
                        "robot stops, seconds", low=0.05, high=600.0,
                        live=lambda v: setattr(self.watch.watch, "lease_s", v))
        watch = declare(self, "watch_nodes", [""], "nodes that must be alive (fully qualified names, e.g. "
                        "/grid_state); scripts/bringup.sh names every node it starts")
        n = len(self.config.robots)
        self.names = self.config.robots
        self.drives = [CellDrive(**drive) for _ in range(n)]
        self.poses: list = [None] * n           # (x, y, yaw, stamp in graph time, arrival monotonic)
        self.state = None                       # latest valid mapf/state
        self.gate = StepGate(self.names, self.config.grid)   # a state must follow the ones taken before
        self.plan = None                        # (episode, step, target cells)
        self.pending_action = None              # a joint action that arrived before its state
        self.early_state = None                 # a next step's state that arrived before this step's action
        self.unguarded = None                   # the current step's action, waiting for fresh poses of all
        self.deferred_step: tuple = ()          # the (episode, step) of ``deferred``
        self.approach: set[int] = set()         # lifelong: robots whose move ends next to a robot ahead
        self.buckets: dict = {}                 # lifelong: cell -> robots whose newest pose is in it
        self.deferred: dict[int, tuple] = {}    # lifelong: robot -> (its cell, its target): moves waiting for a
                                                # fresh pose of it, or of the robot whose cell it enters
        self.finished: set = set()              # episodes that ended (finish or failure event)
        self.holds: dict[str, str] = {}         # why every robot is held now -> detail (empty: may drive)
        self.refusals = 0                       # moves refused so far (reported in the events)
        self.dt = 1.0 / rate
        self.last_control: float | None = None   # graph time of the last control period
        self.throttled = Throttled(self)
        self.pub_cmd = [self.create_publisher(Twist, f"{r}/cmd_vel", COMMAND_QOS) for r in self.names]
        self.pub_events = self.create_publisher(String, "mapf/events", EVENTS_QOS)
        subscribe_poses(self, self.config, "mocap", self.on_pose)
        self.create_subscription(String, "mapf/state", self.on_state, LATCHED_QOS)
        self.tpg = self.config.execution == "tpg"
        self.wanted: list = [None] * n          # tpg: each robot's target by mapf/progress (None: hold)
        self.committed: list = [None] * n       # tpg: each robot's cell by mapf/progress
        self.progress_key: tuple = ()           # tpg: (episode, seq) of the progress taken last
        self.early_progress = None              # tpg: a progress of an episode whose state has not come yet
        self.tpg_refused: set = set()           # tpg: (robot, target) refusals already counted
        self.tpg_refusals = 0                   # tpg: targets refused (the goal is 0: the graph never asks wrong)
        if self.tpg:
            self.create_subscription(String, PROGRESS_TOPIC, self.on_progress, LATCHED_QOS)
        else:
            self.create_subscription(String, "mapf/joint_action", self.on_joint_action, LATCHED_QOS)
        self.create_subscription(String, "mapf/events", self.on_event, RELIABLE_QOS)
        self.watch = HeartbeatWatch(self, [w for w in watch if w], lease)
        self.control_timer = self.create_timer(self.dt, self.on_timer)
        # Steady clock: a lost node or a dead /clock must still stop the fleet.
        self.create_timer(1.0 / WATCH_HZ, self.on_watch, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"dispatcher ready: {n} robots, fleet {self.config.fleet_id}, {drive}, "
                               f"stale after {self.stale_timeout} s, geofence {self.config.geofence_margin} m")

    def _drive_knob(self, name: str):
        """The apply hook of a live driving parameter: every robot's controller, from its next command on."""
        return lambda value: [setattr(d, name, value) for d in self.drives]

    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def event(self, name: str, detail: str, robots: list[str] | None = None, value: float | None = None,
              **extra) -> None:
        st = self.state
        payload = {"event": name, "episode": st["episode"] if st else "", "step": st["step"] if st else 0,
                   "stamp": self.now(), "source": "dispatcher", "detail": detail, **extra}
        if robots:
            payload["robots"] = robots
        if value is not None:
            payload["value"] = float(value)
        self.pub_events.publish(to_json_msg(payload))

    # -- holds: every robot stops while any is set --------------------------------------------------
    def _robot_hold(self, key: str) -> str | None:
        """The robot a hold stops alone (lifelong mode: its own stale or silent pose), None for every robot."""
        kind, _, robot = key.partition(":")
        alone = ("stale", "silent", "displaced")
        return robot if self.config.lifelong and kind in alone and robot in self.names else None

    def hold(self, key: str, detail: str, event: str, robots: list[str] | None = None,
             value: float | None = None) -> None:
        if key in self.holds:
            return
        self.holds[key] = detail
        alone = self._robot_hold(key)
        who = f"{alone} stopped" if alone else "every robot stopped"
        self.get_logger().warning(f"{who}: {detail}")
        self.event(event, f"{detail}: {who}", robots, value)
        for i, d in enumerate(self.drives):
            if alone is None or self.names[i] == alone:
                d.reset()

    def held_robots(self) -> tuple[bool, set[int]]:
        """(every robot held, the robots held alone: their own holds, offline in the state)."""
        alone = {self._robot_hold(k) for k in self.holds}
        fleet = any(a is None for a in alone)
        robots = {self.names.index(a) for a in alone if a is not None}
        if self.state is not None and self.config.lifelong:
            robots |= {self.names.index(r) for r in self.state.get("offline", ()) if r in self.names}
        return fleet, robots

    def release(self, key: str) -> None:
        if self.holds.pop(key, None) is not None:
            self.get_logger().info(f"released: {key}" + (f" (still held: {', '.join(self.holds)})"
                                                         if self.holds else ""))

    # -- input --------------------------------------------------------------------------------------
    def on_pose(self, index: int, pose: Pose, stamp_msg: Time) -> None:
        p, q = pose.position, pose.orientation
        if not all(math.isfinite(v) for v in (p.x, p.y, q.z, q.w)) or (q.z == 0.0 and q.w == 0.0):
            self.throttled.warn(f"dropped a mocap pose of {self.names[index]}: not a finite planar pose")
            return
        stamp = stamp_msg.sec + 1e-9 * stamp_msg.nanosec
        old = self.poses[index]
        if old is not None and stamp > 0 and not replaces(old[3], stamp, self.stale_timeout):
            return  # out of order: keep the newer one (much older: the clock jumped back, take it)
        self.poses[index] = (p.x, p.y, yaw_from_quaternion(q.z, q.w), stamp if stamp > 0 else self.now(),
                             time.monotonic())

    def on_state(self, msg: String) -> None:
        state = parse_or_drop(self.throttled, "state", msg)
        if state is None:
            return
        grid = self.config.grid
        bad = [f"{self.names[i]} at {c}" for i, c in enumerate(state["positions"]) if not grid.is_free(tuple(c))]
        if bad:
            self.throttled.warn(f"dropped mapf/state of episode {state['episode']!r} step {state['step']}: "
                                f"{', '.join(bad)} off the map or on an obstacle")
            self._refuse_message(f"mapf/state of step {state['step']} puts {', '.join(bad)} off the map or on an "
                                 "obstacle")
            return
        admission = self.gate.admit(state)
        if admission.kind == REPEAT:
            return
        if admission.kind == DROP:
            # Older than the step being driven, too far ahead, or robots farther than their moves: not a state
            # grid_state could have sent next. The step being driven goes on.
            self.throttled.warn(admission.reason)
            self._refuse_message(admission.reason.replace("dropped ", "", 1))
            return
        now = self.now()
        if self.tpg:
            self._take_tpg_state(state, admission, now)
            return
        offline = set(state.get("offline", ()))
        far = [f"{self.names[i]}: the state says {c}, its mocap {list(grid.cell_at(pose[:2]))}"
               for i, (c, pose) in enumerate(zip(state["positions"], self.poses))
               if pose is not None and fresh(now, pose[3], self.stale_timeout) and grid.cell_at(pose[:2]) != tuple(c)
               and self.names[i] not in offline]
        if far and not state["done"]:
            # grid_state declares a state only with every robot settled on its cell: a state elsewhere is not
            # where the robots are (forged, or replayed from another run). The step being driven goes on.
            self.throttled.warn(f"dropped mapf/state of episode {state['episode']!r} step {state['step']}: "
                                + "; ".join(far))
            self._refuse_message(f"mapf/state of step {state['step']} is not where the robots are ("
                                 + "; ".join(far) + ")")
            return
        if self._ahead_of_its_step(state):
            return
        self._take_state(state, admission)

    def _ahead_of_its_step(self, state: dict) -> bool:
        """A state of the next step that the step being driven has not brought about: held back (True).

        grid_state declares step k + 1 once the robots have settled where step k's moves take them, so its cells
        are the targets of the step being driven. A state of step k + 1 elsewhere (a copy of the live state with
        the step bumped, sent while the robots move) is not grid_state's, and taking it would stop the robots
        mid-move. One that comes before step k's joint action is kept and checked once that action is driven
        (state and action travel on two topics: the next state may overtake the action of an all-stay step)."""
        st = self.state
        if st is None or state["done"] or state["episode"] != st["episode"] or state["step"] != st["step"] + 1:
            return False
        cells = [tuple(c) for c in state["positions"]]
        plan = self.plan
        # A robot offline in either state is where it is, not where the plan had it (it rejoins anywhere).
        loose = set(state.get("offline", ())) | set(st.get("offline", ()))
        if plan is None or plan[:2] != (st["episode"], st["step"]):
            if all(c == tuple(p) or self.names[i] in loose for i, (c, p) in enumerate(zip(cells, st["positions"]))):
                # Step k moved nobody (grid_state declares k + 1 on the cells of k only then): its action had
                # nothing to drive, and on the depth-1 latched topic the next step's action may have replaced it
                # before it was read (an idle lifelong step ends as soon as new goals come).
                return False
            self.early_state = state
            return True
        if any(c != tuple(t) and self.names[i] not in loose for i, (c, t) in enumerate(zip(cells, plan[2]))):
            apart = [f"{self.names[i]}: {list(c)}, not {list(t)}" for i, (c, t) in enumerate(zip(cells, plan[2]))
                     if c != tuple(t) and self.names[i] not in loose]
            self.throttled.warn(f"dropped mapf/state of episode {state['episode']!r} step {state['step']}: not where "
                                f"step {st['step']} takes the robots ({'; '.join(apart)})")
            self._refuse_message(f"mapf/state of step {state['step']} is not where step {st['step']} takes the "
                                 f"robots ({'; '.join(apart)})")
            return True
        return False

    def _offer_early(self, state: dict) -> None:
        """A next step's state held back until this step's action was driven: taken if it is where that action
        takes the robots (checked like any state: it may be old by now)."""
        admission = self.gate.admit(state)
        if admission.go and not self._ahead_of_its_step(state):
            self._take_state(state, admission)

    def _take_state(self, state: dict, admission) -> None:
        self.early_state = None
        self.state = state
        for key in [k for k in self.holds if k.startswith("displaced:")]:
            self.release(key)   # the new state has that robot offline, or back on a cell
        self.gate.record(admission)
        if state["done"]:
            self.finished.add(state["episode"])
        # A new state ends the step being driven: hold still until its joint action arrives.
        if self.plan is not None and ((self.plan[0], self.plan[1]) != (state["episode"], state["step"])
                                      or state["done"]):
            self.plan = None
        # State and joint action come from different publishers, so on a loaded machine the planner's
        # answer to this state can arrive before the state itself: it was held, apply it now.
        pending, self.pending_action = self.pending_action, None
        if pending is not None and (pending["episode"], pending["step"]) == (state["episode"], state["step"]):
            self._apply(pending)
        elif pending is not None and pending["episode"] == state["episode"] and pending["step"] > state["step"]:
            self.pending_action = pending  # still ahead of us

    # -- execution tpg ------------------------------------------------------------------------------
    def _take_tpg_state(self, state: dict, admission, now: float) -> None:
        """execution tpg: a state is a window request; the robots drive by mapf/progress meanwhile. Its cells are
        where the robots are committed to be: a robot moving is within a cell of its state cell."""
        grid, offline = self.config.grid, set(state.get("offline", ()))
        far = [f"{self.names[i]}: the state says {c}, its mocap {list(grid.cell_at(pose[:2]))}"
               for i, (c, pose) in enumerate(zip(state["positions"], self.poses))
               if pose is not None and fresh(now, pose[3], self.stale_timeout) and self.names[i] not in offline
               and cells_apart(grid.cell_at(pose[:2]), tuple(c)) > 1]
        if far and not state["done"]:
            self.throttled.warn(f"dropped mapf/state of episode {state['episode']!r} step {state['step']}: "
                                + "; ".join(far))
            self._refuse_message(f"mapf/state of step {state['step']} is not where the robots are ("
                                 + "; ".join(far) + ")")
            return
        new_episode = self.state is None or self.state["episode"] != state["episode"]
        self.state = state
        self.gate.record(admission)
        if new_episode:
            self.wanted, self.committed = [None] * len(self.names), [None] * len(self.names)
            self.progress_key, self.plan = (), None
        if state["done"]:
            self.finished.add(state["episode"])
            self.plan = None
        early, self.early_progress = self.early_progress, None
        if early is not None and early["episode"] == state["episode"]:
            self._take_progress(early)

    def on_progress(self, msg: String) -> None:
        progress = parse_or_drop(self.throttled, "progress", msg)
        if progress is None:
            return
        if list(progress["robots"]) != list(self.names) or len(progress["targets"]) != len(self.names) \
                or len(progress["cells"]) != len(self.names):
            self.throttled.warn("dropped mapf/progress: its robots are not this fleet's, in this order")
            return
        st = self.state
        if st is None or progress["episode"] != st["episode"]:
            self.early_progress = progress   # its state is on the way (two topics)
            return
        self._take_progress(progress)

    def _take_progress(self, progress: dict) -> None:
        key = (progress["episode"], progress["seq"])
        if self.progress_key and key[0] == self.progress_key[0] and key[1] <= self.progress_key[1]:
            return   # older than the one taken (or the same, latched)
        self.progress_key = key
        if progress["done"] or self.state["done"] or progress["episode"] in self.finished:
            self.plan = None
            return
        grid = self.config.grid
        for i, (c, t) in enumerate(zip(progress["cells"], progress["targets"])):
            cell = tuple(c)
            if not grid.is_free(cell) or (t is not None and not grid.is_free(tuple(t))):
                self._refuse_message(f"mapf/progress puts {self.names[i]} on or toward a cell off the map or on an "
                                     "obstacle")
                self.plan = None
                return
            self.committed[i] = cell
            self.wanted[i] = None if t is None else tuple(t)
        if self.plan is None or self.plan[0] != progress["episode"]:
            self.plan = (progress["episode"], progress["step"], list(self.committed))
        self._accept_targets(self.now())

    def _accept_targets(self, now: float) -> None:
        """Every wanted target the guard lets through now becomes the robot's drive target; the others hold on
        their cell and are tried again every control period (a stale pose: until it is fresh)."""
        plan = self.plan
        if plan is None:
            return
        grid = self.config.grid
        occupants: dict = {}
        for j, p in enumerate(self.poses):
            if p is not None:
                occupants.setdefault(grid.cell_at((p[0], p[1])), []).append(j)
        blocked = frozenset(tuple(c) for c in self.state.get("blocked", ())) if self.state else frozenset()
        targets = plan[2]
        changed = False
        for i, want in enumerate(self.wanted):
            goal = self.committed[i] if want is None else want
            if goal is None or tuple(targets[i]) == goal:
                continue
            if want is None:
                targets[i], changed = goal, True     # arrived, or told to hold: its cell
                continue
            pose = self.poses[i]
            if pose is None or not fresh(now, pose[3], self.stale_timeout):
                continue   # waits for a fresh pose (the stale hold stops it meanwhile)
            why = guard_target(grid, i, grid.cell_at(pose[:2]), self.committed[i], want, occupants, blocked)
            if why is None:
                targets[i], changed = want, True
                self.drives[i].reset()
            elif (i, want) not in self.tpg_refused:
                self.tpg_refused.add((i, want))
                self.tpg_refusals += 1
                self.refusals += 1
                detail = f"{self.names[i]} to {list(want)}: {why} (tpg refusal {self.tpg_refusals}): it holds"
                self.get_logger().warning(f"refused: {detail}")
                self.event("refused", detail, [self.names[i]], self.refusals, cause="tpg")
        if changed:
            self.approach = approaching([c or targets[i] for i, c in enumerate(self.committed)], targets)

    def on_joint_action(self, msg: String) -> None:
        action = parse_or_drop(self.throttled, "joint_action", msg)
        if action is None:
            return
        st = self.state
        if st is None or (action["episode"] == st["episode"] and action["step"] == st["step"] + 1):
            self.pending_action = action  # its state is still on the way (see on_state)
            return
        if (action["episode"], action["step"]) != (st["episode"], st["step"]):
            self.throttled.warn(f"dropped mapf/joint_action of episode {action['episode']!r} step "
                                f"{action['step']}: the state is episode {st['episode']!r} step {st['step']}")
            return
        self._apply(action)

    def _for_this_state(self, action: dict) -> bool:
        st = self.state
        if "state" in action and action["state"] != state_digest(st["positions"]):
            self._refuse_message(f"joint action of step {action['step']} ({action.get('planner', '?')}) was "
                                 "computed for other cells than this state's (a forged state?)")
            return False
        return True

    def on_event(self, msg: String) -> None:
        event = parse_or_drop(self.throttled, "events", msg)
        if event is None or event.get("source") == "dispatcher":
            return
        st = self.state
        if st is None or event["episode"] != st["episode"]:
            return  # another episode's news (a forged or old finish) does not stop this one
        if event["event"] == "episode_finish" or event["event"] in FAILURES:
            self.finished.add(event["episode"])
            if self.plan is not None:
                self.get_logger().info(f"{event['event']} of episode {event['episode']!r}: every robot stops")
            self.plan = None
            for d in self.drives:
                d.reset()

    def _refuse_message(self, why: str) -> None:
        self.refusals += 1
        self.event("refused", f"{why} (refused, {self.refusals} so far): robots hold", value=self.refusals)

    def _apply(self, action: dict) -> None:
        """Drive the joint action of the current state (episode and step already matched), guarded."""
        st = self.state
        if not self._for_this_state(action):
            return
        if st["done"] or st["episode"] in self.finished:
            self.throttled.warn(f"dropped mapf/joint_action of step {action['step']}: the episode is done")
            return
        now, grid = self.now(), self.config.grid
        if self.config.lifelong:
            self._apply_lifelong(action, now)
            return
        cells = []
        for pose in self.poses:
            if pose is None or not fresh(now, pose[3], self.stale_timeout):
                # Not refused: held until every pose is fresh (a restarted dispatcher gets the latched state
                # and action before its first poses), then guarded like any other; nothing moves meanwhile.
                self.unguarded = action
                return
            cells.append(grid.cell_at((pose[0], pose[1])))
        self.unguarded = None
        off = [self.names[i] for i, c in enumerate(cells) if not grid.in_bounds(c)]
        if off:
            self._refuse_message(f"joint action of step {st['step']}: {', '.join(off)} not on the map by mocap")
            return
        guarded = guard_step(grid, cells, [tuple(c) for c in st["positions"]], action["actions"])
        self._drive_guarded(action, guarded, cells, now)

    def _apply_lifelong(self, action: dict, now: float) -> None:
        """Lifelong: a robot offline or without a fresh pose holds on its state cell; the others are guarded as
        in an episode, and kept out of the blocked cells."""
        st, grid = self.state, self.config.grid
        offline = set(st.get("offline", ()))
        if any(p is None for i, p in enumerate(self.poses) if self.names[i] not in offline):
            self.unguarded = action   # a (re)started dispatcher before its first poses: as in an episode
            return
        self.unguarded = None
        hold: dict[int, str] = {}
        stale = set()
        cells = []
        for i, pose in enumerate(self.poses):
            if self.names[i] in offline:
                hold[i] = "offline"
            elif not fresh(now, pose[3], self.stale_timeout):
                stale.add(i)   # taken to be on its state cell (checked once its pose is fresh again)
            cells.append(tuple(st["positions"][i]) if (i in hold or i in stale) else grid.cell_at((pose[0], pose[1])))
        off = [self.names[i] for i, c in enumerate(cells) if not grid.in_bounds(c)]
        if off:
            self._refuse_message(f"joint action of step {st['step']}: {', '.join(off)} not on the map by mocap")
            return
        blocked = frozenset(tuple(c) for c in st.get("blocked", ()))
        guarded = guard_step(grid, cells, [tuple(c) for c in st["positions"]], action["actions"], hold, blocked)
        # A robot without a fresh pose waits with its move, and so does every robot that would enter the cell it
        # leaves (in turn): the moves were checked as one joint step, and a follower must not arrive first.
        self.deferred = {}
        waiting = set(stale)
        while waiting:
            i = waiting.pop()
            if guarded.targets[i] != cells[i]:
                self.deferred[i] = (cells[i], guarded.targets[i])
                guarded.targets[i] = cells[i]
                waiting |= {j for j in range(len(cells)) if j not in self.deferred and guarded.targets[j] == cells[i]
                            and cells[j] != cells[i]}
        self.deferred_step = (st["episode"], st["step"])
        if self.deferred:
            self.get_logger().info(f"step {st['step']}: moves of {', '.join(self.names[i] for i in self.deferred)} "
                                   "wait for a fresh mocap pose")
        self._drive_guarded(action, guarded, cells, now)

    def _release_deferred(self, now: float) -> None:
        """Lifelong: start the deferred moves whose robot has a fresh pose on its cell again and whose cell's
        robot (the one it follows) has started."""
        plan, grid = self.plan, self.config.grid
        if plan is None or plan[:2] != self.deferred_step:
            self.deferred = {}   # another step is driven now (or none): its own moves, checked afresh
            return
        released = True
        while released:
            released = False
            for i, (cell, target) in list(self.deferred.items()):
                pose = self.poses[i]
                if pose is None or not fresh(now, pose[3], self.stale_timeout) or grid.cell_at(pose[:2]) != cell:
                    continue
                if any(c == target for j, (c, _) in self.deferred.items() if j != i):
                    continue   # it follows a robot still waiting: not before that one leaves
                del self.deferred[i]
                plan[2][i] = target
                self.drives[i].reset()
                released = True

    def _drive_guarded(self, action: dict, guarded, cells: list, now: float) -> None:
        st = self.state
        if self.config.lifelong:
            self.approach = approaching(cells, guarded.targets)
        if guarded.refused:
            self.refusals += len(guarded.refused)
            detail = f"step {st['step']}: " + guarded.detail(self.names) + " (they hold)"
            self.get_logger().warning(f"refused: {detail}")
            self.event("refused", detail, [self.names[i] for i in sorted(guarded.refused)], self.refusals)
        old, self.plan = self.plan, (st["episode"], st["step"], guarded.targets)
        new_step = old is None or old[:2] != self.plan[:2]
        early, self.early_state = self.early_state, None
        if early is not None and (early["episode"], early["step"]) == (st["episode"], st["step"] + 1):
            self._offer_early(early)
            if self.state is not st:
                return   # the next step is here already (an all-stay step): its action comes next
        if self.log_step_timing and new_step:
            movers = [i for i, (c, t) in enumerate(zip(cells, guarded.targets)) if tuple(c) != tuple(t)]
            self.step_timing = {"step": st["step"], "state": float(st["stamp"]), "action": now, "movers": movers,
                                "planner": float(action.get("stamp", math.nan))}
        for i, d in enumerate(self.drives):
            # The same joint action again (re-sent, a latched copy) keeps a moving robot's ramp: resetting it
            # would drop its command from full speed to one acceleration step, a jerk, at every copy.
            if old is None or old[:2] != self.plan[:2] or old[2][i] != self.plan[2][i]:
                d.reset()
        if new_step and not self.in_control:
            # Drive the new step now, not at the next period (up to 1 / control_rate_hz later), and restart
            # the period from here so that no robot gets two acceleration steps in one period. (Applied from
            # within the control period itself, that period drives it.)
            self.on_timer()
            self.control_timer.reset()

    # -- control ------------------------------------------------------------------------------------
    def on_watch(self) -> None:
        """Wall-clock checks: lost nodes, poses that stopped arriving, another graph running our nodes."""
        lost, back = self.watch.poll()
        if self.watch.watch.missing():
            self.holds["missing"] = "waiting for " + ", ".join(self.watch.watch.missing())  # silent: start-up
        else:
            self.holds.pop("missing", None)
        for node in lost:
            self.hold(f"lost:{node}", f"{node} is lost: {self.watch.watch.why_lost(node, time.monotonic())}",
                      "stall")
        for node in back:
            self.release(f"lost:{node}")
        rivals = self.watch.rival_graphs()
        for node, fleet in rivals.items():
            self.hold(f"rival:{node}", f"another graph (fleet {fleet!r}) runs {node} on this ROS domain: its "
                      "poses and commands share our topics", "stall")
        for key in [k for k in self.holds if k.startswith("rival:") and k[len("rival:"):] not in rivals]:
            self.release(key)
        wall = time.monotonic()
        for i, robot in enumerate(self.names):
            pose = self.poses[i]
            if pose is not None and wall - pose[4] > self.stale_timeout:
                self.hold(f"silent:{robot}", f"no mocap pose of {robot} for {wall - pose[4]:.2f} wall s",
                          "stale", [robot], wall - pose[4])
            elif pose is not None:
                self.release(f"silent:{robot}")

    def on_timer(self) -> None:
        self.in_control = True
        try:
            self._control()
        finally:
            self.in_control = False

    def _control(self) -> None:
        now = self.now()
        # The ramp's period is the one that passed (a starved loop runs late), at least the nominal one, at most
        # a second (after a pause or a clock jump the ramp starts over anyway).
        last, self.last_control = self.last_control, now
        period = self.dt if last is None else min(max(now - last, self.dt), 1.0)
        if self.tpg:
            self._accept_targets(now)
        if self.deferred:
            self._release_deferred(now)
        waiting = self.unguarded
        if waiting is not None and self.state is not None and self.plan is None:
            if (waiting["episode"], waiting["step"]) != (self.state["episode"], self.state["step"]):
                self.unguarded = None
            elif self.config.lifelong and all(p is not None for i, p in enumerate(self.poses)
                                              if self.names[i] not in self.state.get("offline", ())):
                self._apply(waiting)
            elif all(p is not None and fresh(now, p[3], self.stale_timeout) for p in self.poses):
                self._apply(waiting)
        self._check_poses(now)
        plan = self.plan
        commanded = []
        fleet_held, robots_held = self.held_robots()
        if plan is not None and robots_held:
            # Lifelong: a robot held alone (offline, stale, displaced) may stand anywhere near its cells: nobody is
            # driven into the cell its newest pose puts it in, whatever the step's plan says.
            occupied = {self.config.grid.cell_at(self.poses[j][:2]) for j in robots_held if self.poses[j] is not None}
            robots_held = robots_held | {
                i for i, t in enumerate(plan[2]) if tuple(t) in occupied and i not in robots_held
                and self.poses[i] is not None and self.config.grid.cell_at(self.poses[i][:2]) != tuple(t)}
        recover = set(self.state.get("recover", ())) if self.config.lifelong and self.state is not None else set()
        # Every mode: the guard against driving into a robot ahead (_too_close) reads them. A robot the simulator
        # (or a person in front of it) holds does not leave its cell on time, and in lockstep the robot following
        # it drove on into it (an executed collision, kinematic_sim's delays).
        self.buckets: dict = {}
        for j, p in enumerate(self.poses):
            if p is not None:
                self.buckets.setdefault(self.config.grid.cell_at((p[0], p[1])), []).append(j)
        blocked = {tuple(c) for c in self.state.get("blocked", ())} if recover else set()
        for i, pub in enumerate(self.pub_cmd):
            twist = Twist()
            pose = self.poses[i]
            if (not fleet_held and self.names[i] in recover and pose is not None
                    and fresh(now, pose[3], self.stale_timeout) and f"stale:{self.names[i]}" not in self.holds
                    and self.config.grid.cell_at(pose[:2]) in blocked):
                # An offline robot stopped between cells: to the centre of the (blocked, its own) cell it is in.
                tx, ty = self.config.grid.cell_centre(self.config.grid.cell_at(pose[:2]))
                limit = self.drives[i].max_speed * speed_scale(now, pose[3], self.stale_timeout)
                twist.linear.x, twist.linear.y, twist.angular.z = self.drives[i].command(
                    pose[0], pose[1], pose[2], tx, ty, period, limit)
            elif plan is None or fleet_held or i in robots_held or pose is None:
                self.drives[i].reset()
            else:
                tx, ty = self.config.grid.cell_centre(plan[2][i])
                # Slower as the pose ages: at the stale bound the robot is already braking, not at full speed.
                limit = self.drives[i].max_speed * speed_scale(now, pose[3], self.stale_timeout)
                if i in self.approach:
                    limit *= APPROACH_SCALE
                vx, vy, wz = self.drives[i].command(pose[0], pose[1], pose[2], tx, ty, period, limit)
                if (vx or vy) and self._too_close(i, vx, vy):
                    self.drives[i].reset()
                    vx = vy = wz = 0.0
                twist.linear.x, twist.linear.y, twist.angular.z = vx, vy, wz
            moving = twist.linear.x != 0.0 or twist.linear.y != 0.0 or twist.angular.z != 0.0
            commanded.append(moving)
            # A robot kept still gets its zero at once and then every ZERO_EVERY-th period (well inside the
            # base's cmd_vel watchdog), not at the full rate: at 128 robots the repeats of zero twists were
            # most of the graph's messages late in an episode, with most robots parked on their goals.
            if moving or self.zero_sent[i] % ZERO_EVERY == 0:
                pub.publish(twist)
            self.zero_sent[i] = 0 if moving else self.zero_sent[i] + 1
        timing = self.step_timing
        if timing is not None and plan is not None and all(commanded[i] for i in timing["movers"]):
            self.step_timing = None
            self.get_logger().info(
                f"step timing: step {timing['step']}, {len(timing['movers'])} robots to move, joint action "
                f"{1000 * (timing['action'] - timing['state']):.1f} ms and every robot commanded "
                f"{1000 * (now - timing['state']):.1f} ms after the state (the planner had it after "
                f"{1000 * (timing['planner'] - timing['state']):.1f} ms)")

    def _too_close(self, i: int, vx: float, vy: float) -> bool:
        """Another robot's pose within GUARD_CELLS cells of robot i, in the half-plane it is driving into (the
        robots of the 3 x 3 cells around it: GUARD_CELLS < 1)."""
        x, y = self.poses[i][0], self.poses[i][1]
        reach = GUARD_CELLS * self.config.grid.cell_size
        cx, cy = self.config.grid.cell_at((x, y))
        near = [j for ox in (-1, 0, 1) for oy in (-1, 0, 1) for j in self.buckets.get((cx + ox, cy + oy), ())]
        for j in near:
            other = self.poses[j]
            if j == i:
                continue
            dx, dy = other[0] - x, other[1] - y
            if abs(dx) < reach and abs(dy) < reach and dx * dx + dy * dy < reach * reach and dx * vx + dy * vy > 0:
                return True
        return False

    def _check_poses(self, now: float) -> None:
        """Stamp staleness, the geofence and the one-cell rule, every control period."""
        grid = self.config.grid
        for i, robot in enumerate(self.names):
            pose = self.poses[i]
            if pose is None:
                continue
            age = now - pose[3]
            if not fresh(now, pose[3], self.stale_timeout):
                self.hold(f"stale:{robot}", f"mocap of {robot} is {describe_age(now, pose[3])} (stale_timeout_s "
                          f"{self.stale_timeout})", "stale", [robot], age)
            elif abs(age) < self.stale_timeout / 2:  # hysteresis: a pose age near the bound must not flap
                self.release(f"stale:{robot}")
            beyond = self.config.outside_geofence(pose[0], pose[1])
            if beyond > 0:
                self.hold(f"geofence:{robot}", f"{robot} at ({pose[0]:.3f}, {pose[1]:.3f}) m is {beyond:.3f} m "
                          f"beyond the geofence (map + {self.config.geofence_margin} m)", "geofence", [robot],
                          beyond)
            plan = self.plan
            if plan is not None and not (self.config.lifelong and self.state is not None
                                         and robot in self.state.get("offline", ())):
                cell = grid.cell_at((pose[0], pose[1]))
                apart = cells_apart(cell, plan[2][i])
                if apart > 1 and self.config.lifelong:
                    # Lifelong: that robot stops (grid_state takes it offline, displaced); the others go on, kept
                    # out of the cell it is in by the control loop.
                    self.hold(f"displaced:{robot}", f"{robot} is on {list(cell)}, {apart} cells from its target "
                              f"{list(plan[2][i])} (moved by something else?)", "refused", [robot])
                elif apart > 1:
                    self.refusals += 1
                    self.plan = None
                    self.get_logger().warning(f"{robot} is on {list(cell)}, {apart} cells from its target "
                                              f"{list(plan[2][i])}: the step is dropped, every robot holds")
                    self.event("refused", f"{robot} is on {list(cell)}, {apart} cells from its target "
                               f"{list(plan[2][i])} (moved by something else?): the step is dropped, every "
                               "robot holds", [robot], self.refusals)

    def on_shutdown(self) -> None:
        """Zero twists to every robot, several times, and wait (bounded) until they were received."""
        self.plan = None
        for _ in range(STOP_REPEATS):
            for pub in self.pub_cmd:
                pub.publish(Twist())
        wait_acked(self.pub_cmd)
        self.get_logger().info(f"stopped: zero twists sent {STOP_REPEATS} times to {len(self.pub_cmd)} robots")


def main(args=None) -> int:
    return run(DispatcherNode, args, body=spin_events)


if __name__ == "__main__":
    raise SystemExit(main())
