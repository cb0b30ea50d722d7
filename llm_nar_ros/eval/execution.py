"""Offline execution in ticks, with robot delays: the paper's lockstep, or a temporal plan graph (TPG).

A tick is one move's time: a robot that is not held crosses one cell in ``DelayModel.move_ticks(i)`` ticks
(1 at speed factor 1). Every tick the delay model advances once (``core.delays``: the same holds for both
executions with one seed), a held robot makes no progress on its move, and the environment takes one step
(``MAPFEnv`` or ``LifelongEnv``: its clock, arrivals, errands and task counts are in ticks):

- ``lockstep``: one joint action per step, as the paper executes it. The step ends at the first tick at which
  every robot that moves in it has completed its move (the moves land together; a held mover holds the whole
  fleet); a step without movers takes one tick. Without delays a step is a tick, and the figures are exactly
  ``run_episode``'s / ``run_lifelong``'s.
- ``tpg``: the planner's window (``planners.window.plan_window``) becomes a ``TemporalPlanGraph``, executed in
  sub-ticks (``TpgOptions.substeps`` per move time; the delay model still advances once per tick). Every
  sub-tick every robot or rotation group that the graph lets move, that is not held and not still moving
  starts its move. *Release on leaving*: once a robot is ``release_share`` through its move (default 5/6: its
  body has left the source cell, ``physical_release_share``) it is advanced in the graph, so the robots
  waiting for that cell may start; it stays busy until it arrives. *Pins*: a robot whose move is overdue
  (``pin_after`` of its move times since it could make it, held) while another waits on it is pinned: the
  window is re-made with it staying put and its cells blocked for the others (``planners.window.plan_around``),
  so they go round it; once it is free again the next window has it rejoin. *Judged pins* (``judge_pins``): a
  pin of a one-shot search's whole plan is taken only when the pinned plan's critical path
  (``core.tpg.finish_times``: the makespan if nothing more goes wrong) ends sooner than the current one's,
  each held robot's hold guessed to last as long again as it has (the executor is not told how long a hold
  lasts); otherwise the fleet waits, and the pin is weighed again a move time later. The window is
  also re-made when half its moves are executed (or it is spent), and in lifelong runs when a goal changes (at
  most every ``goal_gap`` ticks). A re-made window is planned from where every robot is committed to be: a
  robot short of its release point keeps its move as the new window's first step (its source stays held until
  it releases); one past it needs no prefix (offline robots do not exist offline: LifelongEnv has none). The
  env is stepped once per tick with each robot's graph cell (a robot counts on its new cell from its release point);
  one-shot makespan and soc count from when each robot came to rest on its goal, in move times (fractions
  with sub-ticks; the env's own as ``makespan_env`` / ``soc_env``). ``STRICT`` is the first executor: one
  sub-tick, release on arrival, no pins.

Every tick is re-checked with ``eval.episodes.transition_violations`` and against what the executor meant to
do, and (tpg) every sub-tick no cell may be held by two robots (a mover holds its source until its release
point and its target from its start); anything found counts in ``executed_collisions`` (must be 0).
Counters: ``window_remakes``, ``pin_remakes`` / ``pins_kept`` / ``pins_refused``, ``rotation_groups_moved``,
``dependency_wait_ticks`` (ticks in which some robot, not held and with a move to make, waited on another
robot: in lockstep a mover done with its move waiting for the step to end) and ``robot_wait_ticks`` (the same
summed over robots), ``holds`` and ``held_robot_ticks``.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Optional, Sequence

from ..core.delays import DelayModel, DelaySpec
from ..core.env import MAPFEnv, resolve_joint_action
from ..core.errors import ConfigError
from ..core.grid import Cell, action_between
from ..core.instance import MAPFInstance
from ..core.tpg import TemporalPlanGraph, finish_times
from ..planners.window import one_shot_search, plan_around, plan_window
from .episodes import percentiles_ms, transition_violations

EXECUTIONS = ("lockstep", "tpg")
WHOLE_PLAN = 100_000  # plan steps: longer than any one-shot plan (a one-shot search's whole plan is one window)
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
    pin_remakes: int = 0             # tpg: windows re-made with an overdue robot pinned
    pins_kept: int = 0               # tpg: pins judged slower than waiting (the window kept)
    pins_refused: int = 0            # tpg: pins asked for but not plannable (then a plain re-make)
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


def physical_release_share(cell_size: float = 0.6, footprint: float = 0.2) -> float:
    """The share of a move after which a robot's body has left its source cell: its centre is half a cell
    from the source's centre when it crosses the border, and its body (``footprint``: the distance from its
    centre to its farthest point, metres) clears it ``footprint`` later. (0.3 + 0.2) / 0.6 = 5/6 for 0.6 m
    cells and a 0.2 m robot radius (the LIMO in our cells); 1.0 (release on arrival) at most."""
    if not (cell_size > 0 and footprint >= 0):
        raise ConfigError(f"release share: cell_size must be > 0 and footprint >= 0, got {cell_size!r}, "
                          f"{footprint!r}")
    return min(1.0, (0.5 * cell_size + footprint) / cell_size)


RELEASE_SHARE = physical_release_share()


@dataclass(frozen=True)
class TpgOptions:
    """How the offline TPG executor runs (every figure stays in move times).

    ``substeps``: sub-ticks per move time (a move at speed 1 takes ``substeps`` sub-ticks). ``release_share``:
    a moving robot releases its source cell for the others (``TemporalPlanGraph.advance``) once it is that
    share through its move, and stays busy (no next move) until it has arrived; 1.0 releases on arrival, the
    strict rule. ``pin_after``: a robot whose move is overdue (it could make it, or is making it, for longer
    than this many of its move times: held) while another robot waits on it is pinned: the window is re-made
    with it staying where it is and its cells blocked for the others (``planners.window.plan_around``); 0 turns
    it off. ``goal_gap``: lifelong, a changed goal re-makes the window only once this many ticks have passed
    since the last re-make (1: at once, every changed goal). ``judge_pins``: a pin alone (no re-make due anyway)
    of a one-shot search's whole plan (not of a window: its end is no goal) is taken only when the pinned plan's
    slowest robot would finish sooner than the current plan's, both by their critical paths, a held robot's hold
    guessed at ``hold_guess`` times what it has lasted so far (at least a move time); a pin judged slower is
    weighed again after ``rejudge`` move times."""

    substeps: int = 6
    release_share: float = RELEASE_SHARE
    pin_after: float = 1.0
    goal_gap: int = 1
    judge_pins: bool = True
    hold_guess: float = 1.0
    rejudge: float = 1.0

    def __post_init__(self) -> None:
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, int) or self.substeps < 1:
            raise ConfigError(f"tpg substeps must be a whole number >= 1, got {self.substeps!r}")
        if not 0 < self.release_share <= 1:
            raise ConfigError(f"tpg release_share must be in (0, 1], got {self.release_share!r}")
        if not self.pin_after >= 0:
            raise ConfigError(f"tpg pin_after must be >= 0 move times, got {self.pin_after!r}")
        if not self.hold_guess > 0:
            raise ConfigError(f"tpg hold_guess must be > 0, got {self.hold_guess!r}")
        if not self.rejudge > 0:
            raise ConfigError(f"tpg rejudge must be > 0 move times, got {self.rejudge!r}")
        if isinstance(self.goal_gap, bool) or not isinstance(self.goal_gap, int) or self.goal_gap < 1:
            raise ConfigError(f"tpg goal_gap must be a whole number >= 1, got {self.goal_gap!r}")


# the first executor: release on arrival, no pins
STRICT = TpgOptions(substeps=1, release_share=1.0, pin_after=0.0, judge_pins=False)


@dataclass
class _Move:
    """One robot's move in flight: sub-ticks done, when it releases its source, when it arrives."""

    source: Cell
    target: Cell
    group: tuple            # the robots it moves with (itself, or a rotation group)
    duration: int
    release: int
    done: int = 0
    released: bool = False


