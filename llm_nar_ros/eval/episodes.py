"""One evaluation episode: a planner rolled out in the environment, with every executed step re-checked.

``run_episode`` resets the planner, asks it for a joint action at every step until every agent stands on
its goal or ``T_max`` (3 x map side) steps have passed, and executes each answer in ``MAPFEnv``. Two
independent checks run on every step:

- the planner's answer is replayed through ``resolve_joint_action``; what the rules would send back to
  stay (invalid moves, vertex/swap conflicts) is counted (``planner_invalid``, ``planner_reverted``) and
  the environment executes only the resolved joint action;
- the executed transition itself is checked from scratch (every agent on a free cell, moved at most one
  cell, no two agents in one cell, no two agents exchanging cells); any violation counts in
  ``executed_collisions``, which must stay 0. It is counted, not hidden: a non-zero value in a report
  means the environment itself is broken.

Planner time per step comes from ``planner.last_inference_s`` when the planner exposes it (the network's
time, without Python glue), else from the wall time of ``act``.
"""

from __future__ import annotations

import time
from typing import Optional, Sequence

import numpy as np

from ..core.env import MAPFEnv, resolve_joint_action
from ..core.grid import Cell, GridMap
from ..core.instance import MAPFInstance


def transition_violations(grid: GridMap, before: Sequence[Cell], after: Sequence[Cell]) -> list[str]:
    """Everything wrong with one executed step ``before -> after``, checked without the env's own code."""
    problems = []
    for i, (a, b) in enumerate(zip(before, after)):
        if not grid.is_free(b):
            problems.append(f"agent {i} on a blocked or off-map cell {b}")
        if abs(a[0] - b[0]) + abs(a[1] - b[1]) > 1:
            problems.append(f"agent {i} jumped {a} -> {b}")
    seen: dict[Cell, int] = {}
    for i, b in enumerate(after):
        if b in seen:
            problems.append(f"vertex collision of agents {seen[b]} and {i} at {b}")
        seen[b] = i
    start_of = {a: i for i, a in enumerate(before)}
    for i, (a, b) in enumerate(zip(before, after)):
        j = start_of.get(b)
        if a != b and j is not None and j > i and after[j] == a:
            problems.append(f"swap collision of agents {i} and {j} between {a} and {b}")
    return problems


def percentiles_ms(seconds: Sequence[float]) -> dict:
    """p50 / p95 / max / mean in milliseconds (all None for an empty list)."""
    if not len(seconds):
        return {"p50": None, "p95": None, "max": None, "mean": None}
    ms = np.asarray(seconds, dtype=float) * 1000.0
    return {"p50": float(np.percentile(ms, 50)), "p95": float(np.percentile(ms, 95)), "max": float(ms.max()),
            "mean": float(ms.mean())}


def run_episode(planner, instance: MAPFInstance, t_max: Optional[int] = None) -> dict:
    """Roll ``planner`` out on ``instance``; returns a JSON-ready dict.

    Keys: the environment's metrics (``success_rate``, ``average_step``, ``csr``, ``soc``, ``makespan``,
    ``steps``, ``t_max``, ``invalid_moves``, ``reverted_moves``, ``agents``), ``planner_invalid`` and
    ``planner_reverted`` (moves of the planner's answers the rules sent back to stay), ``executed_collisions``
    (must be 0) with ``collision_details``, ``step_ms`` (planner time of every step), ``planner_ms``
    (p50/p95/max/mean of it), ``time_source`` (``last_inference_s`` or ``act``), ``reset_ms`` (the
    planner's reset: CBS plans there), ``wall_s`` and ``positions`` (the joint positions at t = 0..steps).
    """
    t_wall = time.perf_counter()
    env = MAPFEnv(instance, t_max)
    grid = instance.grid
    t0 = time.perf_counter()
    planner.reset(instance)
    reset_s = time.perf_counter() - t0
    uses_inference = hasattr(planner, "last_inference_s")
    step_s: list[float] = []
    planner_invalid = planner_reverted = 0
    collisions: list[str] = []
    while not env.done:
        before = env.positions
        t0 = time.perf_counter()
        proposed = planner.act(before, env.t)
        act_s = time.perf_counter() - t0
        step_s.append(float(planner.last_inference_s) if uses_inference else act_s)
        resolved, executed, invalid, reverted = resolve_joint_action(grid, before, proposed)
        planner_invalid += len(invalid)
        planner_reverted += len(reverted)
        outcome = env.step(executed)  # already conflict-free: the env must find nothing to revert
        problems = transition_violations(grid, before, outcome.positions)
        if list(outcome.positions) != list(resolved):
            problems.append(f"step {env.t - 1}: env moved to {outcome.positions}, rules say {tuple(resolved)}")
        if outcome.invalid or outcome.reverted:
            problems.append(f"step {env.t - 1}: env reverted {outcome.reverted} / invalid {outcome.invalid} "
                            "in an already resolved joint action")
        collisions.extend(f"step {env.t - 1}: {p}" for p in problems)
    m = env.metrics().as_dict()
    # The env executed resolved actions, so its own counters are 0; report what the planner asked for.
    m["invalid_moves"], m["reverted_moves"] = planner_invalid, planner_reverted
    out = dict(m)
    out.update({
        "planner_invalid": planner_invalid,
        "planner_reverted": planner_reverted,
        "executed_collisions": len(collisions),
        "collision_details": collisions[:20],
        "step_ms": [round(s * 1000.0, 4) for s in step_s],
        "planner_ms": percentiles_ms(step_s),
        "time_source": "last_inference_s" if uses_inference else "act",
        "reset_ms": reset_s * 1000.0,
        "wall_s": time.perf_counter() - t_wall,
        "positions": [[list(c) for c in joint] for joint in env.history],
    })
    return out


def paths_of(positions: Sequence[Sequence[Sequence[int]]], goals: Optional[Sequence[Cell]] = None
             ) -> list[list[Cell]]:
    """Per-agent cell paths from a positions history (one joint position per step).

    With ``goals``, an agent that ends on its goal has its path cut at its arrival step (the step from
    which it stayed there), as a planned path is: then ``len(path) - 1`` is its cost."""
    if not positions:
        return []
    paths = [[tuple(joint[i]) for joint in positions] for i in range(len(positions[0]))]
    if goals is not None:
        for i, g in enumerate(goals):
            p = paths[i]
            if p[-1] == tuple(g):
                k = len(p) - 1
                while k > 0 and p[k - 1] == p[-1]:
                    k -= 1
                paths[i] = p[:k + 1]
    return paths
