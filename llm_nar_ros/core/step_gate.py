"""The shared mapf/state preamble of every node that acts on states (no ROS here): which states it takes, and why not.

A node parses a state (``nodes.common.parse_or_drop``), then asks its ``StepGate``: ``admit(state)`` checks the
state against the fleet and against the states it took before, drops a repeat of the last state recorded, and
says whether the state opens a new episode. The node acts, then ``record``s what it acted on.

A state that grid_state did not publish (forged, or replayed from another run) must not steer the fleet, and
a state can only be checked against what the gate has seen (rclpy tells no publisher per message). So within
an episode a state is taken only when it could follow the states recorded so far:

- map check: every robot's cell is a free cell of the map;
- step check: not older than the newest step recorded, and at most one step ahead of it. A node that missed a
  state (a slow LLM, depth-1 latched topics) sees a step further ahead; that state is dropped, and the next
  one, one step after it and one move from it, is taken: one latched message cannot make such a pair;
- move check: each robot at most one cell per step from where the last recorded state of an earlier step had it
  (grid_state fails the episode, ``robot_displaced``, before a robot moves further); with ``execution: tpg`` a
  state asks for a window and a robot may have gone a whole window since the last (not checked: the dispatcher
  still takes a tpg state only where the mocap has the robots).
  A robot offline (a lifelong state's ``offline``) in either state is not checked: it may come back anywhere,
  rejoining.

The nodes differ in two points, set when the gate is made: what a repeat is (the same episode and step, or
also the same cells), and whether a done state is reported before the repeat and map checks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

from .grid import GridMap

GO, DROP, REPEAT, DONE = "go", "drop", "repeat", "done"
KEPT_STEPS = 4   # recorded steps of the current episode the move check may compare with
TPG_REACH = 10**9   # cells a robot may have moved per state with execution tpg: any


@dataclass(frozen=True)
class Admission:
    """What a node does with one state: ``go`` (act; ``new_episode``: reset first), ``drop`` (log ``reason``),
    ``repeat`` (nothing: the state recorded last) or ``done`` (the episode is over)."""

    kind: str
    reason: str = ""
    new_episode: bool = False
    key: tuple = ()
    cells: tuple = ()
    offline: frozenset = frozenset()

    @property
    def go(self) -> bool:
        return self.kind == GO


class StepGate:
    """One node's view of the step clock: the episode it is in and the states it recorded.

    ``by_cells``: a repeat is the same (episode, step) with the same cells; the same step with other cells
    goes through again (if it passes the checks), so a forged state of a step cannot leave the real one
    unanswered (expert, gnn_nar). Otherwise the same (episode, step) is a repeat. ``grid``: every robot's cell
    must be a free cell of it (None: not checked, for tests of the other rules). ``done_first``: a done state is
    reported as ``done`` before the repeat and map checks; otherwise after every check.
    """

    def __init__(self, robots: Sequence[str], grid: Optional[GridMap] = None, *, by_cells: bool = False,
                 done_first: bool = False):
        self.robots = tuple(robots)
        self.grid = grid
        self.by_cells, self.done_first = by_cells, done_first
        self.episode: Optional[str] = None   # the episode of the last state that went through
        self.last: Optional[tuple] = None    # the key of the last state recorded
        self.steps: dict[int, tuple] = {}    # step -> cells of the states recorded in ``last``'s episode
        self.ahead: Optional[tuple] = None   # (episode, step, cells) of the last state dropped as too far ahead
        self.offline_at: dict[int, frozenset] = {}   # step -> the robots offline in the state recorded there

    def key(self, state: dict) -> tuple:
        if self.by_cells:
            return (state["episode"], state["step"], str(state["positions"]))
        return (state["episode"], state["step"])

    def admit(self, state: dict) -> Admission:
        """What to do with ``state`` (a parsed mapf/state payload). A ``go`` makes its episode the current one;
        nothing is recorded as seen until ``record``."""
        n, episode, step = len(self.robots), state["episode"], state["step"]
        positions, goals = state["positions"], state["goals"]
        if len(positions) != n or len(goals) != n:
            return Admission(DROP, f"dropped mapf/state: {len(positions)} positions and {len(goals)} goals for "
                             f"{n} robots")
        key = self.key(state)
        cells = tuple(tuple(c) for c in positions)
        offline = frozenset(state.get("offline", ()))
        if self.done_first and state["done"]:
            return Admission(DONE, key=key, cells=cells)
        if key == self.last:
            return Admission(REPEAT, key=key, cells=cells)
        # execution tpg: a state asks for a window, and each robot may have gone a whole window (a one-shot search
        # hands over its whole plan) since the last: no bound on the moves; the map and step checks still hold.
        reach = TPG_REACH if state.get("execution") == "tpg" else 1
        why = self.off_map(cells) or self.out_of_turn(episode, step, cells, offline, reach)
        if why:
            return Admission(DROP, f"dropped mapf/state of episode {episode!r} step {step}: {why}", key=key,
                             cells=cells)
        if state["done"]:
            return Admission(DONE, key=key, cells=cells)
        new_episode = episode != self.episode
        self.episode = episode
        return Admission(GO, new_episode=new_episode, key=key, cells=cells, offline=offline)

    def off_map(self, positions: Sequence) -> str:
        """Why the first robot off the map or on an obstacle cannot be there ('' when all are on free cells or
        the gate has no map)."""
        if self.grid is None:
            return ""
        for name, cell in zip(self.robots, positions):
            cell = tuple(cell)
            why = ("off the map" if not self.grid.in_bounds(cell) else "on an obstacle" if not self.grid.is_free(cell)
                   else "")
            if why:
                return f"robot '{name}' at {cell} is {why}"
        return ""

    def out_of_turn(self, episode: str, step: int, cells: tuple, offline: frozenset = frozenset(),
                    reach: int = 1) -> str:
        """Why ``cells`` at ``step`` cannot follow the states recorded in ``episode`` ('' when they can, or when
        nothing of that episode was recorded: a new episode, or a node that just started)."""
        if self.last is None or self.last[0] != episode or not self.steps:
            return ""
        newest = max(self.steps)
        if step < newest:
            return f"older than the current step {newest}"
        if step > newest + 1:
            resync = self.ahead is not None and self.ahead[:2] == (episode, step - 1) and \
                not self.far_moves(self.ahead[2], cells, reach, offline)
            if not resync:
                self.ahead = (episode, step, cells)
                return f"{step - newest} steps ahead of the current step {newest}"
            return ""
        earlier = [s for s in self.steps if s < step]
        if not earlier:
            return ""
        base = max(earlier)
        far = self.far_moves(self.steps[base], cells, (step - base) * reach,
                             offline | self.offline_at.get(base, frozenset()))
        return f"{far} since step {base}" if far else ""

    def far_moves(self, before: tuple, after: tuple, steps: int, skip: frozenset = frozenset()) -> str:
        """The first robot that moved more than ``steps`` cells from ``before`` to ``after`` ('' when none);
        robots named in ``skip`` (offline) are not checked."""
        for name, a, b in zip(self.robots, before, after):
            if name in skip:
                continue
            apart = abs(a[0] - b[0]) + abs(a[1] - b[1])
            if apart > steps:
                return f"robot '{name}' at {list(b)} is {apart} cells from {list(a)}"
        return ""

    def record(self, admission: Admission) -> None:
        """Take the admitted state as seen: the next state with its key is a repeat, and later states are checked
        against its cells."""
        episode, step = admission.key[0], admission.key[1]
        if self.last is None or self.last[0] != episode:
            self.steps = {}
            self.offline_at = {}
        self.last = admission.key
        self.steps[step] = admission.cells
        self.offline_at[step] = admission.offline
        for old in sorted(self.steps)[:-KEPT_STEPS]:
            del self.steps[old]
            self.offline_at.pop(old, None)
