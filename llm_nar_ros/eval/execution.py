"""Offline execution in ticks, with robot delays: the paper's lockstep, or a temporal plan graph (TPG).

A tick is one move's time: a robot that is not held crosses one cell in ``DelayModel.move_ticks(i)`` ticks
(1 at speed factor 1). Every tick the delay model advances once (``core.delays``: the same holds for both
executions with one seed), a held robot makes no progress on its move, and the environment takes one step
(``MAPFEnv`` or ``LifelongEnv``: its clock, arrivals, errands and task counts are in ticks):

- ``lockstep``: one joint action per step, as the paper executes it. The step ends at the first tick at which
  every robot that moves in it has completed its move (the moves land together; a held mover holds the whole
  fleet); a step without movers takes one tick. Without delays a step is a tick, and the figures are exactly
  ``run_episode``'s / ``run_lifelong``'s.
- ``tpg``: the planner's window (``planners.window.plan_window``) becomes a ``TemporalPlanGraph``; every tick
  every robot or rotation group that the graph lets move and that is not held starts its move, and a move
  lands when its robots have made their ticks. The window is re-made when half its moves are executed (or it
  is spent), and in lifelong runs when a goal changes. A re-made window is planned from where every robot will
  stand once its move in flight lands (offline robots do not exist offline: LifelongEnv has none); those moves
  become the new window's first step, so the new graph holds their cells until they land.

Every tick is re-checked with ``eval.episodes.transition_violations`` and against what the executor meant to
do; anything found counts in ``executed_collisions`` (must be 0). Counters: ``window_remakes``,
``rotation_groups_moved``, ``dependency_wait_ticks`` (ticks in which some robot, not held and with a move to
make, waited on another robot: in lockstep a mover done with its move waiting for the step to end) and
``robot_wait_ticks`` (the same summed over robots), ``holds`` and ``held_robot_ticks``.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Optional, Sequence

from ..core.delays import DelayModel, DelaySpec
from ..core.env import MAPFEnv, resolve_joint_action
from ..core.errors import ConfigError
from ..core.grid import Cell, action_between
from ..core.instance import MAPFInstance
from ..core.tpg import TemporalPlanGraph
from ..planners.window import plan_window
from .episodes import percentiles_ms, transition_violations

EXECUTIONS = ("lockstep", "tpg")
DEFAULT_WINDOW = 16   # steps per TPG window: re-made after about half of it, so ~8 steps of look-ahead stay


@dataclass
class ExecutionCounters:
    ticks: int = 0
    plan_calls: int = 0              # lockstep: joint actions asked; tpg: windows made
    window_remakes: int = 0          # tpg: windows made after the first
    rotation_groups_moved: int = 0
    dependency_wait_ticks: int = 0
    robot_wait_ticks: int = 0
    holds: int = 0
    held_robot_ticks: int = 0
    planner_invalid: int = 0
    planner_reverted: int = 0
    collisions: list = field(default_factory=list)
    plan_s: list = field(default_factory=list)

    def as_dict(self) -> dict:
        out = {k: v for k, v in asdict(self).items() if k not in ("collisions", "plan_s")}
        out["executed_collisions"] = len(self.collisions)
        out["collision_details"] = self.collisions[:20]
        return out


def check_execution(execution: str) -> str:
    if execution not in EXECUTIONS:
        raise ConfigError(f"execution must be one of {', '.join(EXECUTIONS)}, got {execution!r}")
    return execution


def no_delays(robots: int, seed: int = 0) -> DelayModel:
    return DelayModel(robots, DelaySpec(), seed, integer=True)


class _OneShot:
    """The environment side of a one-shot episode: ``MAPFEnv`` stepped once per tick."""

    lifelong = False

    def __init__(self, instance: MAPFInstance, t_max: Optional[int]):
        self.env = MAPFEnv(instance, t_max)
        self.grid = instance.grid

    @property
    def positions(self) -> list[Cell]:
        return list(self.env.positions)

    def goals(self) -> list[Cell]:
        return list(self.env.instance.goals)

    @property
    def done(self) -> bool:
        return self.env.done

    def step(self, actions: Sequence[int]) -> list[Cell]:
        return list(self.env.step(actions).positions)


class _Lifelong:
    """The environment side of a lifelong run: ``LifelongEnv`` stepped once per tick, for ``ticks`` ticks."""

    lifelong = True

    def __init__(self, env, ticks: int):
        self.env, self.ticks, self.grid = env, ticks, env.grid

    @property
    def positions(self) -> list[Cell]:
        return [tuple(p) for p in self.env.positions]

    def goals(self):
        return self.env.goals()

    @property
    def done(self) -> bool:
        return self.env.counters.steps >= self.ticks

    def step(self, actions: Sequence[int]) -> list[Cell]:
        return [tuple(p) for p in self.env.step(actions).positions]


def _tick(side, c: ExecutionCounters, actions: list[int], meant: list[Cell]) -> None:
    """One environment step of the tick's landed moves, re-checked from scratch."""
    before = side.positions
    after = side.step(actions)
    c.ticks += 1
    problems = transition_violations(side.grid, before, after)
    if after != meant:
        problems.append(f"env moved to {after}, the executor meant {meant}")
    c.collisions.extend(f"tick {c.ticks}: {p}" for p in problems)


