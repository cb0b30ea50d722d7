"""The planner nodes' shared mapf/state preamble (no ROS here): which states a node acts on, and why not.

A node parses a state (``nodes.common.parse_or_drop``), then asks its ``StepGate``: ``admit(state)`` checks the
state against the fleet (robot count, each robot's cell on the fleet's map), drops a repeat of the last state
recorded, and says whether the state opens a new episode. The node acts, then ``record``s what it acted on.
The nodes differ in three points, set when the gate is made: what a repeat is (the same episode and step, or
also the same cells), whether a state older than the last one of its episode is dropped, and whether a done
state is reported before the repeat and map checks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

from .grid import GridMap

GO, DROP, REPEAT, DONE = "go", "drop", "repeat", "done"


@dataclass(frozen=True)
class Admission:
    """What a node does with one state: ``go`` (act; ``new_episode``: reset first), ``drop`` (log ``reason``),
    ``repeat`` (nothing: the state recorded last) or ``done`` (the episode is over)."""

    kind: str
    reason: str = ""
    new_episode: bool = False
    key: tuple = ()

    @property
    def go(self) -> bool:
        return self.kind == GO


class StepGate:
    """One node's view of the step clock: the episode it is in and the last state it recorded.

    ``by_cells``: a repeat is the same (episode, step) with the same cells; the same step with other cells
    goes through again, so a forged state of a step cannot leave the real one unanswered (expert, gnn_nar).
    Otherwise the same (episode, step) is a repeat. ``grid``: every robot's cell must be a free cell of it.
    ``drop_older``: a state of the current episode older than the last one recorded is dropped. ``done_first``:
    a done state is reported as ``done`` before the repeat and map checks; otherwise after them.
    """

    def __init__(self, robots: Sequence[str], grid: Optional[GridMap] = None, *, by_cells: bool = False,
                 drop_older: bool = False, done_first: bool = False):
        self.robots = tuple(robots)
        self.grid = grid
        self.by_cells, self.drop_older, self.done_first = by_cells, drop_older, done_first
        self.episode: Optional[str] = None   # the episode of the last state that went through
        self.last: Optional[tuple] = None    # the key of the last state recorded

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
        if self.done_first and state["done"]:
            return Admission(DONE, key=key)
        if key == self.last:
            return Admission(REPEAT, key=key)
        last = self.last
        if self.drop_older and last is not None and episode == last[0] and step < last[1]:
            return Admission(DROP, f"dropped mapf/state of episode {episode!r} step {step}: older than the current "
                             f"step {last[1]}", key=key)
        why = self.off_map(positions)
        if why:
            return Admission(DROP, f"dropped mapf/state of episode {episode!r} step {step}: {why}", key=key)
        if state["done"]:
            return Admission(DONE, key=key)
        new_episode = episode != self.episode
        self.episode = episode
        return Admission(GO, new_episode=new_episode, key=key)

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

    def record(self, admission: Admission) -> None:
        """Take the admitted state as seen: the next state with its key is a repeat."""
        self.last = admission.key
