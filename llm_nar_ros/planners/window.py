"""A plan window from any planner, for execution through a temporal plan graph (``core.tpg``).

``plan_window(planner, positions, goals, step, length, grid)`` returns one cell path per robot, ``length + 1``
cells at most (t = 0: ``positions``), conflict-free under the environment's rules:

- search planners hand over their own plan: the one-shot CBS / LaCAM* planners (``planners.expert``,
  ``planners.lacam``, also inside evaluate's plan-once wrappers) their search's paths, searched again from
  ``positions`` when these are off the plan at ``step``; the windowed lifelong planners (``lacam``,
  ``lacam_nar``, ``cbs``) a fresh search from ``positions`` to the current goals (their PIBT fallback rolled
  out when the search finds none in its budget);
- every other planner is a step policy (``pibt``, ``nar``, ``llm_nar``, ``pibt_lns``): it is rolled out for
  ``length`` steps in the pure rules (``core.env.resolve_joint_action``) from ``positions``. Nothing of the
  caller's environment is touched. The policy's own memory advances as if the window ran (PIBT's priorities),
  except the shield's record of joint states: a re-made window revisits states of the last look-ahead, which
  must not count as the fleet going round in circles, so only the window's start state is kept there; nor as
  the robots standing still (the lifelong policies' jam rescue), so that watch keeps only the first step.

One-shot planners answer ``act(positions, step)``, lifelong ones ``act(positions, goals, step)``; the window
tells them apart by that signature.

``plan_around(planner, positions, goals, step, length, grid, pinned)`` is a window with some robots *pinned*: a
held robot stays where it is for the whole window and its cells (``pinned[i]``: the cell it stands on, and the
one it is half-way into) are obstacles for the others, so the robots behind it are routed round it instead of
waiting for it. The others are planned on the map with those cells blocked, by a fresh planner of the same kind
(CBS / LaCAM* one-shot, windowed lifelong LaCAM*, one-shot or lifelong PIBT); the caller's planner is not
touched. None when there is no such window: another planner kind, a one-shot goal on a pinned cell or cut off by
them, or no plan within the budget (lifelong: a robot whose goal is pinned or cut off holds, goal None).
"""

from __future__ import annotations

import inspect
from typing import Iterable, Mapping, Optional, Sequence

from ..core.env import resolve_joint_action
from ..core.errors import ConfigError, MapError
from ..core.grid import Cell, GridMap
from ..core.instance import MAPFInstance

Paths = list[list[Cell]]


def takes_goals(planner) -> bool:
    """A lifelong planner: ``act(positions, goals, step)``."""
    return len(inspect.signature(planner.act).parameters) >= 3


def one_shot_search(planner):
    """The CBS / LaCAM* planner behind ``planner`` (itself, or evaluate's plan-once ``inner``), else None."""
    from .expert import ExpertPlanner

    if isinstance(planner, ExpertPlanner):
        return planner
    inner = getattr(planner, "inner", None)
    return inner if isinstance(inner, ExpertPlanner) else None


def _shield(planner):
    """The PibtShield a step policy acts through (pibt, nar and the lifelong step policies), else None."""
    for owner in (planner, getattr(planner, "nar", None), getattr(planner, "inner", None)):
        shield = getattr(owner, "shield", None)
        if shield is not None and hasattr(shield, "seen"):
            return shield
    return None


_JAM_STATE = ("best", "stalled", "rescue_left", "rescue_steps_taken")


def _jam_state(planner) -> Optional[dict]:
    """A lifelong step policy's jam watch (``_ShieldedSteps``: steps each robot has not come closer to its
    goal, the rescue's steps left), copied. A re-made window starts from about where the last one did, so the
    look-ahead's steps must not count as the robots standing still: after a rollout the watch is as after its
    first step (measured, room 64 robots: 37 rescues instead of 2 in 150 ticks without this, 17% throughput)."""
    if not all(hasattr(planner, name) for name in _JAM_STATE):
        return None
    return {name: (list(v) if isinstance(v := getattr(planner, name), list) else v) for name in _JAM_STATE}


def rollout(planner, positions: Sequence[Cell], goals: Optional[Sequence[Optional[Cell]]], step: int,
            length: int, grid: GridMap) -> Paths:
    """``length`` steps of a step policy from ``positions`` in the pure rules (goals fixed for the window)."""
    lifelong = takes_goals(planner)
    shield = _shield(planner)
    seen = dict(shield.seen) if shield is not None else None
    pos = [tuple(p) for p in positions]
    paths = [[p] for p in pos]
    jam = None
    for k in range(length):
        actions = planner.act(pos, goals, step + k) if lifelong else planner.act(pos, step + k)
        if k == 0:
            jam = _jam_state(planner)
        pos = [tuple(c) for c in resolve_joint_action(grid, pos, actions)[0]]
        for path, c in zip(paths, pos):
            path.append(c)
    if jam is not None:
        for name, value in jam.items():
            setattr(planner, name, value)
    if shield is not None:
        start = tuple(paths[i][0] for i in range(len(paths)))
        seen[start] = seen.get(start, 0) + 1
        shield.seen = seen
    return paths