def _advance_delays(delays: DelayModel, c: ExecutionCounters) -> None:
    c.holds += len(delays.advance(1))
    c.held_robot_ticks += sum(delays.held(i) for i in range(delays.robots))


def _ask(planner, side, step: int) -> list[int]:
    positions = side.positions
    return planner.act(positions, side.goals(), step) if side.lifelong else planner.act(positions, step)


def _lockstep(planner, side, delays: DelayModel, c: ExecutionCounters) -> None:
    n, step = len(side.positions), 0
    while not side.done:
        before = side.positions
        t0 = time.perf_counter()
        proposed = _ask(planner, side, step)
        c.plan_s.append(float(planner.last_inference_s) if hasattr(planner, "last_inference_s")
                        else time.perf_counter() - t0)
        c.plan_calls += 1
        resolved, executed, invalid, reverted = resolve_joint_action(side.grid, before, proposed)
        c.planner_invalid += len(invalid)
        c.planner_reverted += len(reverted)
        left = {i: delays.move_ticks(i) for i, a in enumerate(executed) if a}
        while not side.done:
            _advance_delays(delays, c)
            for i in left:
                if left[i] and not delays.held(i):
                    left[i] -= 1
            landed = not any(left.values())
            waiting = sum(1 for i, k in left.items() if not k and not delays.held(i)) if not landed else 0
            c.robot_wait_ticks += waiting
            c.dependency_wait_ticks += waiting > 0
            if landed:
                _tick(side, c, list(executed), [tuple(p) for p in resolved])
                break
            _tick(side, c, [0] * n, before)
        step += 1


@dataclass
class _Flight:
    """Robots moving together (one robot, or a rotation group) and the ticks each still needs."""

    left: dict


def _tpg(planner, side, delays: DelayModel, c: ExecutionCounters, window: int) -> None:
    n = len(side.positions)
    graph: Optional[TemporalPlanGraph] = None
    goals_of_window = None
    flights: list[_Flight] = []
    in_flight: dict[int, Cell] = {}          # robot -> the cell its move in flight lands on
    while not side.done:
        goals = side.goals()
        if (graph is None or graph.done or 2 * graph.executed_moves >= graph.total_moves
                or (side.lifelong and goals != goals_of_window)):
            here = side.positions
            committed = [in_flight.get(i, p) for i, p in enumerate(here)]
            t0 = time.perf_counter()
            paths = plan_window(planner, committed, goals, c.ticks, window, side.grid)
            c.plan_s.append(time.perf_counter() - t0)
            if in_flight:   # the moves in flight are the new window's first step
                paths = [[here[i]] + list(p) for i, p in enumerate(paths)]
            c.plan_calls += 1
            c.window_remakes += graph is not None
            graph, goals_of_window = TemporalPlanGraph.from_paths(paths), goals
        _advance_delays(delays, c)
        for group in graph.ready_groups():
            if any(i in in_flight or delays.held(i) for i in group):
                continue
            flights.append(_Flight({i: delays.move_ticks(i) for i in group}))
            for i in group:
                in_flight[i] = graph.next_cell(i)
            c.rotation_groups_moved += len(group) > 1
        for f in flights:
            for i in f.left:
                if f.left[i] and not delays.held(i):
                    f.left[i] -= 1
        meant = side.positions
        actions = [0] * n
        for f in [f for f in flights if not any(f.left.values())]:
            flights.remove(f)
            for i in f.left:
                dest = in_flight.pop(i)
                graph.advance(i)
                actions[i] = action_between(meant[i], dest)
                meant[i] = dest
        waiting = sum(1 for i in range(n) if i not in in_flight and not delays.held(i)
                      and graph.next_cell(i) is not None)
        c.robot_wait_ticks += waiting
        c.dependency_wait_ticks += waiting > 0
        _tick(side, c, actions, meant)


