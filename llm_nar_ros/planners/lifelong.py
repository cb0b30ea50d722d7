"""Every planner on goals that change while the fleet runs (lifelong MAPF).

``LifelongPlanner.reset(grid, starts)``, then ``act(positions, goals, step)`` with ``goals[i]`` a cell or None (a
robot without a task: it holds its cell, and others may push it, PIBT's priority inheritance). Answers obey
the environment's rules (``core.env.resolve_joint_action``), as the one-shot planners' do.

- ``pibt_lns`` (``planners/windowed_lns.py``): WPPL-style, a windowed PIBT plan repaired by LNS every step.
- ``pibt``, ``nar``, ``llm_nar`` decide step by step, keeping PIBT's priorities across goal changes (a robot's
  priority drops back when its goal changes, as PIBT's does on reaching one); ``llm_nar`` restarts the LLM's
  chat with the new goals when one changes (the paper's reset).
- ``lacam``, ``lacam_nar``, ``cbs`` are windowed, like RHCR and WPPL: plan from the current cells to the
  current goals (LaCAM's first plan, within ``time_limit_s``), commit ``commit`` steps of it, and replan when
  the window is spent, a goal changes or the robots are off the plan. A search needs distinct goals: a robot
  without a task, or with the same errand as a robot before it, gets a stand-in goal (its own cell, else the
  nearest free cell nobody targets) for that window. CBS is refused above ``CBS_MAX_ROBOTS``.
"""

from __future__ import annotations

import collections
import time
from types import SimpleNamespace
from typing import Optional, Sequence

import numpy as np

from ..core.distance_cache import DistanceCache, GoalDistanceView
from ..core.env import resolve_joint_action
from ..core.errors import ConfigError
from ..core.grid import ACTION_DELTAS, Cell, GridMap, action_between
from ..core.instance import MAPFInstance
from ..nar.acting import PibtShield

LIFELONG_PLANNERS = ("pibt", "pibt_lns", "nar", "llm_nar", "lacam", "lacam_nar", "cbs")
# pibt_lns's search per step: at most this many LNS rounds, and at most this many seconds (the p95 budget at
# 192 robots is 0.25 s). Under the round cap alone it is deterministic for a seed.
LNS_ITERATIONS = 100
LNS_BUDGET_S = 0.2
# CBS solves each window optimally; past this many robots a window rarely finishes within its budget
# (bench/results: CBS at 16 robots on 20 x 20 maps already needs seconds on dense cells).
CBS_MAX_ROBOTS = 16


def held_goals(positions: Sequence[Cell], goals: Sequence[Optional[Cell]]) -> list[Cell]:
    """Goals with None (no task) replaced by the robot's own cell."""
    return [tuple(p) if g is None else tuple(g) for p, g in zip(positions, goals)]


def _priorities(n: int) -> list[float]:
    """PIBT's tie-break fractions, distinct and below 1 (lower index first)."""
    return [0.4 * (n - i) / (n + 1) for i in range(n)]