def _release_point(duration: int, share: float) -> int:
    return max(1, min(duration, math.ceil(share * duration - 1e-9)))


def _occupancy_problems(where: list[Cell], moves: dict) -> list[str]:
    """A robot holds its cell, and while moving before its release point also the cell it moves into; no cell
    may be held by two robots (robots of one rotation group move into each other's cells together)."""
    holder: dict[Cell, int] = {}
    problems = []
    for i, c in enumerate(where):
        cells = [c]
        m = moves.get(i)
        if m is not None and not m.released:
            cells.append(m.target)
        for cell in cells:
            j = holder.get(cell)
            if j is not None and j != i:
                mj = moves.get(j)
                together = m is not None and mj is not None and j in m.group and len(m.group) > 1
                if not together:
                    problems.append(f"robots {j} and {i} both hold {cell}")
            holder[cell] = i
    return problems


def _tpg(planner, side, delays: DelayModel, c: ExecutionCounters, window: int, opts: TpgOptions) -> list:
    """Returns, per robot, the sub-tick from which it has stood on its goal (one-shot metrics; None: elsewhere)."""
    n = len(side.positions)
    S = opts.substeps
    graph: Optional[TemporalPlanGraph] = None
    goals_of_window = None
    last_remake = -10**9
    where = side.positions                   # each robot's cell in the graph (its target once it has released)
    moves: dict[int, _Move] = {}             # robot -> its move in flight
    owed_since: dict[int, int] = {}          # robot -> sub-tick from which it could make its next move
    pinned: set[int] = set()                 # robots pinned in the current window
    released_in: dict[int, int] = {}         # robot -> the tick of its last release
    refused: set[int] = set()                # overdue robots no pinned window was found for (until they move)
    kept_at: dict[int, int] = {}             # overdue robot -> sub-tick a pin was judged slower than waiting
    held_since: dict[int, int] = {}          # held robot -> sub-tick its hold was first seen
    goals0 = side.goals()
    one_shot_goal = [None if side.lifelong else tuple(g) for g in goals0]
    # A one-shot search hands over its whole plan, as the graph's expert does (nodes/window_reply.py): windows of it
    # re-searched from where the robots were committed (never a state of the plan: they run at their own pace)
    # went round in circles, and robots never got home without delays.
    whole = not side.lifelong and one_shot_search(planner) is not None
    length = WHOLE_PLAN if whole else window
    complete = False                          # the window takes every robot to its goal (no re-make at half-time)
    on_goal = [0 if one_shot_goal[i] == where[i] else None for i in range(n)]
    sub = 0

    def finish_guess(g: TemporalPlanGraph, stay: set[int]) -> list[float]:
        """Each robot's finish in sub-ticks from now along ``g`` if nothing more went wrong, a held robot's hold
        guessed to last ``hold_guess`` times what it has lasted (at least a move time): the executor does not
        know how long a hold lasts. ``stay``: robots pinned in ``g``, whose way home is what the current window
        had left for them, once free."""
        dur = [delays.move_ticks(i) * S for i in range(n)]
        rel = [_release_point(d, opts.release_share) for d in dur]
        free_at, started = [0.0] * n, [None] * n
        for i in range(n):
            hold = max(sub - held_since.get(i, sub), S) * opts.hold_guess if delays.held(i) else 0.0
            m = moves.get(i)
            if m is not None and not m.released:
                started[i] = hold - m.done
            else:
                free_at[i] = hold + (m.duration - m.done if m is not None else 0)
        out = finish_times(g, free_at, dur, rel, started)
        for i in stay:
            out[i] = free_at[i] + (started[i] or 0) + (len(graph.visits[i]) - 1 - graph.progress[i]) * dur[i]
        return out

    def pin_pays(pinned_graph: TemporalPlanGraph, pin: set[int]) -> bool:
        """Whether the window with ``pin`` pinned would finish the fleet sooner than waiting in the current one
        (the slowest robot's guessed finish)."""
        return max(finish_guess(pinned_graph, pin)) < max(finish_guess(graph, set()))

    def remake(pin: set[int], judge: bool = False) -> None:
        nonlocal graph, goals_of_window, last_remake, pinned, complete
        goals = side.goals()
        committed = [m.target if (m := moves.get(i)) is not None and not m.released else where[i]
                     for i in range(n)]
        def graph_of(paths) -> TemporalPlanGraph:
            if committed != where:   # moves short of their release point are the new window's first step
                paths = [[where[i]] + list(p) for i, p in enumerate(paths)]
            return TemporalPlanGraph.from_paths(paths)

        t0 = time.perf_counter()
        paths, new_graph = None, None
        if pin:
            cells = {i: {where[i], committed[i]} for i in pin}
            paths = plan_around(planner, committed, goals, c.ticks, length, side.grid, cells)
            if paths is None:
                c.pins_refused += 1
                refused.update(pin - pinned)
                pin = set()
            else:
                new_graph = graph_of(paths)
                if judge and graph is not None and (pin - pinned) and not pin_pays(new_graph, pin):
                    c.pins_kept += 1
                    for i in pin - pinned:
                        kept_at[i] = sub
                    return
                c.pin_remakes += 1
        if paths is None:
            paths = plan_window(planner, committed, goals, c.ticks, length, side.grid)
        c.plan_s.append(time.perf_counter() - t0)
        complete = whole and all(tuple(p[-1]) == one_shot_goal[i] for i, p in enumerate(paths))
        c.plan_calls += 1
        c.window_remakes += graph is not None
        graph, goals_of_window, last_remake, pinned = new_graph or graph_of(paths), goals, sub, set(pin)
        for i in list(owed_since):
            if i not in moves:
                del owed_since[i]      # owed in the old window; the new one says when it can move

    while not side.done:
        if sub % S == 0:
            _advance_delays(delays, c)
            for i in range(n):
                if delays.held(i):
                    held_since.setdefault(i, sub)
                else:
                    held_since.pop(i, None)
        tick = sub // S
        goals = side.goals()
        free_again = {i for i in pinned if i not in moves and not delays.held(i)}   # rejoins the fleet
        overdue: set[int] = set()
        if opts.pin_after > 0 and graph is not None:
            overdue = {i for i, t in owed_since.items()
                       if i not in pinned and i not in refused and delays.held(i)
                       and sub - kept_at.get(i, -10**9) >= S * opts.rejudge
                       and sub - t > opts.pin_after * S * delays.move_ticks(i)}
            if overdue:
                overdue &= {j for i in range(n) if i not in moves for j in graph.blockers(i)}
        routine = (graph is None or graph.done or (not complete and 2 * graph.executed_moves >= graph.total_moves)
                   or (side.lifelong and goals != goals_of_window and tick - last_remake // S >= opts.goal_gap)
                   or bool(free_again))
        if routine or overdue:
            # a pin alone is weighed against waiting (on a whole plan: its critical path is the makespan; a window's
            # end is no goal, and judged pins of PIBT's windows left a robot short of home); a re-make due anyway
            # takes it
            remake((pinned - free_again) | overdue, judge=opts.judge_pins and whole and not routine)
        # start the moves the graph allows
        for group in graph.ready_groups():
            if any(i in moves for i in group):
                continue
            for i in group:
                owed_since.setdefault(i, sub)
            if any(delays.held(i) for i in group):
                continue
            for i in group:
                d = delays.move_ticks(i) * S
                moves[i] = _Move(where[i], graph.next_cell(i), tuple(group), d, _release_point(d, opts.release_share))
            c.rotation_groups_moved += len(group) > 1
        # one sub-tick of motion
        for i, m in moves.items():
            if m.done < m.duration and not delays.held(i):
                m.done += 1
        for i, m in list(moves.items()):
            # At most one release per robot per tick: the environment sees a cell per tick. A robot whose move was
            # done while its rotation group waited for a held member could otherwise release that move and its next
            # one within one tick (two cells).
            if not m.released and all(moves[j].done >= moves[j].release and released_in.get(j) != tick
                                      for j in m.group):
                for j in m.group:
                    released_in[j] = tick
                    moves[j].released = True
                    graph.advance(j)
                    where[j] = moves[j].target
                    if on_goal[j] is not None:
                        on_goal[j] = None
            if m.released and m.done >= m.duration:
                del moves[i]
                owed_since.pop(i, None)
                refused.discard(i)
                kept_at.pop(i, None)
                if where[i] == one_shot_goal[i]:
                    on_goal[i] = sub + 1
        for i in list(owed_since):
            if i not in moves and graph.next_cell(i) is None:
                owed_since.pop(i)          # nothing left to do in this window
        problems = _occupancy_problems(where, moves)
        c.collisions.extend(f"sub-tick {sub}: {p}" for p in problems)
        sub += 1
        if sub % S == 0:
            waiting = sum(1 for i in range(n) if i not in moves and not delays.held(i)
                          and graph.next_cell(i) is not None)
            c.robot_wait_ticks += waiting
            c.dependency_wait_ticks += waiting > 0
            before = side.positions
            actions = [action_between(before[i], where[i]) for i in range(n)]
            _tick(side, c, actions, list(where))
    # one-shot: the env saw every robot on its goal once it had released its last source; the last ones are
    # still driving onto their goals
    while moves and not side.lifelong:
        if sub % S == 0:
            _advance_delays(delays, c)
        for i, m in list(moves.items()):
            m.done += not delays.held(i)
            if m.done >= m.duration:
                del moves[i]
                if where[i] == one_shot_goal[i]:
                    on_goal[i] = sub + 1
        sub += 1
    return on_goal


def _execute(planner, side, execution: str, delays: DelayModel, window: int, tpg: Optional[TpgOptions]
             ) -> tuple[ExecutionCounters, Optional[list]]:
    check_execution(execution)
    n = len(side.positions)
    if delays.robots != n:
        raise ConfigError(f"delays: the model has {delays.robots} robots, the run {n}")
    c = ExecutionCounters()
    if execution == "lockstep":
        _lockstep(planner, side, delays, c)
        return c, None
    return c, _tpg(planner, side, delays, c, window, tpg or TpgOptions())


def _arrival_metrics(out: dict, on_goal: list, substeps: int) -> None:
    """TPG one-shot: makespan / soc / average_step from when each robot came to rest on its goal (sub-ticks, in
    move times), not from when the env saw it there (its release point); the env's figures stay as ``*_env``."""
    t_max = out["t_max"]
    costs = [t_max if a is None else a / substeps for a in on_goal]
    for k in ("makespan", "soc", "average_step"):
        out[f"{k}_env"] = out[k]
    out["makespan"], out["soc"] = max(costs), sum(costs)
    out["average_step"] = sum(costs) / (len(costs) * t_max)


def run_execution_episode(planner, instance: MAPFInstance, execution: str = "lockstep",
                          delays: Optional[DelayModel] = None, t_max: Optional[int] = None,
                          window: int = DEFAULT_WINDOW, tpg: Optional[TpgOptions] = None) -> dict:
    """One one-shot episode in ticks (``t_max`` in ticks; default the instance's). Returns the environment's
    metrics (``makespan``, ``soc``, ``success_rate``, ... in ticks; ``steps`` = ticks run), the counters, and
    ``run_episode``'s keys (``planner_ms`` over the plan calls, ``positions`` per tick). ``tpg``: the TPG
    executor's options (default ``TpgOptions()``); its makespan and soc are in move times from when each robot
    came to rest on its goal (fractions of a tick with sub-ticks)."""
    t_wall = time.perf_counter()
    side = _OneShot(instance, t_max)
    delays = delays or no_delays(instance.num_agents)
    t0 = time.perf_counter()
    planner.reset(instance)
    reset_s = time.perf_counter() - t0
    opts = tpg or TpgOptions()
    c, on_goal = _execute(planner, side, execution, delays, window, opts)
    out = side.env.metrics().as_dict()
    if on_goal is not None:
        _arrival_metrics(out, on_goal, opts.substeps)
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
                           step_s: float = 1.0, tpg: Optional[TpgOptions] = None) -> dict:
    """A lifelong run of ``ticks`` ticks on ``env`` (a fresh ``LifelongEnv``); ``lifelong_metrics`` in ticks
    (``throughput_per_step`` is per tick, also as ``throughput_per_tick``) plus the counters. With TPG a task
    counts when the env sees its robot on the goal: once it has released its last cell, at most
    ``1 - release_share`` of a move time before it comes to rest there."""
    from .lifelong import lifelong_metrics

    t_wall = time.perf_counter()
    delays = delays or no_delays(env.num_robots)
    planner.reset(env.grid, env.starts)
    c, _ = _execute(planner, _Lifelong(env, ticks), execution, delays, window, tpg)
    out = lifelong_metrics(env, c.plan_s, step_s)
    env_collisions = out["executed_collisions"]   # the env's own count; the re-check's replaces it (both 0)
    out.update(c.as_dict())
    out["env_collisions"] = env_collisions
    out.update({"throughput_per_tick": out["throughput_per_step"], "execution": execution,
                "delays": delay_text(delays.spec), "wall_s": time.perf_counter() - t_wall})
    if hasattr(planner, "stats"):
        out["planner_stats"] = planner.stats()
    return out


