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
  must not count as the fleet going round in circles, so only the window's start state is kept there.

One-shot planners answer ``act(positions, step)``, lifelong ones ``act(positions, goals, step)``; the window
tells them apart by that signature.
"""

from __future__ import annotations

import inspect
from typing import Optional, Sequence

from ..core.env import resolve_joint_action
from ..core.errors import ConfigError
from ..core.grid import Cell, GridMap

Paths = list[list[Cell]]


def takes_goals(planner) -> bool:
    """A lifelong planner: ``act(positions, goals, step)``."""
    return len(inspect.signature(planner.act).parameters) >= 3


def _one_shot_search(planner):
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


def rollout(planner, positions: Sequence[Cell], goals: Optional[Sequence[Optional[Cell]]], step: int,
            length: int, grid: GridMap) -> Paths:
    """``length`` steps of a step policy from ``positions`` in the pure rules (goals fixed for the window)."""
    lifelong = takes_goals(planner)
    shield = _shield(planner)
    seen = dict(shield.seen) if shield is not None else None
    pos = [tuple(p) for p in positions]
    paths = [[p] for p in pos]
    for k in range(length):
        actions = planner.act(pos, goals, step + k) if lifelong else planner.act(pos, step + k)
        pos = [tuple(c) for c in resolve_joint_action(grid, pos, actions)[0]]
        for path, c in zip(paths, pos):
            path.append(c)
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

    search = _one_shot_search(planner)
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