class _ShieldedSteps:
    """What pibt, nar and llm_nar share: one PibtShield for the whole run, retargeted on every goal change, and a
    rescue for jams. PIBT is complete only where every edge lies on a cycle; in a map of dead ends (POGEMA's
    random maps have many) robots that must pass each other in a corridor can jam, and the jam grows as robots
    join it (measured: 32 robots on validation-random-seed-001 all stood still from step 176 on). When a robot
    with a task has not come closer to its goal for ``rescue_after`` steps, windowed LaCAM (complete) plans the
    fleet for the next ``rescue_steps`` steps, then the step policy takes over again."""

    rescue_after = 32
    rescue_steps = 16
    rescue_share = 0.0
    rescue_time_limit_s = 0.2
    # Past this many robots the rescue is off: one windowed LaCAM* call for the whole fleet costs more than a
    # step's budget there (LoRR's warehouse, 1,000 robots: steps of 14 s at the 95th percentile with it, under
    # load), and a jam is local to a few of them.
    rescue_max_robots = 256

    def reset(self, grid: GridMap, starts: Sequence[Cell]) -> None:
        self.grid = grid
        self.cache = DistanceCache(grid)
        starts = [tuple(map(int, s)) for s in starts]
        self.view = GoalDistanceView(self.cache, starts)
        self.shield = PibtShield(grid, starts, _priorities(len(starts)), rng=np.random.default_rng(self.seed),
                                 distances=self.view, escape=self.escape)
        self.best = [0] * len(starts)     # each robot's least distance to its current goal so far
        self.stalled = [0] * len(starts)  # steps since that distance last fell
        self.rescue = None
        self.rescue_left = self.rescues = self.rescue_steps_taken = 0

    def _retarget(self, positions: Sequence[Cell], goals: Sequence[Optional[Cell]]) -> list[Cell]:
        g = held_goals(positions, goals)
        changed = set(self.view.set_goals(g))
        for i in changed:
            p = self.shield.priority[i]
            self.shield.priority[i] = p - int(p)   # a new goal: back to the tie-break, as on reaching one
        self.shield.goals = g
        if self.shield.escaping:
            self.shield.escaping.clear()
        for i, pos in enumerate(positions):
            d = self.view.at(i, pos)
            if i in changed or d < self.best[i] or d <= 0:
                self.best[i], self.stalled[i] = d, 0
            else:
                self.stalled[i] += 1
        return g

    def act(self, positions: Sequence[Cell], goals: Sequence[Optional[Cell]], step: int) -> list[int]:
        positions = [tuple(map(int, p)) for p in positions]
        g = self._retarget(positions, goals)
        if (not self.rescue_left and self.rescue_after and len(positions) <= self.rescue_max_robots
                and self._jammed()):
            if self.rescue is None:
                self.rescue = WindowedLifelong("lacam", commit=5, time_limit_s=self.rescue_time_limit_s,
                                               seed=self.seed, replan_on_goal_change=False)
                self.rescue.reset(self.grid, positions)
            self.rescue.plan = None
            self.rescue_left, self.rescues = self.rescue_steps, self.rescues + 1
            self.stalled = [0] * len(positions)
        if self.rescue_left:
            self.rescue_left -= 1
            self.rescue_steps_taken += 1
            return self.rescue.act(positions, goals, step)
        return self._decide(positions, g, step)

    def _jammed(self) -> bool:
        """A rescue is due: at least ``rescue_share`` of the robots (one robot at least) stalled that long."""
        stalled = sum(1 for k in self.stalled if k >= self.rescue_after)
        return stalled > 0 and stalled >= self.rescue_share * len(self.stalled)

    def stats(self) -> dict:
        return {"distance_maps": self.cache.computed, "escapes": self.shield.escapes, "rescues": self.rescues,
                "rescue_steps": self.rescue_steps_taken}


class PibtLifelong(_ShieldedSteps):
    name = "pibt"

    def __init__(self, seed: int = 0, escape: bool = True, rescue_after: int = _ShieldedSteps.rescue_after,
                 rescue_steps: int = _ShieldedSteps.rescue_steps, rescue_share: float = _ShieldedSteps.rescue_share):
        self.seed, self.escape, self.rescue_after, self.rescue_steps = seed, escape, rescue_after, rescue_steps
        self.rescue_share = rescue_share

    def _decide(self, positions: list[Cell], goals: list[Cell], step: int) -> list[int]:
        prefs = np.full((len(positions), 5), -1e9)
        width, free = self.grid.width, ~self.grid.blocked
        h = self.grid.height
        for i, (x, y) in enumerate(positions):
            flat = self.view._flat[i]
            for a, (dx, dy) in enumerate(ACTION_DELTAS):
                cx, cy = x + dx, y + dy
                if 0 <= cx < width and 0 <= cy < h and free[cy, cx]:
                    # A tie: moving beats waiting, then action order (up, down, left, right). Random ties, or a
                    # penalty on occupied cells, measured worse on POGEMA (random-64, 6 maps: 2.96 and 3.00
                    # against 3.54): a fixed order acts like a traffic rule.
                    prefs[i, a] = -flat[cy * width + cx] - (0.5 if a == 0 else 0.0)
        _, executed, _, _ = resolve_joint_action(self.grid, positions, self.shield(positions, prefs))
        return executed


class NarLifelong(_ShieldedSteps):
    """The GNN-NAR (shielded acting by default) on changing goals."""

    name = "nar"

    def __init__(self, seed: int = 0, escape: bool = True, rescue_after: int = _ShieldedSteps.rescue_after,
                 **nar_options):
        from .nar import NarPlanner

        self.seed, self.escape, self.rescue_after = seed, escape, rescue_after
        self.nar = NarPlanner(seed=seed, escape=escape, **nar_options)

    def reset(self, grid: GridMap, starts: Sequence[Cell]) -> None:
        super().reset(grid, starts)
        nar = self.nar
        nar.instance = SimpleNamespace(grid=grid, goals=list(self.view.goals))
        nar.dist = self.view
        nar.rng = np.random.default_rng(self.seed)
        if not nar.spare_parked:
            self.shield.distances = None
        nar.shield = self.shield

    def _decide(self, positions: list[Cell], goals: list[Cell], step: int) -> list[int]:
        self.nar.instance.goals = goals
        return self.nar.act(positions, step)