def moves_per_robot(positions: Sequence[Sequence[Cell]]) -> list[int]:
    """How many moves each robot made in a run's ``positions`` (one joint position per tick, the start first)."""
    n = len(positions[0]) if positions else 0
    return [sum(tuple(a[i]) != tuple(b[i]) for a, b in zip(positions, positions[1:])) for i in range(n)]


def solo_finish(moves: Sequence[int], delays: DelayModel, t_max: int) -> list[Optional[int]]:
    """The tick at which each robot would have made its ``moves`` alone: no other robot to wait for, held by
    ``delays`` (a fresh model, advanced once per tick as the executors do) whenever it still has moves to make.
    None: not done by ``t_max``. An execution that takes the robots along paths of these lengths cannot finish a
    robot earlier: the max over robots is a floor under its makespan with these delays."""
    if delays.robots != len(moves):
        raise ConfigError(f"delays: the model has {delays.robots} robots, the moves {len(moves)}")
    need = [m * delays.move_ticks(i) for i, m in enumerate(moves)]    # ticks of progress each robot needs
    done: list[Optional[int]] = [0 if k == 0 else None for k in need]
    made = [0] * len(moves)
    for tick in range(1, t_max + 1):
        if all(d is not None for d in done):
            break
        delays.advance(1)
        for i, k in enumerate(need):
            if done[i] is None and not delays.held(i):
                made[i] += 1
                if made[i] == k:
                    done[i] = tick
    return done


def delay_text(spec: DelaySpec) -> str:
    """``P,LO,HI`` as a results row records it (``0``: none)."""
    return "0" if spec.none else f"{spec.rate:g},{spec.lo:g},{spec.hi:g}"


def make_delays(robots: int, spec: DelaySpec | str, seed: int, speed: Optional[Sequence[float]] = None
                ) -> DelayModel:
    """The offline delay model (whole ticks) of a run."""
    if isinstance(spec, str):
        spec = DelaySpec.parse(spec)
    return DelayModel(robots, spec, seed, speed=speed, integer=True)


__all__ = ["DEFAULT_WINDOW", "EXECUTIONS", "RELEASE_SHARE", "STRICT", "ExecutionCounters", "TpgOptions",
           "check_execution", "delay_text", "make_delays", "moves_per_robot", "no_delays",
           "physical_release_share", "run_execution_episode", "run_execution_lifelong", "solo_finish"]