def _execute(planner, side, execution: str, delays: DelayModel, window: int) -> ExecutionCounters:
    check_execution(execution)
    n = len(side.positions)
    if delays.robots != n:
        raise ConfigError(f"delays: the model has {delays.robots} robots, the run {n}")
    c = ExecutionCounters()
    if execution == "lockstep":
        _lockstep(planner, side, delays, c)
    else:
        _tpg(planner, side, delays, c, window)
    return c


def run_execution_episode(planner, instance: MAPFInstance, execution: str = "lockstep",
                          delays: Optional[DelayModel] = None, t_max: Optional[int] = None,
                          window: int = DEFAULT_WINDOW) -> dict:
    """One one-shot episode in ticks (``t_max`` in ticks; default the instance's). Returns the environment's
    metrics (``makespan``, ``soc``, ``success_rate``, ... in ticks; ``steps`` = ticks run), the counters, and
    ``run_episode``'s keys (``planner_ms`` over the plan calls, ``positions`` per tick)."""
    t_wall = time.perf_counter()
    side = _OneShot(instance, t_max)
    delays = delays or no_delays(instance.num_agents)
    t0 = time.perf_counter()
    planner.reset(instance)
    reset_s = time.perf_counter() - t0
    c = _execute(planner, side, execution, delays, window)
    out = side.env.metrics().as_dict()
    out["invalid_moves"], out["reverted_moves"] = c.planner_invalid, c.planner_reverted
    out.update(c.as_dict())
    out.update({
        "execution": execution, "delays": delay_text(delays.spec),
        "step_ms": [round(s * 1000.0, 4) for s in c.plan_s], "planner_ms": percentiles_ms(c.plan_s),
        "time_source": "plan_window" if execution == "tpg" else
        "last_inference_s" if hasattr(planner, "last_inference_s") else "act",
        "reset_ms": reset_s * 1000.0, "wall_s": time.perf_counter() - t_wall,
        "positions": [[list(p) for p in joint] for joint in side.env.history],
    })
    return out


def run_execution_lifelong(env, planner, ticks: int, execution: str = "lockstep",
                           delays: Optional[DelayModel] = None, window: int = DEFAULT_WINDOW,
                           step_s: float = 1.0) -> dict:
    """A lifelong run of ``ticks`` ticks on ``env`` (a fresh ``LifelongEnv``); ``lifelong_metrics`` in ticks
    (``throughput_per_step`` is per tick, also as ``throughput_per_tick``) plus the counters."""
    from .lifelong import lifelong_metrics

    t_wall = time.perf_counter()
    delays = delays or no_delays(env.num_robots)
    planner.reset(env.grid, env.starts)
    c = _execute(planner, _Lifelong(env, ticks), execution, delays, window)
    out = lifelong_metrics(env, c.plan_s, step_s)
    env_collisions = out["executed_collisions"]   # the env's own count; the re-check's replaces it (both 0)
    out.update(c.as_dict())
    out["env_collisions"] = env_collisions
    out.update({"throughput_per_tick": out["throughput_per_step"], "execution": execution,
                "delays": delay_text(delays.spec), "wall_s": time.perf_counter() - t_wall})
    if hasattr(planner, "stats"):
        out["planner_stats"] = planner.stats()
    return out


def delay_text(spec: DelaySpec) -> str:
    """``P,LO,HI`` as a results row records it (``0``: none)."""
    return "0" if spec.none else f"{spec.rate:g},{spec.lo:g},{spec.hi:g}"


def make_delays(robots: int, spec: DelaySpec | str, seed: int, speed: Optional[Sequence[float]] = None
                ) -> DelayModel:
    """The offline delay model (whole ticks) of a run."""
    if isinstance(spec, str):
        spec = DelaySpec.parse(spec)
    return DelayModel(robots, spec, seed, speed=speed, integer=True)


__all__ = ["DEFAULT_WINDOW", "EXECUTIONS", "ExecutionCounters", "check_execution", "delay_text", "make_delays",
           "no_delays", "run_execution_episode", "run_execution_lifelong"]