class LlmNarLifelong(NarLifelong):
    """LLM-NAR on changing goals: the LLM's chat restarts with the new goals whenever one changes."""

    name = "llm_nar"

    def __init__(self, backend, seed: int = 0, escape: bool = True, t_max: int = 256,
                 rescue_after: int = _ShieldedSteps.rescue_after, **options):
        from .llm_nar import LlmNarPlanner

        self.seed, self.escape, self.t_max, self.rescue_after = seed, escape, t_max, rescue_after
        self.inner = LlmNarPlanner(backend, **options)
        self.inner.seed = seed
        self.nar = self.inner.nar
        self.sessions = 0
        self.llm_totals: dict[str, int] = {}

    def reset(self, grid: GridMap, starts: Sequence[Cell]) -> None:
        super().reset(grid, starts)
        self.inner.decider.instance = self.nar.instance
        self.inner.instance = self.nar.instance
        self._goals: Optional[list[Cell]] = None

    def _open(self, positions: list[Cell], goals: list[Cell]) -> None:
        from ..llm.local_session import open_session

        p = self.inner
        if p.session is not None:
            for k, v in p.session.stats.as_dict().items():   # the run's LLM counts, over all its chats
                if isinstance(v, int):
                    self.llm_totals[k] = self.llm_totals.get(k, 0) + v
            p.session.close()
        self.sessions += 1
        p.session = open_session(p.backend, self.grid, positions, goals, self.t_max, prompt=p.prompt,
                                 rounds_per_session=p.m, invalid_rounds=p.k, episode=f"lifelong-{self.sessions}")

    def _decide(self, positions: list[Cell], g: list[Cell], step: int) -> list[int]:
        self.nar.instance.goals = g
        if g != self._goals:
            self._open(positions, g)
            self._goals = g
        return self.inner.act(positions, step)

    def stats(self) -> dict:
        inner = self.inner.stats()
        current = inner.get("llm", {})
        llm = {k: self.llm_totals.get(k, 0) + v for k, v in current.items() if isinstance(v, int)}
        answers = llm.get("answers", 0)
        llm["invalid_rate"] = round(llm.get("invalid_answers", 0) / answers, 4) if answers else 0.0
        return {**super().stats(), "llm_sessions": self.sessions, "llm": llm, "fusion": inner.get("fusion", {})}

    def close(self) -> None:
        self.inner.close()


def distinct_goals(grid: GridMap, positions: Sequence[Cell], goals: Sequence[Optional[Cell]]
                   ) -> tuple[list[Cell], list[int]]:
    """Goals a one-shot search accepts (pairwise distinct), and the robots given a stand-in goal."""
    n = len(positions)
    out: list[Optional[Cell]] = [None] * n
    taken: set[Cell] = set()
    for i, g in enumerate(goals):   # real goals first, in robot order
        if g is not None and tuple(g) not in taken:
            out[i] = tuple(g)
            taken.add(out[i])
    stand_in = [i for i in range(n) if out[i] is None]
    for i in stand_in:
        p = tuple(positions[i])
        if p not in taken:
            out[i] = p
        else:   # the nearest free cell nobody targets
            seen, queue = {p}, collections.deque([p])
            while queue:
                u = queue.popleft()
                if u not in taken:
                    out[i] = u
                    break
                for v in grid.neighbours(u):
                    if v not in seen:
                        seen.add(v)
                        queue.append(v)
            else:
                out[i] = p
        taken.add(out[i])
    return out, stand_in


