"""LaCAM* as a planner (``lacam``), and LaCAM* whose PIBT moves are ordered by the GNN-NAR (``lacam_nar``).

Both plan once, follow the plan and replan from the current cells when the robots drift, like the CBS
expert; unlike CBS they stay complete and fast at hundreds of robots. ``lacam_nar`` asks the network for its
action scores once per configuration the search completes (LaGAT-style guidance: the learned policy proposes,
the search keeps completeness); ``NarGuide`` caches them per configuration, since the search revisits.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from ..core.instance import MAPFInstance
from ..core.lacam import Guide, LaCAM, LaCAMOptions, LaCAMResult, solve_lacam
from .expert import ExpertPlanner


# Network time the guide may spend, as a share of the search's time limit. Each inference costs tens of ms
# here, so at 256 robots a fully guided search found its first plan after 17-28 s (warehouse, 30 s budget: 2
# of 5 none at all) where PIBT's own order takes under 0.4 s. Past the share the search goes on unguided
# (completeness is the search's either way) and the rest of the budget refines.
GUIDE_SHARE = 0.2


class NarGuide:
    """The GNN-NAR's logits (agents x 5, ``core.grid.ACTIONS`` order) for a configuration of cell ids; None
    (no advice) for a new configuration once ``budget_s`` seconds of inference are spent."""

    def __init__(self, instance: MAPFInstance, checkpoint: Optional[str | Path] = None, threads: int = 1,
                 model=None, cache_size: int = 4096, budget_s: float = float("inf")):
        from ..nar.checkpoint import DEFAULT_CHECKPOINT
        from .nar import NarPlanner

        self.nar = NarPlanner(checkpoint or DEFAULT_CHECKPOINT, acting="greedy", threads=threads, model=model)
        self.nar.reset(instance)
        self.cell = instance.grid.cell
        self.cache: dict[tuple, np.ndarray] = {}
        self.cache_size = cache_size
        self.calls = self.inferences = 0
        self.budget_s, self.spent_s = budget_s, 0.0

    def __call__(self, config: Sequence[int]) -> Optional[np.ndarray]:
        self.calls += 1
        key = tuple(config)
        scores = self.cache.get(key)
        if scores is None:
            if self.spent_s >= self.budget_s:
                return None
            if len(self.cache) >= self.cache_size:
                self.cache.clear()     # the search moves on; old configurations are rarely asked again
            t0 = time.perf_counter()
            logits, _ = self.nar.infer([self.cell(v) for v in config])
            self.spent_s += time.perf_counter() - t0
            scores = self.cache[key] = logits
            self.inferences += 1
        return scores


def solve_lacam_nar(instance: MAPFInstance, options: LaCAMOptions | None = None,
                    checkpoint: Optional[str | Path] = None, threads: int = 1, model=None,
                    guide_share: float = GUIDE_SHARE, **overrides) -> LaCAMResult:
    """LaCAM* guided by the GNN-NAR, the guide never in the way of the first plan.

    With ``anytime`` (the default), PIBT's own order finds a first plan first (tenths of a second at hundreds
    of robots, where the network's inferences took seconds); then a search guided for ``guide_share`` of the
    time limit looks for a cheaper one; then, as in solve_lacam, best-of-k PIBT searches for up to a third of
    the time left; the cheapest plan is refined by LNS for the rest of the budget.
    ``stats`` gains the guide's calls, network inferences and seconds, and ``guided_soc`` / ``unguided_soc``
    (the two first plans). Without ``anytime``, one search guided for its share (then by distances alone)
    returns its first plan."""
    from dataclasses import replace

    distances = overrides.pop("distances", None)     # a caller's distance cache (core.lacam.LaCAM's)
    options = replace(options or LaCAMOptions(), **overrides)
    if not options.anytime:
        # First-solution mode (--first-solution, lifelong windows): one search, guided for its share and on by
        # distances alone after that, so its first plan is the plan returned.
        guide = NarGuide(instance, checkpoint, threads=threads, model=model,
                         budget_s=guide_share * options.time_limit_s)
        result = solve_lacam(instance, options, guide, distances)
        result.stats.update({"guide_calls": guide.calls, "nar_inferences": guide.inferences,
                             "guide_s": round(guide.spent_s, 3), "guide_budget_s": guide.budget_s,
                             "started_from": "guided search"})
        return result
    t0 = time.perf_counter()
    deadline = t0 + options.time_limit_s
    search = LaCAM(instance, options, distances=distances)
    known = {instance.grid.cell(g): d for g, d in zip(search.goals, search.dist)}
    distances = known.__getitem__            # the tables once, for all three searches
    first = LaCAM(instance, replace(options, anytime=False), distances=distances)
    plain = first.solve()
    if plain.first_solution_s is not None:
        plain.first_solution_s += first.created - t0     # counted from the start, tables included
    guide = NarGuide(instance, checkpoint, threads=threads, model=model,
                     budget_s=guide_share * options.time_limit_s)
    start, guided = plain, None
    left = deadline - time.perf_counter()
    if plain.solved and left > 0 and guide_share > 0:
        guided = LaCAM(instance, replace(options, anytime=False, time_limit_s=min(left, guide.budget_s + 1e-3)),
                       guide, distances).solve()
        if guided.solved and guided.soc < plain.soc:
            start = guided
    if not plain.solved:
        result = plain
    elif options.refine_with == "lns":
        start.first_solution_s, start.first_soc = plain.first_solution_s, plain.first_soc
        if options.scatter == "anytime":      # best-of-k PIBT searches, as solve_lacam's (core/lacam.py)
            start = search.second_plan(start, t0, deadline)
        result = search.refine(start, t0, deadline)
    else:   # LaCAM*'s own refinement, guided, for the rest of the budget (a proof of optimality, if it ends)
        result = solve_lacam(instance, replace(options, time_limit_s=max(1e-3, deadline - time.perf_counter())),
                             guide, distances)
        result.first_solution_s, result.first_soc = plain.first_solution_s, plain.first_soc
    result.runtime_s = time.perf_counter() - t0      # both searches and the refinement
    result.stats.update({"guide_calls": guide.calls, "nar_inferences": guide.inferences,
                         "guide_s": round(guide.spent_s, 3), "guide_budget_s": guide.budget_s,
                         "unguided_soc": plain.soc, "guided_soc": guided.soc if guided else None,
                         "started_from": "guided" if start is guided else "unguided" if start is plain
                         else "second search"})
    return result


class CbsThenLacamPlanner(ExpertPlanner):
    """The expert at any fleet size: CBS (optimal) while it finds a plan within its budget, LaCAM* (complete,
    refined until its own budget) from the first time it does not, for the rest of the episode (a fleet CBS
    could not plan once is rarely easier a step later, and each try costs the whole budget).
    ``used``: the planner of the current plan, "cbs" or "lacam"; ``last_result`` its result."""

    def __init__(self, cbs_options=None, lacam_options: LaCAMOptions | None = None):
        self.cbs_gave_up = False
        self.used: Optional[str] = None
        super().__init__(cbs_options)
        self.lacam_options = lacam_options or LaCAMOptions(time_limit_s=2.0)

    def reset(self, instance: MAPFInstance) -> None:
        self.cbs_gave_up = False
        super().reset(instance)

    def _search(self, instance: MAPFInstance):
        if not self.cbs_gave_up:
            result = super()._search(instance)
            if result.solved or result.status == "infeasible":
                self.used = "cbs"
                return result
            self.cbs_gave_up = True
        self.used = "lacam"
        return solve_lacam(instance, self.lacam_options)


class LacamPlanner(ExpertPlanner):
    """Follows a LaCAM* plan (``guided``: lacam_nar); at a state off the plan it replans from there."""

    def __init__(self, options: LaCAMOptions | None = None, guided: bool = False,
                 checkpoint: Optional[str | Path] = None, threads: int = 1, guide_share: float = GUIDE_SHARE):
        super().__init__()
        self.options = options or LaCAMOptions(time_limit_s=10.0)
        self.guided, self.checkpoint, self.threads, self.guide_share = guided, checkpoint, threads, guide_share
        self.name = "lacam_nar" if guided else "lacam"
        self.model = None
        if guided:  # loaded once, here: a (re)plan must not spend its budget (or a node its heartbeat) on it
            from ..nar.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint

            self.model, _ = load_checkpoint(checkpoint or DEFAULT_CHECKPOINT)

    def _search(self, instance: MAPFInstance) -> LaCAMResult:
        if self.guided:
            return solve_lacam_nar(instance, self.options, self.checkpoint, threads=self.threads, model=self.model,
                                   guide_share=self.guide_share)
        return solve_lacam(instance, self.options)


__all__ = ["GUIDE_SHARE", "CbsThenLacamPlanner", "Guide", "LacamPlanner", "NarGuide", "solve_lacam_nar"]
