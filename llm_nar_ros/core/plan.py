"""Joint plans (one cell path per agent): validation by replay, lower bounds, conversion to actions."""

from __future__ import annotations

from typing import Sequence

from .env import resolve_joint_action
from .grid import Cell, action_between
from .instance import MAPFInstance


def plan_actions(paths: Sequence[Sequence[Cell]], t: int) -> list[int]:
    """Joint action of step ``t`` (from time t to t+1); an agent past its path's end stays."""
    out = []
    for p in paths:
        a, b = p[min(t, len(p) - 1)], p[min(t + 1, len(p) - 1)]
        out.append(action_between(a, b))
    return out


def check_plan(instance: MAPFInstance, paths: Sequence[Sequence[Cell]]) -> list[str]:
    """Problems found when replaying ``paths`` in the environment; an empty list means a valid plan.

    Valid: one path per agent from its start to its goal, every step a legal move, no move reverted by a
    vertex or swap conflict, every agent parked on its goal at the end, and each agent's arrival step
    equal to its path length.
    """
    problems = []
    if len(paths) != instance.num_agents:
        return [f"{len(paths)} paths for {instance.num_agents} agents"]
    for i, p in enumerate(paths):
        if not p or tuple(p[0]) != instance.starts[i] or tuple(p[-1]) != instance.goals[i]:
            problems.append(f"agent {i}: path does not run from its start to its goal")
    if problems:
        return problems
    makespan = max(len(p) - 1 for p in paths)
    # Replay with the environment's step rules (not MAPFEnv, whose episode ends as soon as every agent
    # stands on its goal, while a plan may still move agents off and back on).
    positions = list(instance.starts)
    arrival = [0 if p == g else None for p, g in zip(positions, instance.goals)]
    for t in range(makespan):
        try:
            actions = plan_actions(paths, t)
        except Exception as exc:  # noqa: BLE001 - report any malformed step
            return problems + [f"step {t}: {exc}"]
        positions, _, invalid, reverted = resolve_joint_action(instance.grid, positions, actions)
        if invalid or reverted:
            problems.append(f"step {t}: invalid {tuple(invalid)} reverted {tuple(reverted)}")
        for i, (p, g) in enumerate(zip(positions, instance.goals)):
            if p != g:
                arrival[i] = None
            elif arrival[i] is None:
                arrival[i] = t + 1
    if any(a is None for a in arrival):
        problems.append("not every agent ends on its goal")
    for i, p in enumerate(paths):
        if arrival[i] is not None and arrival[i] != len(p) - 1:
            problems.append(f"agent {i}: arrival step {arrival[i]} differs from path length {len(p) - 1}")
    return problems


def lower_bound(instance: MAPFInstance) -> int:
    """Sum of individual shortest-path lengths: no plan costs less."""
    grid = instance.grid
    return sum(grid.distance_list(s)[grid.index(g)] for s, g in zip(instance.starts, instance.goals))
