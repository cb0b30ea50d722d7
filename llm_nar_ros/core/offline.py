"""Robots out of a lifelong fleet (no ROS here): what a state says of them, and the rule that keeps every other
robot off their cells.

A robot goes *offline* (grid_state decides: its pose stale, its move not done within the step timeout, or a
``mapf/fleet`` command) and stays on the fleet's books: the state lists it in ``offline`` and lists every cell it
may be in (where the state had it, the cell it was moving to, where its mocap has it now) in ``blocked``. Nobody
plans or drives into a blocked cell, and an offline robot never moves. ``shield_actions`` enforces both on a
joint action, then the environment's conflict rules (``core.env.resolve_joint_action``) revert whoever would
have followed into a cell that now stays occupied.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

from .env import resolve_joint_action
from .grid import ACTION_DELTAS, Cell, GridMap, action_between


@dataclass(frozen=True)
class LifelongView:
    """A lifelong state as a planner needs it: ``goals[i]`` None for a robot without a task or offline."""

    positions: tuple[Cell, ...]
    goals: tuple[Optional[Cell], ...]
    tasks: tuple[Optional[str], ...]
    offline: frozenset[int]
    blocked: frozenset[Cell]


def lifelong_view(state: dict) -> LifelongView:
    """The planner's view of a (validated) mapf/state; an episode-mode state has every goal and no offline robot."""
    robots = list(state["robots"])
    positions = tuple(tuple(int(v) for v in c) for c in state["positions"])
    n = len(positions)
    offline = frozenset(robots.index(r) for r in state.get("offline", ()) if r in robots)
    blocked = frozenset(tuple(int(v) for v in c) for c in state.get("blocked", ()))
    if state.get("mode") != "lifelong":
        return LifelongView(positions, tuple(tuple(g) for g in state["goals"]), (None,) * n, offline, blocked)
    tasks = tuple(state.get("tasks") or ())
    if len(tasks) != n:
        tasks = (None,) * n   # no (or a malformed) task list: every robot holds rather than guessing whose is whose
    goals = tuple(None if (t is None or i in offline) else tuple(int(v) for v in g)
                  for i, (g, t) in enumerate(zip(state["goals"], tasks)))
    return LifelongView(positions, goals, tasks, offline, blocked)


def shield_actions(grid: GridMap, positions: Sequence[Cell], actions: Sequence[int], hold: frozenset[int] | set[int],
                   blocked: frozenset[Cell] | set[Cell]) -> tuple[list[int], dict[int, str]]:
    """``actions`` with every robot of ``hold`` staying and every move into a ``blocked`` cell reverted, then the
    conflict rules applied. Returns the actions and, per robot whose action changed, why."""
    positions = [tuple(p) for p in positions]
    why: dict[int, str] = {}
    moves = []
    for i, (p, a) in enumerate(zip(positions, actions)):
        a = int(a)
        if i in hold and a != 0:
            why[i] = "offline: it stays"
            a = 0
        elif a != 0 and 0 < a < len(ACTION_DELTAS):
            dx, dy = ACTION_DELTAS[a]
            target = (p[0] + dx, p[1] + dy)
            if target in blocked:
                why[i] = f"{list(target)} is blocked (an offline robot may be there)"
                a = 0
        moves.append(a)
    nxt, _, invalid, reverted = resolve_joint_action(grid, positions, moves)
    for i in list(invalid) + list(reverted):
        why.setdefault(i, "reverted by the conflict rules")
    return [action_between(p, q) for p, q in zip(positions, nxt)], why


def blocked_cells(*groups: Sequence[Optional[Cell]]) -> list[Cell]:
    """The distinct cells of ``groups`` (None skipped), sorted: the ``blocked`` list of a state."""
    return sorted({tuple(c) for g in groups for c in g if c is not None})


def rotating(positions: Sequence[Cell], nxt: Sequence[Cell]) -> set[int]:
    """The robots of one step that move round a cycle (each into the cell the next one leaves): legal in the
    paper's environment, but under execution tpg every one of them would enter an occupied cell."""
    origin = {tuple(p): i for i, p in enumerate(positions)}
    out: set[int] = set()
    for start in range(len(positions)):
        if start in out or tuple(nxt[start]) == tuple(positions[start]):
            continue
        seen, i = [], start
        while i is not None and i not in seen and tuple(nxt[i]) != tuple(positions[i]):
            seen.append(i)
            i = origin.get(tuple(nxt[i]))
        if i is not None and i in seen:
            out.update(seen[seen.index(i):])
    return out


def shield_window(grid: GridMap, paths: Sequence[Sequence[Cell]], hold: frozenset[int] | set[int],
                  blocked: frozenset[Cell] | set[Cell], no_rotations: bool = False) -> list[list[Cell]]:
    """A window (one path per robot, plan step by plan step) replayed through ``shield_actions``: every robot of
    ``hold`` stays, nobody enters a ``blocked`` cell, and whoever that leaves in conflict is reverted by the
    environment's rules. With ``no_rotations`` the robots of a rotation (``rotating``) stay too, and whoever
    follows them. A robot sent back keeps heading for its path's next cell when that is one move away, and stays
    otherwise. The result is a conflict-free window from the same cells."""
    pos = [tuple(p[0]) for p in paths]
    out = [[c] for c in pos]
    horizon = max((len(p) for p in paths), default=1)
    for t in range(1, horizon):
        actions = []
        for i, p in enumerate(paths):
            want = tuple(p[min(t, len(p) - 1)])
            actions.append(action_between(pos[i], want) if abs(want[0] - pos[i][0]) + abs(want[1] - pos[i][1]) <= 1
                           else 0)
        actions, _ = shield_actions(grid, pos, actions, hold, blocked)
        if no_rotations:
            nxt = [(c[0] + ACTION_DELTAS[a][0], c[1] + ACTION_DELTAS[a][1]) for c, a in zip(pos, actions)]
            cycle = rotating(pos, nxt)
            if cycle:
                actions = [0 if i in cycle else a for i, a in enumerate(actions)]
                nxt, actions, _, _ = resolve_joint_action(grid, pos, actions)   # their followers stay as well
        pos = [(c[0] + ACTION_DELTAS[a][0], c[1] + ACTION_DELTAS[a][1]) for c, a in zip(pos, actions)]
        for path, c in zip(out, pos):
            path.append(c)
    return out