class WindowedLifelong:
    """Windowed replanning (``lacam``, ``lacam_nar``, ``cbs``): plan, commit ``commit`` steps, replan."""

    def __init__(self, name: str, commit: int = 5, time_limit_s: float = 1.0, seed: int = 0,
                 checkpoint=None, threads: int = 1, replan_on_goal_change: bool = True):
        if name not in ("lacam", "lacam_nar", "cbs"):
            raise ConfigError(f"windowed planner {name!r} unknown (lacam, lacam_nar, cbs)")
        if commit < 1:
            raise ConfigError(f"commit must be >= 1, got {commit}")
        self.name, self.commit, self.time_limit_s, self.seed = name, commit, time_limit_s, seed
        self.checkpoint, self.threads = checkpoint, threads
        # False (the jam rescue): a goal that changes mid-window waits for the window's end, so a big fleet,
        # where some goal changes nearly every step, is not searched again every step.
        self.replan_on_goal_change = replan_on_goal_change
        self.model = None
        if name == "lacam_nar":
            from ..nar.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint

            self.model, _ = load_checkpoint(checkpoint or DEFAULT_CHECKPOINT)

    def reset(self, grid: GridMap, starts: Sequence[Cell]) -> None:
        if self.name == "cbs" and len(starts) > CBS_MAX_ROBOTS:
            raise ConfigError(f"cbs serves at most {CBS_MAX_ROBOTS} robots in lifelong operation (each window "
                              f"is an optimal search); {len(starts)} asked: use lacam, pibt or nar")
        self.grid = grid
        self.cache = DistanceCache(grid)
        self._lists: dict[int, list[int]] = {}
        self.fallback = PibtLifelong(seed=self.seed, rescue_after=0)
        self.fallback.reset(grid, starts)
        self.plan: Optional[list[list[Cell]]] = None
        self.plan_goals: Optional[list] = None
        self.k = 0
        self.replans = self.failed = self.fallback_steps = 0

    def __getstate__(self) -> dict:
        # A snapshot keeps the plan, not the search's distance lists (tens of MB at fleet size; rebuilt on demand).
        return {**self.__dict__, "_lists": {}}

    def _distances(self, goal: Cell) -> list[int]:
        """The search's distance list of a goal, from the run's cache (one search per goal, not per plan)."""
        key = self.grid.index(goal)
        found = self._lists.get(key)
        if found is None:
            if len(self._lists) >= 4096:
                self._lists.clear()
            found = self._lists[key] = [d if d >= 0 else 1 << 30 for d in self.cache.distances(goal).tolist()]
        return found

    def _search(self, positions: list[Cell], goals: list[Cell]) -> Optional[list[list[Cell]]]:
        inst = MAPFInstance(self.grid, tuple(positions), tuple(goals), source="lifelong window")
        if self.name == "cbs":
            from ..core.cbs import CBSOptions, solve_cbs

            res = solve_cbs(inst, CBSOptions(time_limit_s=self.time_limit_s))
        elif self.name == "lacam":
            from ..core.lacam import LaCAMOptions, solve_lacam

            res = solve_lacam(inst, LaCAMOptions(time_limit_s=self.time_limit_s, anytime=False, seed=self.seed),
                              distances=self._distances)
        else:
            from ..core.lacam import LaCAMOptions
            from .lacam import solve_lacam_nar

            res = solve_lacam_nar(inst, LaCAMOptions(time_limit_s=self.time_limit_s, anytime=False,
                                                     seed=self.seed), threads=self.threads, model=self.model,
                                  distances=self._distances)
        return res.paths if res.solved else None

    def act(self, positions: Sequence[Cell], goals: Sequence[Optional[Cell]], step: int) -> list[int]:
        positions = [tuple(map(int, p)) for p in positions]
        goals = [None if g is None else tuple(g) for g in goals]
        stale = (self.plan is None or self.k >= self.commit
                 or (self.replan_on_goal_change and goals != self.plan_goals)
                 or [p[min(self.k, len(p) - 1)] for p in self.plan] != positions)
        if stale:
            self.replans += 1
            self.plan = self._search(positions, distinct_goals(self.grid, positions, goals)[0])
            self.plan_goals, self.k = goals, 0
            if self.plan is None:
                self.failed += 1
        if self.plan is None:   # no plan within the budget: one PIBT step (complete for this step's safety)
            self.fallback_steps += 1
            return self.fallback.act(positions, goals, step)
        self.k += 1
        actions = [action_between(p, path[min(self.k, len(path) - 1)]) for p, path in zip(positions, self.plan)]
        _, executed, _, _ = resolve_joint_action(self.grid, positions, actions)
        return executed

    def stats(self) -> dict:
        return {"replans": self.replans, "failed_searches": self.failed, "fallback_steps": self.fallback_steps}


def make_lifelong_planner(name: str, seed: int = 0, **options):
    """A lifelong planner by name (``LIFELONG_PLANNERS``). Options: ``escape`` (pibt, nar, llm_nar);
    ``checkpoint``, ``acting`` (nar); ``backend`` plus the LLM-NAR options (llm_nar); ``commit``,
    ``time_limit_s`` (lacam, lacam_nar, cbs)."""
    if name == "pibt":
        return PibtLifelong(seed=seed, **options)
    if name == "pibt_lns":
        from .windowed_lns import PibtLnsLifelong

        options.setdefault("max_iterations", LNS_ITERATIONS)
        options.setdefault("budget_s", LNS_BUDGET_S)
        return PibtLnsLifelong(seed=seed, **options)
    if name == "nar":
        return NarLifelong(seed=seed, **options)
    if name == "llm_nar":
        from ..llm.backends import make_backend

        backend = options.pop("backend", "embedded")
        if isinstance(backend, str):
            backend = make_backend(backend, **options.pop("backend_options", {}))
        return LlmNarLifelong(backend, seed=seed, **options)
    if name in ("lacam", "lacam_nar", "cbs", "expert"):
        return WindowedLifelong("cbs" if name == "expert" else name, seed=seed, **options)
    raise ConfigError(f"unknown lifelong planner {name!r} (known: {', '.join(LIFELONG_PLANNERS)})")


def timed_act(planner, positions, goals, step) -> tuple[list[int], float]:
    t0 = time.perf_counter()
    actions = planner.act(positions, goals, step)
    return actions, time.perf_counter() - t0