def _windowed_search(planner, positions: list[Cell], goals, grid: GridMap) -> Optional[Paths]:
    """A windowed lifelong planner's fresh plan from ``positions`` (its state set as after its own replan)."""
    from .lifelong import distinct_goals

    goals = [None if g is None else tuple(g) for g in goals]
    planner.replans += 1
    plan = planner._search(positions, distinct_goals(grid, positions, goals)[0])
    planner.plan, planner.plan_goals, planner.k = plan, goals, 0
    if plan is None:
        planner.failed += 1
    return plan


def plan_window(planner, positions: Sequence[Cell], goals: Optional[Sequence[Optional[Cell]]], step: int,
                length: int, grid: GridMap) -> Paths:
    """One path per robot from ``positions``, at most ``length`` steps (see the module's docstring)."""
    if isinstance(length, bool) or not isinstance(length, int) or length < 1:
        raise ConfigError(f"window length must be a whole number >= 1, got {length!r}")
    positions = [tuple(map(int, p)) for p in positions]
    from .lifelong import WindowedLifelong

    search = one_shot_search(planner)
    if search is not None:
        if search.instance is None:
            raise RuntimeError("plan_window() before reset()")
        if search.paths is None and search is not planner:
            return [[p] for p in positions]   # evaluate's plan-once: no plan within the budget, everyone stays
        if search.expected(step) != positions:
            search.replans += 1
            search._plan(positions, step)
        rest = search.remaining_paths(step)
        paths = [[p] for p in positions] if rest is None else rest
    elif isinstance(planner, WindowedLifelong):
        paths = _windowed_search(planner, positions, goals, grid)
        if paths is None:
            paths = rollout(planner.fallback, positions, goals, step, length, grid)
    else:
        paths = rollout(planner, positions, goals, step, length, grid)
    return [[tuple(c) for c in p[:length + 1]] for p in paths]


def _fresh_around(planner, grid: GridMap, starts: list[Cell], goals: list[Optional[Cell]], lifelong: bool):
    """A fresh planner of ``planner``'s kind on ``grid`` for ``starts`` (reset), or None for another kind."""
    from .lifelong import PibtLifelong, WindowedLifelong
    from .pibt import PibtPlanner

    seed = int(getattr(planner, "seed", 0))
    if lifelong:
        if isinstance(planner, WindowedLifelong):
            fresh = WindowedLifelong(planner.name, commit=planner.commit, time_limit_s=planner.time_limit_s,
                                     seed=seed, checkpoint=planner.checkpoint, threads=planner.threads)
        elif type(planner) is PibtLifelong:
            fresh = PibtLifelong(seed=seed, escape=planner.escape, rescue_after=0)
        else:
            return None
        fresh.reset(grid, starts)
        return fresh
    if type(planner) is PibtPlanner:
        fresh = PibtPlanner(seed=seed)
        fresh.reset(MAPFInstance(grid, tuple(starts), tuple(goals), source="pinned window"))
        return fresh
    return None


def plan_around(planner, positions: Sequence[Cell], goals: Optional[Sequence[Optional[Cell]]], step: int,
                length: int, grid: GridMap, pinned: Mapping[int, Iterable[Cell]]) -> Optional[Paths]:
    """A window in which every robot of ``pinned`` stays on ``positions[i]`` and the others never enter a cell
    of ``pinned`` (see the module's docstring); None when there is none."""
    if isinstance(length, bool) or not isinstance(length, int) or length < 1:
        raise ConfigError(f"window length must be a whole number >= 1, got {length!r}")
    positions = [tuple(map(int, p)) for p in positions]
    walls = {tuple(c) for cells in pinned.values() for c in cells}
    others = [i for i in range(len(positions)) if i not in pinned]
    if not others:
        return [[p] for p in positions]
    if any(positions[i] in walls for i in others):
        return None
    blocked = grid.blocked.copy()
    for x, y in walls:
        blocked[y, x] = True
    around = GridMap(blocked, cell_size=grid.cell_size, origin=grid.origin, name=f"{grid.name} (pinned)")
    label = around.components()
    starts = [positions[i] for i in others]
    lifelong = takes_goals(planner)
    if lifelong:
        sub_goals = [None if goals[i] is None or tuple(goals[i]) in walls
                     or label[goals[i][1], goals[i][0]] != label[positions[i][1], positions[i][0]]
                     else tuple(goals[i]) for i in others]
    else:
        sub_goals = [tuple(goals[i]) for i in others]
    search = one_shot_search(planner)
    try:
        if search is not None:
            result = search._search(MAPFInstance(around, tuple(starts), tuple(sub_goals), source="pinned window"))
            sub = result.paths if result.solved else None
        else:
            fresh = _fresh_around(planner, around, starts, sub_goals, lifelong)
            if fresh is None:
                return None
            from .lifelong import WindowedLifelong

            if isinstance(fresh, WindowedLifelong):
                from .lifelong import distinct_goals

                sub = fresh._search(starts, distinct_goals(around, starts, sub_goals)[0])
                if sub is None:
                    sub = rollout(fresh.fallback, starts, sub_goals, step, length, around)
            else:
                sub = rollout(fresh, starts, sub_goals if lifelong else None, step, length, around)
    except MapError:
        return None     # a one-shot goal on a pinned cell or cut off by them
    if sub is None:
        return None
    paths: Paths = [[p] for p in positions]
    for i, p in zip(others, sub):
        paths[i] = [tuple(c) for c in p[:length + 1]]
    return paths
