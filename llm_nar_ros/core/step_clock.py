"""The step clock behind grid_state (no ROS here): poses in, mapf/state and mapf/events payloads out.

State k is the fleet after k joint actions. State 0 is declared once every robot is seen settled on its
start cell; the joint action of step k (applied to state k) is expected to lead to state k+1, declared
when every robot has settled again (on its expected cell, or anywhere after it moved). Arrival steps and
metrics follow core/env.py exactly (``episode_metrics``). Executed collisions are counted: robots closer
than ``collision_dist`` (once per contact), two robots settled in one cell or swapped between two states,
a robot on an obstacle.

Safety (wave 2): poses are judged by their stamps in the graph's clock, so a robot whose newest pose is older
than ``max_pose_age_s`` is never taken as settled (a ``stale`` event names it); a robot beyond the geofence
ends the episode (``geofence``), as does an executed collision with ``stop_on_collision`` (the default in the
node), a robot more than one cell from where the episode has it (``robot_displaced``: moved by hand, a
restarted simulator), a joint action that does not come within ``action_timeout_s`` (``action_timeout``) and a
node lost for longer than its grace (``node_lost``, raised by the node through ``fail``). ``pause`` holds the
clock (a lost node): no state is declared and the step's deadline stops running until ``resume``. Every
wait longer than its figure raises one ``stall`` event naming the robots and the figure. ``snapshot`` /
``restore`` carry an episode across a restart of grid_state (its journal).

Lifelong mode (``lifelong=True``): the goals and tasks come from task_manager (``set_goals``, applied to the next
state declared), nobody ends the run by reaching a goal: it ends after ``max_steps`` steps (reason ``steps``),
``duration_s`` graph seconds (``duration``) or ``stop`` (SIGINT: ``stopped``), all clean. A single robot goes
*offline* instead of failing the fleet: its pose stale for ``offline_after_s`` (cause ``stale``), its move not
done within ``step_timeout_s`` (``stuck``), more than a cell from where the state has it (``displaced``: the
episode's ``robot_displaced`` failure), or a ``command`` (``mapf/fleet``, taken out once its current step is
done). An offline robot is not waited for; the state lists it (``offline``) and every cell it may be in
(``blocked``: core/offline.py). It rejoins (``robot_online``) at a declaration where it is settled, fresh, on a
free cell nobody else holds, and, when a command took it out, a command let it back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

from .env import episode_metrics, resolve_joint_action
from .offline import blocked_cells
from .fleet_config import FleetConfig
from .messages import state_digest
from .stamps import describe_age, fresh, replaces
from .grid import Cell

WAITING_START, WAITING_ACTION, MOVING, DONE = "waiting_start", "waiting_action", "moving", "done"
# Reasons an episode ends by its rules; every other reason is a failure (metrics "ok": false).
CLEAN_REASONS = ("all_at_goal", "t_max", "steps", "duration", "stopped")
OFFLINE_CAUSES = ("stale", "stuck", "command", "displaced")
# The t_max a lifelong state carries when no step limit is set (the schema wants one; no run gets near it).
LIFELONG_T_MAX = 1_000_000
# A robot at rest is moving again only above this multiple of settle_speed (or off its settle radius).
REST_BREAK = 2.0


@dataclass
class RobotTrack:
    """What the clock knows of one robot: latest pose, speed estimate, and since when it has been still."""

    x: float = math.nan
    y: float = math.nan
    t: float = math.nan
    speed: Optional[float] = None          # None until two samples far enough apart (or a given velocity)
    window: list = field(default_factory=list)  # (t, x, y) samples of the last speed_window seconds
    still_since: Optional[float] = None    # start of the current run of "near a centre and slow"
    at_rest: bool = False                  # still for settle_time, and not moved off since (see update_pose)
    cell: Optional[Cell] = None
    dist: float = math.inf                 # to the centre of ``cell``, metres

    @property
    def seen(self) -> bool:
        return not math.isnan(self.t)


@dataclass
class StepClock:
    config: FleetConfig
    episode: str
    settle_dist: float = 0.05
    settle_speed: float = 0.03
    settle_time: float = 0.2
    collision_dist: float = 0.2
    step_timeout_s: float = 20.0
    # speed = least-squares slope over the samples of the last speed_window s (at least half of it
    # spanned): mocap noise of a few mm would make a two-sample difference exceed settle_speed.
    speed_window: float = 0.2
    stop_on_collision: bool = False
    source: str = "grid_state"
    max_pose_age_s: float = math.inf      # a pose older than this (graph clock, from its stamp) is stale
    action_timeout_s: float = math.inf    # no joint action this long after a state: the episode fails
    start_timeout_s: float = math.inf     # robots missing or off their start cells this long: a stall event
    fleet_id: str = ""
    lifelong: bool = False
    max_steps: int = 0                    # lifelong: end after this many steps (0: no limit)
    duration_s: float = 0.0               # lifelong: end this many graph seconds after the start (0: no limit)
    offline_after_s: float = 2.0          # lifelong: a pose stale this long (past max_pose_age_s) takes it offline
    idle_step_s: float = 1.0              # lifelong: an all-stay step lasts this long unless the goals change

    phase: str = field(default=WAITING_START, init=False)
    step: int = field(default=0, init=False)
    positions: tuple[Cell, ...] = field(default=(), init=False)
    expected: tuple[Cell, ...] = field(default=(), init=False)
    executed_collisions: int = field(default=0, init=False)
    reason: Optional[str] = field(default=None, init=False)

    def __post_init__(self) -> None:
        n = len(self.config.robots)
        self.tracks = [RobotTrack() for _ in range(n)]
        self.arrival: list[Optional[int]] = [None] * n
        self.deadline = math.inf
        self.moved = [False] * n          # left its cell/settled state since the joint action
        self._active: set = set()         # incidents going on now (each reported when it begins)
        self._start_note: Optional[str] = None
        self.paused: dict[str, float] = {}  # why -> since when (graph clock)
        self.waiting_for: list[str] = []   # nodes the episode's start waits for (set by the node)
        self.paused_since = 0.0            # when the current pause began (the first reason)
        self.waiting_since: Optional[float] = None   # graph time the current wait (start, action) began
        self._stalled: set = set()       # stall keys already reported in this step
        self._stale: set = set()         # robots reported stale (until fresh again)
        # lifelong
        self.feed_goals: list[Optional[Cell]] = [None] * n   # task_manager's newest goals (None: no task)
        self.feed_tasks: list[Optional[str]] = [None] * n
        self.offline: dict[int, dict] = {}   # robot -> {"cause", "step", "cells"}
        self.held_out: set = set()           # robots a command took out (until a command lets them back)
        self.offline_events = 0
        self.started_at: Optional[float] = None   # graph time of state 0 (duration_s counts from it)
        self.last_now = 0.0
        self.idle_until: Optional[float] = None     # lifelong, an all-stay step: declared no later than this
        self.state_feed: tuple = ()                 # the goals and tasks the last state carried

    # -- input --------------------------------------------------------------------------------------
    def update_pose(self, index: int, x: float, y: float, t: float,
                    velocity: Optional[tuple[float, float]] = None) -> None:
        """One pose sample (metres, seconds). ``velocity`` (vx, vy) replaces the finite-difference estimate."""
        if not all(math.isfinite(v) for v in (x, y, t)):
            raise ValueError(f"robot {self.config.robots[index]}: pose is not finite ({x}, {y}, t={t})")
        tr = self.tracks[index]
        if tr.seen and not replaces(tr.t, t, self.max_pose_age_s):
            return  # out-of-order sample: keep the newer one
        if tr.seen and t < tr.t:  # the clock jumped back (a restarted clock source): start the track afresh
            tr.window.clear()
            tr.speed, tr.still_since, tr.at_rest = None, None, False
        if velocity is not None:
            tr.speed = math.hypot(*velocity)
        else:
            tr.speed = self._fit_speed(tr, x, y, t)
        rest_cell = tr.cell
        tr.x, tr.y, tr.t = x, y, t
        grid = self.config.grid
        tr.cell = grid.cell_at((x, y))
        cx, cy = grid.cell_centre(tr.cell)
        tr.dist = math.hypot(x - cx, y - cy)
        # A robot at rest stays at rest until it leaves the settle radius or clearly moves (REST_BREAK x
        # settle_speed): mocap noise of 2 mm lifts the fitted speed over settle_speed now and then (a few %
        # of samples), and a step needs every robot settled at one moment - at 64 robots one of them was
        # always inside such a blip, and the fleet never started.
        if tr.still_since is not None and t - tr.still_since >= self.settle_time - 1e-9:
            tr.at_rest = True
        still = tr.speed is not None and tr.speed < self.settle_speed and tr.dist <= self.settle_dist
        if not still:
            tr.still_since = None
            if tr.at_rest and (tr.dist > self.settle_dist or tr.cell != rest_cell
                               or tr.speed is None or tr.speed >= REST_BREAK * self.settle_speed):
                tr.at_rest = False
        elif tr.still_since is None:
            tr.still_since = t
        # Leaving the cell's settle radius (not a noisy speed blip) is what counts as having moved.
        if self.phase == MOVING and (tr.cell != self.positions[index] or tr.dist > self.settle_dist):
            self.moved[index] = True

    def _fit_speed(self, tr: RobotTrack, x: float, y: float, t: float) -> Optional[float]:
        w = tr.window
        w.append((t, x, y))
        while w and t - w[0][0] > self.speed_window + 1e-9:
            w.pop(0)
        if len(w) < 2 or t - w[0][0] < self.speed_window / 2 - 1e-9:
            return tr.speed if len(w) >= 2 and tr.speed is not None else None
        n = len(w)
        tm = sum(s[0] for s in w) / n
        xm = sum(s[1] for s in w) / n
        ym = sum(s[2] for s in w) / n
        stt = sum((s[0] - tm) ** 2 for s in w)
        vx = sum((s[0] - tm) * (s[1] - xm) for s in w) / stt
        vy = sum((s[0] - tm) * (s[2] - ym) for s in w) / stt
        return math.hypot(vx, vy)

    def fresh(self, index: int, now: float) -> bool:
        """The robot's newest pose is within max_pose_age_s of ``now`` (by its stamp, in the graph's clock):
        neither older nor, after the clock jumped back, ahead of it."""
        tr = self.tracks[index]
        return tr.seen and fresh(now, tr.t, self.max_pose_age_s)

    def settled_robot(self, index: int, now: float) -> bool:
        tr = self.tracks[index]
        still = tr.at_rest or (tr.still_since is not None and now - tr.still_since >= self.settle_time - 1e-9)
        return still and self.config.grid.in_bounds(tr.cell) and self.fresh(index, now)

    def settled(self, now: float) -> bool:
        """Every robot within settle_dist of a centre, slower than settle_speed, for settle_time."""
        return all(self.settled_robot(i, now) for i in range(len(self.tracks)))

    def snapped(self) -> tuple[Cell, ...]:
        return tuple(tr.cell for tr in self.tracks)

    def on_joint_action(self, payload: dict, now: float) -> tuple[list[dict], list[dict], Optional[str]]:
        """A validated mapf/joint_action. Returns (states, events, why it was dropped or None)."""
        if self.phase == DONE:
            return [], [], "the episode is finished"
        if payload["episode"] != self.episode or payload["step"] != self.step:
            return [], [], (f"joint action for episode {payload['episode']!r} step {payload['step']}, "
                            f"expected episode {self.episode!r} step {self.step}")
        if self.phase != WAITING_ACTION:
            return [], [], f"step {self.step} already has a joint action" if self.phase == MOVING else \
                "state 0 is not declared yet"
        if "state" in payload and payload["state"] != state_digest(self.positions):
            return [], [], (f"joint action of step {self.step} was computed for other cells than state "
                            f"{self.step}'s (a forged state?)")
        actions = payload["actions"]
        if len(actions) != len(self.tracks):
            return [], [], f"joint action has {len(actions)} actions for {len(self.tracks)} robots"
        if self.offline:
            actions = [0 if i in self.offline else a for i, a in enumerate(actions)]  # never moved: see the dispatcher
        nxt, _, _, _ = resolve_joint_action(self.config.grid, self.positions, actions)
        self.expected = tuple(nxt)
        if all(a == 0 for a in actions) and not self.lifelong:
            return self._declare(self.positions, now)  # nothing moves: the next state at once
        # Lifelong, nothing moving: the next state waits for news (task_manager's goals) or ``idle_step_s``.
        # Declared at once, an idle fleet would spin through empty steps, and two states published back to back
        # reach a depth-1 latched reader as one (the dispatcher then sees a step two ahead and holds).
        self.idle_until = now + self.idle_step_s if all(a == 0 for a in actions) else None
        self.phase = MOVING
        self.deadline = now + self.step_timeout_s
        self.waiting_since = now
        self._stalled = set()
        self.moved = [False] * len(self.tracks)
        return [], [], None

    # -- faults -------------------------------------------------------------------------------------
    def pause(self, why: str, now: float) -> list[dict]:
        """Hold the clock (a node is lost): no state is declared and the step's deadline stops running."""
        if self.phase == DONE or why in self.paused:
            return []
        first = not self.paused
        if first:
            self.paused_since = now
        self.paused[why] = now
        return [self.event("episode_paused", now, f"paused: {why}")] if first else []

    def resume(self, why: str, now: float) -> tuple[list[dict], list[dict]]:
        """Release one reason to pause; when none is left the clock runs again (deadlines shifted by the pause)."""
        if self.paused.pop(why, None) is None or self.paused or self.phase == DONE:
            return [], []
        since = self.paused_since
        took = now - since if 0 < since <= now else 0.0  # a pause before the graph's clock ran counts 0
        events = [self.event("episode_resumed", now, f"resumed after {took:.2f} s: {why} is over", value=took)]
        if self.deadline != math.inf:
            self.deadline += took
        if self.waiting_since is not None:
            self.waiting_since += took
        return [], events

    def fail(self, reason: str, detail: str, now: float, event: str = "info") -> list[dict]:
        """End the episode with a failure ``reason`` (an event ``event`` with ``detail`` first)."""
        if self.phase == DONE:
            return []
        events = [self.event(event, now, detail)]
        self._finish(reason, now, events)
        return events

    # -- lifelong -----------------------------------------------------------------------------------
    def _feed(self) -> tuple:
        return tuple(self.feed_goals), tuple(self.feed_tasks)

    def set_goals(self, goals: list[Optional[Cell]], tasks: list[Optional[str]]) -> None:
        """task_manager's goals (None: no task) and task ids, one per robot: carried by the next state declared."""
        n = len(self.tracks)
        if len(goals) != n or len(tasks) != n:
            raise ValueError(f"goals for {len(goals)} robots and tasks for {len(tasks)}, the fleet has {n}")
        self.feed_goals = [None if g is None else tuple(int(v) for v in g) for g in goals]
        self.feed_tasks = [None if t is None else str(t) for t in tasks]

    def command(self, index: int, command: str, now: float) -> list[dict]:
        """``mapf/fleet``: take a robot out (once its current step is done) or let it back in."""
        name = self.config.robots[index]
        if command == "offline":
            if index in self.held_out:
                return [self.event("info", now, f"{name} is already taken out by a command", robots=[name])]
            self.held_out.add(index)
            if index in self.offline or self.phase in (WAITING_START, DONE) or not self.positions:
                if index in self.offline:
                    self.offline[index]["cause"] = "command"
                return [self.event("info", now, f"{name} taken out by a command: it stays out until an 'online' "
                                   "command", robots=[name])]
            return [self.event("info", now, f"{name} is taken out by a command once its current step is done",
                               robots=[name])]
        if index not in self.held_out:
            return [self.event("info", now, f"{name} was not taken out by a command: nothing to do", robots=[name])]
        self.held_out.discard(index)
        return [self.event("info", now, f"{name} may rejoin: it does once settled on a free cell", robots=[name])]

    def stop(self, now: float) -> list[dict]:
        """The operator ends a lifelong run (SIGINT): a clean finish, reason ``stopped``."""
        events: list[dict] = []
        if self.phase != DONE:
            self.last_now = now
            self._finish("stopped", now, events)
        return events

    def blocked(self, now: float) -> list[Cell]:
        """Every cell an offline robot may be in: its cells when it went out, and where its fresh pose has it."""
        cells = []
        for i, rec in self.offline.items():
            cells.extend(tuple(c) for c in rec["cells"])
            tr = self.tracks[i]
            if tr.seen and self.fresh(i, now) and self.config.grid.in_bounds(tr.cell):
                cells.append(tr.cell)
        return blocked_cells(cells)

    def _recovering(self, now: float) -> list[str]:
        """Offline robots the dispatcher may bring to a cell centre: not taken out by a command, a fresh pose, in
        one of their own blocked cells, not settled (a robot stopped between two cells can never rejoin)."""
        out = []
        for i, rec in sorted(self.offline.items()):
            tr = self.tracks[i]
            if i in self.held_out or rec["cause"] == "command" or not self.fresh(i, now):
                continue
            if list(tr.cell) in rec["cells"] and not self.settled_robot(i, now):
                out.append(self.config.robots[i])
        return out

    def _go_offline(self, i: int, cause: str, now: float, why: str, cells: Optional[list] = None) -> list[dict]:
        if i in self.offline:
            return []
        name = self.config.robots[i]
        if cells is None:
            cells = [self.positions[i]] + ([self.expected[i]] if self.phase == MOVING and self.expected else [])
        cells = [c for c in blocked_cells(cells) if self.config.grid.in_bounds(c)]
        self.offline[i] = {"cause": cause, "step": self.step, "cells": [list(c) for c in cells]}
        self.offline_events += 1
        self._stale.discard(i)
        return [{**self.event("robot_offline", now, f"{name} offline ({why}): stopped; cells "
                              f"{', '.join(str(list(c)) for c in cells)} blocked, its task back to the pool",
                              robots=[name]),
                 "robot": name, "cause": cause, "cells": [list(c) for c in cells]}]

    def _stale_offline(self, now: float) -> list[dict]:
        events = []
        for i, tr in enumerate(self.tracks):
            if i not in self.offline and tr.seen and now - tr.t > self.offline_after_s:
                events.extend(self._go_offline(i, "stale", now, f"its mocap pose is {describe_age(now, tr.t)}, "
                                               f"offline_after_s {self.offline_after_s}"))
        return events

    def _out_of_time(self, now: float) -> Optional[str]:
        if self.max_steps and self.step >= self.max_steps:
            return "steps"
        if self.duration_s and self.started_at is not None and now - self.started_at >= self.duration_s:
            return "duration"
        return None

    def _offline_changes(self, cells: tuple, now: float) -> tuple[tuple, list[dict]]:
        """At a declaration: robots a command took out leave (on the cell they settled on), offline robots that
        may come back and stand settled on a free cell nobody holds rejoin there."""
        events: list[dict] = []
        cells = list(cells)
        for i in sorted(self.held_out):
            if i not in self.offline:
                events.extend(self._go_offline(i, "command", now, "a mapf/fleet command", cells=[cells[i]]))
        for i in sorted(self.offline):
            rec, tr, name = self.offline[i], self.tracks[i], self.config.robots[i]
            if i in self.held_out or not self.settled_robot(i, now):
                continue
            here = tr.cell
            others = {tuple(c) for j, c in enumerate(cells) if j != i}
            others |= {tuple(c) for j, r in self.offline.items() if j != i for c in r["cells"]}
            if not self.config.grid.is_free(here) or here in others:
                continue
            del self.offline[i]
            cells[i] = here
            events.append({**self.event("robot_online", now, f"{name} is back on {list(here)} (offline since step "
                                        f"{rec['step']}, {rec['cause']}): it rejoins the fleet", robots=[name]),
                           "robot": name, "cells": [list(here)]})
        return tuple(cells), events

    # -- clock --------------------------------------------------------------------------------------
    def tick(self, now: float) -> tuple[list[dict], list[dict]]:
        """Check the fleet at time ``now``; returns (state payloads, event payloads) to publish."""
        states: list[dict] = []
        events: list[dict] = []
        n = len(self.tracks)
        if self.phase == DONE:
            return states, events
        self.last_now = now
        if self.waiting_since is None:
            self.waiting_since = now
        events.extend(self._staleness(now))
        if not all(tr.seen for tr in self.tracks):
            missing = [self.config.robots[i] for i in range(n) if not self.tracks[i].seen]
            if now - self.waiting_since > self.start_timeout_s and "missing" not in self._stalled:
                self._stalled.add("missing")
                events.append(self.event("stall", now, f"no mocap pose of {', '.join(missing)} "
                                         f"{now - self.waiting_since:.1f} s after start-up", robots=missing,
                                         value=now - self.waiting_since))
            return states, events
        if self.phase == WAITING_START:
            if self.paused or self.waiting_for:
                return states, events
            if not self.settled(now):
                if now - self.waiting_since > self.start_timeout_s and "start" not in self._stalled:
                    self._stalled.add("start")
                    late = [i for i in range(n) if not self.settled_robot(i, now)]
                    events.append(self.event("stall", now, "not settled on a cell "
                                             f"{now - self.waiting_since:.1f} s after start-up: "
                                             + "; ".join(self._why_unsettled(i, now) for i in late),
                                             robots=[self.config.robots[i] for i in late],
                                             value=now - self.waiting_since))
                return states, events
            cells = self.snapped()
            wrong = [f"{self.config.robots[i]} is on {list(cells[i])}, not its start {list(self.config.starts[i])}"
                     for i in range(n) if cells[i] != self.config.starts[i]]
            if wrong:
                note = "; ".join(wrong)
                if note != self._start_note:  # say it once per change, not at the check rate
                    self._start_note = note
                    events.append(self.event("info", now, f"waiting for the start cells: {note}"))
                return states, events
            self.positions = cells
            self.expected = cells
            self.started_at = now
            self.arrival = [0 if p == g else None for p, g in zip(cells, self.goals())]
            self.waiting_since, self._stalled = now, set()
            events.append(self.event("episode_start", now, f"{n} robots on their start cells"))
            states.append(self.state(now))
            if self._done():
                self._finish("all_at_goal", now, events)
            else:
                self.phase = WAITING_ACTION
            return states, events
        events.extend(self._incidents(now))
        if self.phase == DONE:
            return states, events
        if self.paused:
            return states, events
        if self.lifelong:
            events.extend(self._stale_offline(now))
            if self.phase == WAITING_ACTION and self._out_of_time(now):
                self._finish(self._out_of_time(now), now, events)
                return states, events
        if self.phase == WAITING_ACTION and now - self.waiting_since > self.action_timeout_s:
            events.extend(self.fail("action_timeout", f"no joint action for step {self.step} "
                                    f"{now - self.waiting_since:.1f} s after its state (action_timeout_s "
                                    f"{self.action_timeout_s})", now, event="stall"))
            return states, events
        if self.phase == MOVING:
            ready = [i in self.offline or (self.settled_robot(i, now)
                                           and (self.tracks[i].cell == self.expected[i] or self.moved[i]))
                     for i in range(n)]
            if not all(ready) and self.lifelong and now > self.deadline:
                # One robot that does not arrive holds nobody: it goes offline, the others' step is declared.
                for i in [i for i in range(n) if not ready[i]]:
                    events.extend(self._go_offline(i, "stuck", now, f"not settled on a cell {self.step_timeout_s} s "
                                                   f"after the joint action of step {self.step}: "
                                                   + self._why_unsettled(i, now)))
                ready = [True] * n
            if all(ready) and self.idle_until is not None and now < self.idle_until \
                    and self._feed() == self.state_feed and not (self.held_out - set(self.offline)):
                pass   # an idle step: nothing new to plan for yet
            elif all(ready):
                s, e, _ = self._declare(self.snapped(), now)
                states.extend(s)
                events.extend(e)
            elif now > self.deadline:
                late = [i for i in range(n) if not ready[i]]
                events.append(self.event("robot_timeout", now, f"not settled on a cell {self.step_timeout_s} s "
                                         f"after the joint action of step {self.step}: "
                                         + "; ".join(self._why_unsettled(i, now) for i in late),
                                         robots=[self.config.robots[i] for i in late], value=self.step_timeout_s))
                self._finish("robot_timeout", now, events)
            elif now - self.waiting_since > self.step_timeout_s / 2 and "settle" not in self._stalled:
                self._stalled.add("settle")
                late = [i for i in range(n) if not ready[i]]
                events.append(self.event("stall", now, f"not settled {now - self.waiting_since:.1f} s after the "
                                         f"joint action of step {self.step}: "
                                         + "; ".join(self._why_unsettled(i, now) for i in late),
                                         robots=[self.config.robots[i] for i in late],
                                         value=now - self.waiting_since))
        return states, events

    def _why_unsettled(self, i: int, now: float) -> str:
        """One robot's figures: pose age, distance to the nearest centre, speed (what keeps it from settling)."""
        tr, name = self.tracks[i], self.config.robots[i]
        if not tr.seen:
            return f"{name}: no pose"
        parts = []
        if not self.fresh(i, now):
            parts.append(f"pose {describe_age(now, tr.t)}, max_pose_age_s {self.max_pose_age_s}")
        if tr.dist > self.settle_dist:
            parts.append(f"{tr.dist:.3f} m from the centre of {list(tr.cell)} > settle_dist {self.settle_dist}")
        if tr.speed is None or tr.speed >= self.settle_speed:
            parts.append("speed unknown" if tr.speed is None else
                         f"speed {tr.speed:.3f} m/s >= settle_speed {self.settle_speed}")
        if self.phase == MOVING and tr.cell != self.expected[i] and not self.moved[i]:
            parts.append(f"still on {list(tr.cell)}, expected {list(self.expected[i])}")
        return f"{name}: " + (", ".join(parts) or "settling")

    def _staleness(self, now: float) -> list[dict]:
        """One ``stale`` event when a robot's newest pose becomes older than max_pose_age_s."""
        events = []
        for i, tr in enumerate(self.tracks):
            if not tr.seen:
                continue
            if not self.fresh(i, now):
                if i not in self._stale:
                    self._stale.add(i)
                    events.append(self.event("stale", now, f"mocap of {self.config.robots[i]} is "
                                             f"{describe_age(now, tr.t)} (max_pose_age_s {self.max_pose_age_s}): "
                                             "not settled on it",
                                             robots=[self.config.robots[i]], value=now - tr.t))
            else:
                self._stale.discard(i)
        return events

    # -- internals ----------------------------------------------------------------------------------
    def _incidents(self, now: float, home: Optional[Sequence[Cell]] = None) -> list[dict]:
        """Executed collisions and off-map robots seen in the poses, each reported once while it lasts. A robot is
        displaced when it is more than a cell from its cell in ``home`` (default: the state's cells)."""
        grid, names, n = self.config.grid, self.config.robots, len(self.tracks)
        homes = self.positions if home is None else home
        found: dict[tuple, tuple[str, str]] = {}
        for i in range(n):
            tr = self.tracks[i]
            beyond = self.config.outside_geofence(tr.x, tr.y)
            if beyond > 0:
                found[("geofence", i)] = ("geofence", f"{names[i]} is at ({tr.x:.3f}, {tr.y:.3f}) m, "
                                          f"{beyond:.3f} m beyond the geofence (map + {self.config.geofence_margin} m)")
            elif not grid.in_bounds(tr.cell):
                found[("offmap", i)] = ("info", f"{names[i]} is off the map at ({tr.x:.3f}, {tr.y:.3f}) m")
            if homes and self.phase in (WAITING_ACTION, MOVING) and self.fresh(i, now) and i not in self.offline:
                cell = homes[i]
                far = abs(tr.cell[0] - cell[0]) + abs(tr.cell[1] - cell[1])
                if far > 1:
                    found[("displaced", i)] = ("robot_displaced", f"{names[i]} is on {list(tr.cell)}, {far} cells "
                                               f"from {list(cell)} where step {self.step} has it")
            if grid.in_bounds(tr.cell) and not grid.is_free(tr.cell):
                found[("obstacle", i)] = ("collision", f"{names[i]} is on the obstacle cell {list(tr.cell)}")
            for j in range(i + 1, n):
                # Distance, not cells, while moving: a robot following another into the cell it leaves is
                # legal MAPF and briefly puts both centres in one cell a whole cell apart.
                o = self.tracks[j]
                # Only poses of one moment meet: after the clock jumped back, one robot's pre-restart pose
                # beside another's new one is no contact.
                if not (self.fresh(i, now) and self.fresh(j, now) and abs(tr.t - o.t) <= self.max_pose_age_s):
                    continue
                d = math.hypot(tr.x - o.x, tr.y - o.y)
                if d < self.collision_dist:
                    where = f" in one cell {list(tr.cell)}" if tr.cell == o.cell else ""
                    found[("pair", i, j)] = ("collision", f"{names[i]} and {names[j]} are {d:.3f} m apart{where}")
        events = []
        failure = None
        for key, (name, detail) in found.items():
            if key not in self._active:  # a contact counts once, when it begins
                if name == "collision":
                    self.executed_collisions += 1
                    if self.stop_on_collision and self.phase != WAITING_START:
                        failure = failure or "collision"
                if name == "geofence" or (name == "robot_displaced" and not self.lifelong):
                    failure = failure or name
                events.append(self.event(name, now, detail))
                if name == "robot_displaced" and self.lifelong:
                    # One robot off its cells (pushed, overshot, carried) is that robot's fault, not the fleet's.
                    i = key[1]
                    events.extend(self._go_offline(i, "displaced", now, detail, cells=[
                        homes[i], self.tracks[i].cell] + ([self.expected[i]] if self.phase == MOVING else [])))
        self._active = set(found)
        if failure is not None and self.phase != DONE:
            self._finish(failure, now, events)
        return events

    def _declare(self, cells: tuple[Cell, ...], now: float) -> tuple[list[dict], list[dict], None]:
        """Declare state k+1 at ``cells``: arrivals as in MAPFEnv.step, swaps, end of the episode."""
        events = []
        prev, names = self.positions, self.config.robots
        if self.lifelong and self.offline:
            # An offline robot stays where the state had it (its true place is in ``blocked``); its cells take no
            # part in the cell checks below (the distance check still sees its pose).
            cells = tuple(prev[i] if i in self.offline else c for i, c in enumerate(cells))
        for i in range(len(cells)):
            if i in self.offline:
                continue
            for j in range(i + 1, len(cells)):
                if j in self.offline:
                    continue
                if cells[i] == cells[j] and ("pair", i, j) not in self._active:  # not already counted by distance
                    self.executed_collisions += 1
                    events.append(self.event("collision", now, f"{names[i]} and {names[j]} settled in one cell "
                                             f"{list(cells[i])}"))
                if cells[i] != prev[i] and cells[i] == prev[j] and cells[j] == prev[i]:
                    self.executed_collisions += 1
                    events.append(self.event("collision", now, f"{names[i]} and {names[j]} swapped cells"))
        deviated = [f"{names[i]} on {list(cells[i])} instead of {list(self.expected[i])}"
                    for i in range(len(cells)) if cells[i] != self.expected[i] and i not in self.offline]
        if deviated:
            events.append(self.event("info", now, "robots settled off their expected cells: " + "; ".join(deviated)))
        self.step += 1
        if self.lifelong:
            cells, more = self._offline_changes(cells, now)
            events.extend(more)
        self.positions = cells
        for i, (p, g) in enumerate(zip(cells, self.goals())):
            if p != g:
                self.arrival[i] = None
            elif self.arrival[i] is None:
                self.arrival[i] = self.step
        self.deadline = math.inf
        self.waiting_since, self._stalled = now, set()
        states = [self.state(now)]
        events.append(self.event("step", now, f"state {self.step} declared"))
        if self.stop_on_collision and self.executed_collisions:
            self._finish("collision", now, events)
        elif self.lifelong and self._out_of_time(now):
            self._finish(self._out_of_time(now), now, events)
        elif self._done():
            self._finish("all_at_goal" if self._all_at_goal() else "t_max", now, events)
        else:
            self.phase = WAITING_ACTION
        if self.phase == DONE:
            states[0]["done"] = True
        return states, events, None

    def _all_at_goal(self) -> bool:
        return all(a is not None for a in self.arrival)

    def _done(self) -> bool:
        if self.lifelong:
            return bool(self.max_steps) and self.step >= self.max_steps
        return self._all_at_goal() or self.step >= self.config.t_max

    def _finish(self, reason: str, now: float, events: list[dict]) -> None:
        self.phase, self.reason = DONE, reason
        self.last_now = now
        events.append(self.event("episode_finish", now, f"finished: {reason}", metrics=self.metrics()))

    def metrics(self) -> dict:
        t_max = self._t_max()
        m = episode_metrics(self.arrival, self.step, max(t_max, self.step, 1))
        ok = self.reason in CLEAN_REASONS and self.executed_collisions == 0
        out = {"success_rate": m.success_rate, "average_step": m.average_step, "csr": m.csr, "soc": m.soc,
               "makespan": m.makespan, "steps": m.steps, "t_max": t_max,
               "executed_collisions": self.executed_collisions, "reason": self.reason, "ok": ok}
        if self.lifelong:
            # success_rate, csr: robots on their current goal at the end (a lifelong run has no final goals).
            out.update(mode="lifelong", offline_events=self.offline_events,
                       offline=[self.config.robots[i] for i in sorted(self.offline)],
                       graph_seconds=(self.last_now - self.started_at) if self.started_at is not None else 0.0)
        return out

    @property
    def done(self) -> bool:
        return self.phase == DONE

    def _t_max(self) -> int:
        if self.lifelong:
            return self.max_steps or LIFELONG_T_MAX
        return self.config.t_max

    def goals(self) -> list[Cell]:
        """Each robot's goal in the states: the params' in an episode; lifelong, its task's errand or its cell."""
        if not self.lifelong:
            return list(self.config.goals)
        pos = self.positions or self.config.starts
        return [tuple(pos[i]) if (g is None or i in self.offline) else tuple(g)
                for i, g in enumerate(self.feed_goals)]

    def state(self, now: float) -> dict:
        out = {"episode": self.episode, **({"fleet": self.fleet_id} if self.fleet_id else {}),
               "step": self.step, "stamp": float(now),
               "robots": list(self.config.robots), "positions": [list(c) for c in self.positions],
               "goals": [list(g) for g in self.goals()], "t_max": self._t_max(),
               "done": self.phase == DONE or self._done()}
        if self.lifelong:
            self.state_feed = self._feed()
            out.update(mode="lifelong", tasks=[None if i in self.offline else t for i, t in enumerate(self.feed_tasks)],
                       offline=[self.config.robots[i] for i in sorted(self.offline)],
                       blocked=[list(c) for c in self.blocked(now)], recover=self._recovering(now))
        return out

    def event(self, name: str, now: float, detail: str = "", metrics: Optional[dict] = None,
              robots: Optional[list[str]] = None, value: Optional[float] = None) -> dict:
        out = {"event": name, "episode": self.episode, "step": self.step, "stamp": float(now), "source": self.source}
        if self.fleet_id:
            out["fleet"] = self.fleet_id
        if detail:
            out["detail"] = detail
        if metrics is not None:
            out["metrics"] = metrics
        if robots:
            out["robots"] = list(robots)
        if value is not None and math.isfinite(value):
            out["value"] = float(value)
        return out

    # -- journal ------------------------------------------------------------------------------------
    def snapshot(self) -> dict:
        """What a restarted grid_state needs to go on with this episode (JSON-ready)."""
        return {"fleet": self.fleet_id, "episode": self.episode, "phase": self.phase, "step": self.step,
                "positions": [list(c) for c in self.positions], "expected": [list(c) for c in self.expected],
                "arrival": list(self.arrival), "executed_collisions": self.executed_collisions,
                "reason": self.reason, "metrics": self.metrics() if self.positions else None,
                **({"lifelong": {"offline": {str(i): r for i, r in self.offline.items()},
                                 "held_out": sorted(self.held_out), "offline_events": self.offline_events,
                                 "goals": [None if g is None else list(g) for g in self.feed_goals],
                                 "tasks": list(self.feed_tasks), "started_at": self.started_at}}
                   if self.lifelong else {})}

    def restore(self, snap: dict, now: float) -> None:
        """Go on with a journalled episode: its step, cells and counts; deadlines start again from ``now``."""
        self.episode, self.step = snap["episode"], int(snap["step"])
        self.positions = tuple(tuple(c) for c in snap["positions"])
        self.expected = tuple(tuple(c) for c in snap["expected"]) or self.positions
        self.arrival = list(snap["arrival"])
        self.executed_collisions = int(snap["executed_collisions"])
        self.phase = snap["phase"] if snap["phase"] in (WAITING_ACTION, MOVING) else WAITING_ACTION
        self.waiting_since, self._stalled = now, set()
        self.moved = [False] * len(self.tracks)
        self.deadline = now + self.step_timeout_s if self.phase == MOVING else math.inf
        life = snap.get("lifelong")
        if self.lifelong and life:
            self.offline = {int(i): r for i, r in life["offline"].items()}
            self.held_out = set(life["held_out"])
            self.offline_events = int(life["offline_events"])
            self.set_goals(life["goals"], life["tasks"])
            self.started_at = life["started_at"]

