"""The dispatcher's last line of defence (no ROS here): which cell each robot may be driven to, and why not.

A joint action names moves relative to the cells of a mapf/state, which any process on the domain can forge.
The guard trusts only where each robot *is* by its own fresh mocap pose: a robot is driven toward the target
its action gives only when that target is one cell (or zero) from its mocap cell; every other robot holds on
its mocap cell, and the environment's rules (core/env.resolve_joint_action: off the map or onto an obstacle
-> stay; vertex and swap conflicts -> stay, repeated) run on the mocap cells, so a held robot's cell is never
entered by another.

Lifelong mode adds two rules (core/offline.py): a robot of ``hold`` (offline, or without a fresh pose) never
moves, and no robot is driven into a ``blocked`` cell (every cell an offline robot may be in).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

from .env import resolve_joint_action
from .grid import ACTION_DELTAS, Cell, GridMap


@dataclass
class GuardedStep:
    targets: list[Cell]                         # the cell each robot may be driven to (its own cell: hold)
    refused: dict[int, str] = field(default_factory=dict)   # robot index -> why its move was refused

    def detail(self, names: Sequence[str]) -> str:
        return "; ".join(f"{names[i]}: {why}" for i, why in sorted(self.refused.items()))


def guard_step(grid: GridMap, mocap_cells: Sequence[Cell], state_cells: Sequence[Cell],
               actions: Sequence[int], hold: Optional[dict[int, str]] = None,
               blocked: frozenset = frozenset()) -> GuardedStep:
    """Targets for one joint action. ``mocap_cells``: each robot's cell by its fresh pose (in bounds; a robot of
    ``hold``, robot -> why, may be given its state cell instead). ``blocked``: cells no robot is driven into."""
    n = len(mocap_cells)
    refused: dict[int, str] = {}
    moves = [0] * n
    hold = hold or {}
    for i in range(n):
        here, said, act = tuple(mocap_cells[i]), tuple(state_cells[i]), actions[i]
        if i in hold:
            if act != 0:
                refused[i] = f"{hold[i]}: it holds"
            continue
        if not 0 <= act < len(ACTION_DELTAS):
            refused[i] = f"action {act!r} is not one of 0..4"
            continue
        dx, dy = ACTION_DELTAS[act]
        target = (said[0] + dx, said[1] + dy)
        if not grid.in_bounds(target):
            refused[i] = f"target {list(target)} is off the map"
            continue
        if not grid.is_free(target):
            refused[i] = f"target {list(target)} is an obstacle"
            continue
        if target in blocked and target != here:
            refused[i] = f"target {list(target)} is blocked (an offline robot may be there)"
            continue
        delta = (target[0] - here[0], target[1] - here[1])
        if delta not in ACTION_DELTAS:
            refused[i] = (f"target {list(target)} is {abs(delta[0]) + abs(delta[1])} cells from {list(here)}, "
                          f"where its mocap has it (the state says {list(said)})")
            continue
        moves[i] = ACTION_DELTAS.index(delta)
    nxt, _, invalid, reverted = resolve_joint_action(grid, [tuple(c) for c in mocap_cells], moves)
    for i in invalid:
        refused.setdefault(i, "the move leaves the map or hits an obstacle")
    for i in reverted:
        refused.setdefault(i, "a vertex or swap conflict with another robot")
    return GuardedStep([tuple(c) for c in nxt], refused)


def cells_apart(a: Cell, b: Cell) -> int:
    return abs(a[0] - b[0]) + abs(a[1] - b[1])


def approaching(cells: Sequence[Cell], targets: Sequence[Cell]) -> set[int]:
    """The robots whose move ends next to another robot ahead: the cell beyond their target (in their direction of
    travel) is another robot's cell or target."""
    taken = {tuple(c) for c in cells} | {tuple(t) for t in targets}
    out = set()
    for i, (a, t) in enumerate(zip(cells, targets)):
        d = (t[0] - a[0], t[1] - a[1])
        if d != (0, 0) and (t[0] + d[0], t[1] + d[1]) in taken:
            out.add(i)
    return out


def guard_target(grid: GridMap, robot: int, pose_cell: Cell, committed: Cell, target: Cell,
                 occupants: dict, blocked: frozenset | set = frozenset()) -> Optional[str]:
    """execution tpg: why robot ``robot`` may not be driven to ``target`` now (None: it may). It stands (by its
    fresh mocap pose) on ``pose_cell``; grid_state has it committed to ``committed``; ``occupants`` maps a cell to
    the robots whose newest pose is in it. The target must be a free map cell next to (or on) its cell, outside
    ``blocked``, and no other robot may be in it: the temporal plan graph never asks for an occupied cell, so a
    refusal here is the graph's fault, and counted as such."""
    if not grid.is_free(target):
        return f"{list(target)} is not a free cell of the map"
    if target in blocked:
        return f"{list(target)} is blocked (an offline robot may be there)"
    if pose_cell != committed or cells_apart(committed, target) > 1:
        return (f"it is on {list(pose_cell)} by mocap, {list(committed)} by the plan: {list(target)} is not its "
                "next cell")
    others = [j for j in occupants.get(target, ()) if j != robot]
    if others:
        return f"{list(target)} is occupied (robot {others[0]}'s pose is in it)"
    return None
