"""The step clock of ``execution: tpg`` (no ROS here): the fleet executes a planner's window as a temporal plan
graph (core/tpg.py), each robot at its own pace, instead of one joint action at a time.

What changes against the lockstep clock (core/step_clock.py, whose pose tracking, staleness, collisions,
geofence, pauses, offline robots and journal it keeps):

- A *state* is a window request. State k carries ``execution: "tpg"`` and ``window`` (the plan steps wanted);
  a planner answers with ``mapf/window``: one path per robot from the state's cells (``on_window`` checks it:
  its episode, step and cells, one cell at most per plan step, free cells, no vertex or swap conflict).
- The window becomes a temporal plan graph. A robot moves on to its next cell (it gets a *target*) as soon as it
  has reached its current one and every earlier visit of that next cell by another robot has ended; it
  reaches the target when it settles there (settle_dist, settle_speed, settle_time, a fresh pose). A visit
  ends when the robot's body has left the cell: its fresh pose in the next cell, ``cell_size / 2 +
  footprint_m`` or more from the centre it left (the next robot may drive in while it finishes its move; at
  worst, held there, it stands that far from the cell's centre). Nobody waits for the fleet.
- ``progress`` is the per-robot state the dispatcher drives by (``mapf/progress``): each robot's cell, its
  target (None: it holds), its progress in the window, the stamp of its last arrival and whom it waits for.
- The next window is asked for when half the window's moves are done, when every robot is at the end of its
  window, and (lifelong) when task_manager's goals change or a robot goes offline or comes back. While a
  request is open no new move starts (the moves under way go on); the new window's graph starts from where
  every robot is committed to be: a robot still moving keeps its move as the graph's first one (its cell is
  free for the others only once it has arrived).
- The episode ends when every robot stands on its goal (``all_at_goal``) or ``t_max * step_time_s`` graph
  seconds after the start (``t_max``); lifelong as in lockstep (``steps`` counts states, i.e. windows).
  Metrics add ``makespan_s`` / ``soc_s`` (graph seconds from the start to each robot's last arrival on its
  goal), ``moves`` (cells entered), ``windows``, ``tpg_waits`` (moves that had to wait for another robot) and
  ``rotations`` (rotation groups moved together); ``soc`` / ``makespan`` count each robot's own moves until it
  last reached its goal, and success and ``average_step`` are judged on graph time.
- A window that takes every robot to its goal is followed by another only if it stalls (or, lifelong, the goals
  change or a robot goes offline); otherwise the next one is asked for once ``remake_share`` of its moves are done.
- One-shot: a robot held on its way (its move older than ``pin_after_s``, its cell not left) that others wait for
  is *pinned*: the next window is asked for with it and its cells in ``pinned``, and the planners route the others
  round it (planners/window.plan_around) in every window until it has left its cell; then it rejoins. Counted in
  ``pins``.
- A move not done within ``step_timeout_s`` is a ``robot_timeout`` (lifelong: that robot goes offline, stuck).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

from .env import episode_metrics
from .grid import Cell
from .errors import PlanError
from .messages import state_digest
from .offline import rotating
from .step_clock import DONE, MOVING, WAITING_ACTION, StepClock
from .tpg import TemporalPlanGraph

WINDOW_TOPIC = "mapf/window"       # planner -> grid_state: the message of mapf/plan's schema, acted on
PROGRESS_TOPIC = "mapf/progress"   # grid_state -> dispatcher: every robot's place in the window


def rotation_in(paths: Sequence[Sequence[Cell]]) -> str:
    """The first plan step at which robots move round a cycle ('' none): under execution tpg each of them would
    drive into an occupied cell (the planner nodes wait them out: core/offline.shield_window)."""
    horizon = max((len(p) for p in paths), default=0)
    at = lambda i, t: tuple(paths[i][min(t, len(paths[i]) - 1)])  # noqa: E731
    for t in range(1, horizon):
        cycle = rotating([at(i, t - 1) for i in range(len(paths))], [at(i, t) for i in range(len(paths))])
        if cycle:
            return f"step {t}: robots {sorted(cycle)} move round a cycle"
    return ""


def check_window(grid, positions: Sequence[Cell], paths: Sequence[Sequence[Cell]]) -> str:
    """Why ``paths`` cannot be executed from ``positions`` ('' when they can): one path per robot starting on
    its cell, free cells, at most one cell per plan step, no two robots in one cell or swapping at any step."""
    n = len(positions)
    if len(paths) != n:
        return f"{len(paths)} paths for {n} robots"
    for i, path in enumerate(paths):
        if not path:
            return f"path {i} is empty"
        if tuple(path[0]) != tuple(positions[i]):
            return f"path {i} starts on {list(path[0])}, the robot is on {list(positions[i])}"
        for t, c in enumerate(path):
            if not grid.is_free(tuple(c)):
                return f"path {i} step {t}: {list(c)} is not a free cell"
            if t and abs(c[0] - path[t - 1][0]) + abs(c[1] - path[t - 1][1]) > 1:
                return f"path {i} step {t}: {list(path[t - 1])} -> {list(c)} is more than one cell"
    horizon = max(len(p) for p in paths)
    at = lambda i, t: tuple(paths[i][min(t, len(paths[i]) - 1)])  # noqa: E731
    for t in range(horizon):
        seen: dict = {}
        for i in range(n):
            c = at(i, t)
            if c in seen:
                return f"step {t}: robots {seen[c]} and {i} both on {list(c)}"
            seen[c] = i
        if t:
            before = {at(i, t - 1): i for i in range(n)}
            for i in range(n):
                j = before.get(at(i, t))
                if j is not None and j != i and at(j, t) == at(i, t - 1) and at(i, t) != at(i, t - 1):
                    return f"step {t}: robots {i} and {j} swap {list(at(i, t - 1))} <-> {list(at(i, t))}"
    return ""


@dataclass
class TpgClock(StepClock):
    window: int = 16                 # plan steps a window request asks for
    remake_share: float = 0.5        # the next window is asked for once this share of the moves is done
    step_time_s: float = 4.0         # one-shot: the episode ends t_max * step_time_s graph seconds after state 0
    footprint_m: float = 0.2         # the robot's radius: its cell is free once its centre is this far beyond it
    # A robot this long on one move that others wait for is routed round (0: never, the default: every pin is a
    # window request, and no robot starts a move while one is open; at 128 robots with delays a pin came every
    # second, each a LaCAM* search round the pinned robots, and the fleet mostly stood: a move timed out).
    pin_after_s: float = 0.0

    tpg: Optional[TemporalPlanGraph] = field(default=None, init=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        n = len(self.config.robots)
        self.cells: list[Cell] = []                       # where each robot is committed to be (its last arrival)
        self.targets: list[Optional[Cell]] = [None] * n   # the cell each robot is driving to now
        self.move_started = [0.0] * n                     # graph time each robot's move began
        self.released = [True] * n                        # its move's source cell is free (its body left it)
        self.arrived_at = [0.0] * n                       # graph time of each robot's last arrival
        self.goal_time: list[Optional[float]] = [None] * n   # graph time it last reached its goal (None: off it)
        self.requested = True                             # a window request is open (no move starts)
        self.moves = self.waits = self.rotations = 0
        self.windows = 0
        self.progress_seq = 0
        self.progress_dirty = False
        self.waited: set = set()                          # robots whose next move had to wait (counted once)
        self.request_offline: frozenset = frozenset()     # the robots offline when the open window was asked for
        self.window_complete = False                      # the window takes every robot to its goal
        self.pinned: dict[int, list] = {}                 # robots held on their way and their cells, until they go on
        self.pins = 0
        self.windows_refused = 0
        self.off_track: set = set()                       # robots reported off their cells (once, until back)
        self._committed_seen: list = []                   # (cell, target) per robot at the last check
        self.goal_moves: list[Optional[int]] = [None] * n  # moves a robot had made when it last reached its goal
        self.robot_moves = [0] * n                        # moves each robot has made
        # Overhead per move: graph seconds a robot with somewhere to go stood without a target while no other robot
        # held it (waiting for a window, for a tick): from then until its next move began.
        self.idle_since: list[Optional[float]] = [None] * n
        self.idle_acc = [0.0] * n                         # idle time since its last move began, before idle_since
        self.idle_s: list[float] = []                     # one sample per move started

    # -- windows ------------------------------------------------------------------------------------
    def on_joint_action(self, payload: dict, now: float):
        return [], [], "execution is tpg: the planner answers with mapf/window, not a joint action"

    def on_window(self, payload: dict, now: float) -> tuple[list[dict], list[dict], list[dict], Optional[str]]:
        """A validated mapf/window. Returns (state payloads, progress payloads, events, why it was dropped or
        None). A window of the open request that cannot run is refused, and the next request goes out."""
        if self.phase == DONE:
            return [], [], [], "the episode is finished"
        if payload["episode"] != self.episode or payload["step"] != self.step:
            return [], [], [], (f"window for episode {payload['episode']!r} step {payload['step']}, expected "
                                f"episode {self.episode!r} step {self.step}")
        if not self.requested:
            return [], [], [], f"step {self.step} already has its window"
        if "state" in payload and payload["state"] != state_digest(self.positions):
            return [], [], [], f"window of step {self.step} was planned for other cells than state {self.step}'s"
        paths = [[tuple(c) for c in p] for p in payload["paths"]]
        if self.offline:
            paths = [[self.positions[i]] if i in self.offline else p for i, p in enumerate(paths)]
        why = check_window(self.config.grid, self.positions, paths) or rotation_in(paths)
        if not why and self.lifelong and self.offline:
            # Nobody is driven into a cell an offline robot may be in (the planner nodes shield their windows:
            # core/offline.shield_window).
            blocked = set(self.blocked(now))
            why = next((f"path {i} enters {list(c)}, blocked (an offline robot may be there)" for i, p in
                        enumerate(paths) if i not in self.offline for c in p[1:] if c in blocked), "")
        if why:
            return self._refuse_window(now, why)
        # A robot still moving keeps its move as the graph's first: its path starts where it comes from, and
        # everybody else's is one plan step later (its first cell twice) so that the plan's order holds.
        graph_paths = []
        for i, p in enumerate(paths):
            if self.targets[i] is not None and not self.released[i]:
                graph_paths.append([self.cells[i]] + p)
            else:
                graph_paths.append([p[0]] + p)
        try:
            tpg = TemporalPlanGraph.from_paths(graph_paths)
        except PlanError as exc:
            return self._refuse_window(now, f"its graph from where the robots are committed to be: {exc}")
        self.tpg = tpg
        goals = self.goals()
        # A window that takes every robot to its goal needs no successor at half-time (only if it stalls).
        self.window_complete = all(tuple(p[-1]) == tuple(goals[i]) for i, p in enumerate(paths)
                                   if i not in self.offline)
        self.requested = False
        self.windows += 1
        self.phase = MOVING
        self.waiting_since = now
        events = self._start_moves(now)
        return [], [self.progress(now)], events, None

    def _refuse_window(self, now: float, why: str) -> tuple[list[dict], list[dict], list[dict], str]:
        """A window that cannot run is dropped, and the next is asked for at once (the planner answers a state
        once: the request would stay open until action_timeout_s)."""
        self.windows_refused += 1
        detail = f"window of step {self.step}: {why}"
        states, events = self._request(now, f"the window of step {self.step} was refused")
        events.insert(0, self.event("info", now, f"refused the {detail}"))
        return states, [self.progress(now)], events, detail

    def _request(self, now: float, why: str) -> tuple[list[dict], list[dict]]:
        """Ask for the next window: state k+1 at the cells every robot is committed to."""
        events: list[dict] = []
        cells = tuple(t if t is not None else c for t, c in zip(self.targets, self.cells))
        self.step += 1
        if self.lifelong:
            moving = [i for i, t in enumerate(self.targets) if t is not None]
            was_offline = set(self.offline)
            cells, more = self._offline_changes(cells, now, moving)
            events.extend(more)
            for i in was_offline - set(self.offline):
                # Back online where it stands: that is now where it is committed to be.
                self.cells[i], self.targets[i], self.released[i] = tuple(cells[i]), None, True
                self.off_track.discard(i)
                if self._committed_seen:
                    self._committed_seen[i] = (tuple(cells[i]), None)
        self.positions = cells
        self.expected = cells
        self.request_offline = frozenset(self.offline)
        self.requested = True
        self.waiting_since, self._stalled = now, set()
        events.append(self.event("step", now, f"state {self.step} declared (window request: {why})"))
        state = self.state(now)
        if self.lifelong and self._out_of_time(now):
            self._finish(self._out_of_time(now), now, events)
            state["done"] = True
        return [state], events

    def _offline_changes(self, cells: tuple, now: float, moving: Sequence[int] = ()):
        # A robot moving now neither leaves nor rejoins before it arrives.
        held, self.held_out = self.held_out, {i for i in self.held_out if i not in moving}
        try:
            return super()._offline_changes(cells, now)
        finally:
            self.held_out = held | self.held_out

    def _go_offline(self, i: int, cause: str, now: float, why: str, cells: Optional[list] = None) -> list[dict]:
        """Offline in the middle of a window: its cells are where it was committed to be and where it was going;
        it has no target any more (nobody waits for it: the next window is asked for)."""
        if cells is None and self.cells:
            cells = [self.cells[i]] + ([self.targets[i]] if self.targets[i] is not None else [])
        events = super()._go_offline(i, cause, now, why, cells)
        self.pinned.pop(i, None)   # offline: its cells are blocked instead
        if self.cells:
            self.targets[i] = None
            self.progress_dirty = True
        return events

    # -- the state ----------------------------------------------------------------------------------
    def state(self, now: float) -> dict:
        out = super().state(now)
        out.update(execution="tpg", window=self.window)
        if self.pinned:
            out["pinned"] = [{"robot": self.config.robots[i], "cells": [list(c) for c in cells]}
                             for i, cells in sorted(self.pinned.items())]
        return out

    def progress(self, now: float) -> dict:
        """Every robot's place in the window: what the dispatcher drives by (``mapf/progress``)."""
        self.progress_seq += 1
        self.progress_dirty = False
        n = len(self.config.robots)
        tpg = self.tpg
        waits = [[self.config.robots[j] for j in tpg.blockers(i)] if tpg is not None and self.targets[i] is None
                 else [] for i in range(n)]
        out = {"episode": self.episode, **({"fleet": self.fleet_id} if self.fleet_id else {}),
               "step": self.step, "seq": self.progress_seq, "stamp": float(now), "robots": list(self.config.robots),
               "cells": [list(c) for c in self.cells],
               "targets": [None if t is None else list(t) for t in self.targets],
               "progress": [tpg.progress[i] if tpg is not None else 0 for i in range(n)],
               "arrived": [float(a) for a in self.arrived_at], "waiting_for": waits,
               "done": self.phase == DONE}
        if self.lifelong:
            out["offline"] = [self.config.robots[i] for i in sorted(self.offline)]
        return out

    # -- execution ----------------------------------------------------------------------------------
    def _start_moves(self, now: float) -> list[dict]:
        """Give a target to every robot (or rotation group) the graph lets move now."""
        if self.tpg is None or self.requested or self.phase != MOVING or self.paused:
            return []
        started = False
        for group in self.tpg.ready_groups():
            if any(self.targets[i] is not None or i in self.offline for i in group):
                continue
            for i in group:
                self.targets[i] = self.tpg.next_cell(i)
                self.released[i] = False
                self.move_started[i] = now
                self.waited.discard(i)
                since, self.idle_since[i] = self.idle_since[i], None
                self.idle_s.append(self.idle_acc[i] + (0.0 if since is None else now - since))
                self.idle_acc[i] = 0.0
            if len(group) > 1:
                self.rotations += 1
            started = True
        for i in range(len(self.config.robots)):
            if self.targets[i] is None and i not in self.waited and self.tpg.next_cell(i) is not None \
                    and self.tpg.blockers(i):
                self.waited.add(i)
                self.waits += 1
        if started:
            self.progress_dirty = True
        return []

    def _arrivals(self, now: float) -> list[dict]:
        events: list[dict] = []
        goals = self.goals()
        grid = self.config.grid
        release = 0.5 * grid.cell_size + self.footprint_m
        for i, tr in enumerate(self.tracks):
            # A robot's pose is on the cell it is committed to or on the one it drives to; anything else is news.
            if i in self.offline or not self.fresh(i, now):
                continue
            if tr.cell != tuple(self.cells[i]) and tr.cell != self.targets[i]:
                if i in self.off_track:
                    continue
                self.off_track.add(i)
                events.append(self.event("info", now, f"{self.config.robots[i]} is on {list(tr.cell)}: committed "
                                         f"to {list(self.cells[i])}, target {self.targets[i]}, released "
                                         f"{self.released[i]}, window progress "
                                         f"{self.tpg.progress[i] if self.tpg else None} of "
                                         f"{self.tpg.visits[i][:6] if self.tpg else None}",
                                         robots=[self.config.robots[i]]))
            elif i in self.off_track:
                self.off_track.discard(i)
        for i, target in enumerate(self.targets):
            if target is None or i in self.offline:
                continue
            tr = self.tracks[i]
            if not self.released[i] and self.fresh(i, now):
                # Its body has left the cell it comes from: that cell is free for the others (the graph's edge is
                # met), though the robot itself moves on only once it has arrived.
                sx, sy = grid.cell_centre(self.cells[i])
                if tr.cell == target and (tr.x - sx) ** 2 + (tr.y - sy) ** 2 >= release * release:
                    self._release(i)
            if tr.cell == target and self.settled_robot(i, now):
                self._release(i)
                self.cells[i] = target
                self.targets[i] = None
                self.arrived_at[i] = now
                self.moves += 1
                self.robot_moves[i] += 1
                self.progress_dirty = True
        for i, c in enumerate(self.cells):
            if i in self.offline or self.targets[i] is not None:
                continue
            if tuple(c) == tuple(goals[i]):
                if self.goal_time[i] is None:
                    self.goal_time[i] = self.arrived_at[i] if self.started_at is None else \
                        max(self.arrived_at[i], self.started_at)
                    self.goal_moves[i] = self.robot_moves[i]
            else:
                self.goal_time[i] = None
                self.goal_moves[i] = None
        return events

    def _release(self, i: int) -> None:
        self.pinned.pop(i, None)   # on its way again: it rejoins at the next window
        if not self.released[i]:
            self.released[i] = True
            if self.tpg is not None:
                self.tpg.advance(i)
            self.progress_dirty = True

    def _overdue(self, now: float) -> Optional[int]:
        """A robot held on its way (its move older than ``pin_after_s``, its cell not left) that another robot
        waits for, not pinned for this move yet: the next window routes the others round it."""
        tpg = self.tpg
        for i, t in enumerate(self.targets):
            if t is None or self.released[i] or i in self.offline or now - self.move_started[i] <= self.pin_after_s:
                continue
            if i in self.pinned:
                continue
            if any(i in tpg.blockers(j) for j in range(len(self.targets)) if j != i and self.targets[j] is None):
                return i
        return None

    def _needs_window(self) -> Optional[str]:
        tpg, n = self.tpg, len(self.targets)
        if tpg is None:
            return "no window"
        # Pins in one-shot runs only: offline they did not help lifelong throughput (bench/execution.py), and at 150
        # robots every routed-round window rebuilt the planner (about a second of PIBT's distance tables each).
        if self.pin_after_s > 0 and not self.lifelong:
            i = self._overdue(self.last_now)
            if i is not None:
                self.pinned[i] = [tuple(self.cells[i]), tuple(self.targets[i])]
                self.pins += 1
                return f"{self.config.robots[i]} held on its way: the others go round it"
        if self.lifelong:
            if self._feed() != self.state_feed:
                return "new goals"
            goals = self.goals()
            # task_manager decides errands from the states: one goes out when a robot has reached its errand.
            if any(self.targets[i] is None and self.feed_tasks[i] is not None and tuple(self.cells[i]) == goals[i]
                   and tuple(self.positions[i]) != goals[i] for i in range(n) if i not in self.offline):
                return "a robot reached its errand"
            if frozenset(self.offline) != self.request_offline:
                return "a robot went offline"
            if self.held_out - set(self.offline):
                return "a robot taken out"
            if any(self.settled_robot(i, self.last_now) for i in self.offline if i not in self.held_out):
                return "an offline robot may rejoin"
        if not self.window_complete and tpg.total_moves and tpg.executed_moves >= self.remake_share * tpg.total_moves:
            return f"{tpg.executed_moves} of {tpg.total_moves} moves done"
        goals = self.goals()
        committed = [t if t is not None else c for t, c in zip(self.targets, self.cells)]
        if all(tuple(committed[i]) == tuple(goals[i]) for i in range(n) if i not in self.offline):
            return None   # nothing left to plan for (lifelong: until new goals come)
        if any(t is not None for t in self.targets):
            return None   # a move is under way: its end may let the others go on
        if all(tpg.next_cell(i) is None for i in range(n) if i not in self.offline):
            return "every robot at the end of its window"
        if not tpg.ready_groups():
            return "no robot can move on in this window"
        return None

    def tick(self, now: float) -> tuple[list[dict], list[dict]]:
        """Check the fleet at ``now``; returns (state payloads, event payloads). Progress: ``take_progress``."""
        if self.phase in (MOVING, WAITING_ACTION) and self.positions and not self.paused:
            return self._tick_tpg(now)
        states, events = super().tick(now)
        if states and not self.cells:
            # State 0 was declared (by the lockstep clock's start rules): it is the first window request.
            self.cells = list(self.positions)
            self.arrived_at = [now] * len(self.cells)
            self.goal_time = [now if c == g else None for c, g in zip(self.cells, self.goals())]
            self.requested = True
            self.request_offline = frozenset(self.offline)
        return states, events

    def _tick_tpg(self, now: float) -> tuple[list[dict], list[dict]]:
        states: list[dict] = []
        events: list[dict] = []
        n = len(self.tracks)
        self.last_now = now
        events.extend(self._staleness(now))
        # Displacement is judged from where each robot is committed to be, not from the last state's cells.
        events.extend(self._incidents(now, home=self.cells))
        if self.phase == DONE:
            return states, events
        if self.lifelong:
            events.extend(self._stale_offline(now))
            if self._out_of_time(now):
                self._finish(self._out_of_time(now), now, events)
                return states, events
        elif self.started_at is not None and now - self.started_at > self.config.t_max * self.step_time_s:
            self._finish("t_max", now, events)
            return states, events
        if self.requested and now - self.waiting_since > self.action_timeout_s:
            events.extend(self.fail("action_timeout", f"no window for step {self.step} "
                                    f"{now - self.waiting_since:.1f} s after its state (action_timeout_s "
                                    f"{self.action_timeout_s})", now, event="stall"))
            return states, events
        events.extend(self._arrivals(now))
        events.extend(self.check_commitments(now))
        for i in range(n):
            late = now - self.move_started[i] > self.step_timeout_s
            if self.targets[i] is not None and i not in self.offline and late:
                why = (f"{self.config.robots[i]} has not reached {list(self.targets[i])} {self.step_timeout_s} s "
                       f"after its move began: " + self._why_unsettled(i, now))
                if self.lifelong:
                    cells = [self.cells[i], self.targets[i], self.tracks[i].cell]
                    events.extend(self._go_offline(i, "stuck", now, why, cells=cells))
                    self.targets[i] = None
                    self.progress_dirty = True
                else:
                    events.append(self.event("robot_timeout", now, why, robots=[self.config.robots[i]],
                                             value=self.step_timeout_s))
                    self._finish("robot_timeout", now, events)
                    return states, events
        if not self.lifelong and all(g is not None for g in self.goal_time):
            self._finish("all_at_goal", now, events)
            return states, events
        if not self.requested:
            why = self._needs_window()
            if why is not None:
                s, e = self._request(now, why)
                states.extend(s)
                events.extend(e)
                self.progress_dirty = True
            else:
                events.extend(self._start_moves(now))
        self._track_idle(now)
        return states, events

    def _track_idle(self, now: float) -> None:
        """Mark the robots that could move on but have no target, not for another robot (see ``idle_s``)."""
        tpg, goals = self.tpg, self.goals()
        for i, target in enumerate(self.targets):
            if target is not None or i in self.offline:
                self.idle_since[i] = None if target is None else self.idle_since[i]
                continue
            nxt = None if tpg is None else tpg.next_cell(i)
            somewhere = nxt is not None or tuple(self.cells[i]) != tuple(goals[i])
            for_another = not self.requested and nxt is not None and bool(tpg.blockers(i))
            if somewhere and not for_another:
                if self.idle_since[i] is None:
                    self.idle_since[i] = now
            elif self.idle_since[i] is not None:
                # Its wait becomes a wait for another robot (or it has nowhere to go): the time so far counts.
                self.idle_acc[i] += now - self.idle_since[i]
                self.idle_since[i] = None

    def take_progress(self, now: float) -> Optional[dict]:
        """The progress payload when something changed since the last one (else None)."""
        if not self.progress_dirty or not self.cells:
            return None
        return self.progress(now)

    def check_commitments(self, now: float) -> list[dict]:
        """A robot's committed cell changes only to the target it arrived on (or where it rejoins): anything else
        is named in an info event (a diagnostic: it has not been seen in the tests)."""
        events = []
        last = self._committed_seen
        if len(last) == len(self.cells):
            for i, (before, now_cell) in enumerate(zip(last, self.cells)):
                if tuple(before[0]) != tuple(now_cell) and tuple(now_cell) != before[1] and i not in self.offline:
                    events.append(self.event("info", now, f"{self.config.robots[i]}'s committed cell went from "
                                             f"{list(before[0])} to {list(now_cell)} (its target was {before[1]})",
                                             robots=[self.config.robots[i]]))
        self._committed_seen = [(tuple(c), t) for c, t in zip(self.cells, self.targets)]
        return events

    # -- the end ------------------------------------------------------------------------------------
    def _finish(self, reason: str, now: float, events: list[dict]) -> None:
        if self.cells:
            self.positions = tuple(self.cells)   # the final state: where every robot is committed to be
        self.targets = [None] * len(self.targets)
        self.progress_dirty = True
        super()._finish(reason, now, events)

    def metrics(self) -> dict:
        out = super().metrics()
        start = self.started_at if self.started_at is not None else 0.0
        budget = self.config.t_max * self.step_time_s
        arrival_s = [None if g is None else max(0.0, g - start) for g in self.goal_time]
        if not self.lifelong and arrival_s:
            # The paper's metrics on graph time: a robot off its goal at the end costs the whole budget.
            m = episode_metrics([None if a is None else a for a in arrival_s], self.step, max(budget, 1e-9))
            out.update(success_rate=m.success_rate, average_step=m.average_step, csr=m.csr)
            out["makespan_s"] = round(max(budget if a is None else a for a in arrival_s), 3)
            out["soc_s"] = round(sum(budget if a is None else a for a in arrival_s), 3)
            # In moves: each robot's own moves until it last reached its goal (t_max for one off it at the end).
            cost = [self.config.t_max if m is None else m for m in self.goal_moves]
            out["soc"], out["makespan"] = int(sum(cost)), int(max(cost))
        idle = sorted(self.idle_s)
        if idle:
            # Per robot move, the graph's own overhead (not the plan's waits): mean, median and 95th percentile.
            out["idle_per_move_s"] = {"mean": round(sum(idle) / len(idle), 3), "p50": round(idle[len(idle) // 2], 3),
                                      "p95": round(idle[min(len(idle) - 1, int(0.95 * len(idle)))], 3),
                                      "samples": len(idle)}
        out.update(execution="tpg", windows=self.windows, moves=self.moves, tpg_waits=self.waits,
                   rotations=self.rotations, pins=self.pins, windows_refused=self.windows_refused,
                   step_time_s=self.step_time_s)
        return out

    def _all_at_goal(self) -> bool:
        return bool(self.goal_time) and all(g is not None for g in self.goal_time)

    # -- journal ------------------------------------------------------------------------------------
    def snapshot(self) -> dict:
        out = super().snapshot()
        out["tpg"] = {"cells": [list(c) for c in self.cells], "windows": self.windows, "moves": self.moves,
                      "waits": self.waits, "rotations": self.rotations,
                      "goal_time": [None if g is None else float(g) for g in self.goal_time]}
        return out

    def restore(self, snap: dict, now: float) -> None:
        """Go on after a restart: every robot where it is committed to be, and a new window asked for at the next
        tick (the old graph is not journalled: a move under way at the kill counts once its robot is there)."""
        super().restore(snap, now)
        t = snap.get("tpg") or {}
        self.cells = [tuple(c) for c in t.get("cells", self.positions)]
        self.windows, self.moves = int(t.get("windows", 0)), int(t.get("moves", 0))
        self.waits, self.rotations = int(t.get("waits", 0)), int(t.get("rotations", 0))
        self.goal_time = list(t.get("goal_time", [None] * len(self.cells)))
        self.arrived_at = [now] * len(self.cells)
        self.targets = [None] * len(self.cells)
        self.tpg = None
        self.phase = WAITING_ACTION
        self.requested = False
