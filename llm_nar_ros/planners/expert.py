"""The optimal CBS expert as a planner: plan once, follow the plan, replan when the robots drift."""

from __future__ import annotations

from dataclasses import replace
from typing import Optional, Sequence

from ..core.cbs import CBSOptions, CBSResult, solve_cbs
from ..core.env import resolve_joint_action
from ..core.errors import MapError
from ..core.grid import Cell
from ..core.instance import MAPFInstance
from ..core.plan import plan_actions


class ExpertPlanner:
    """Follows an optimal CBS plan; at a state off the plan it replans from the current cells."""

    name = "expert"

    def __init__(self, options: CBSOptions | None = None):
        self.options = options or CBSOptions(time_limit_s=5.0)
        self.instance: Optional[MAPFInstance] = None
        self.paths: Optional[list[list[Cell]]] = None
        self.plan_start = 0          # the step at which the current plan's time 0 was
        self.replans = 0
        self.failures = 0            # CBS calls that gave up within their budget
        self.last_result: Optional[CBSResult] = None

    def reset(self, instance: MAPFInstance) -> None:
        self.instance = instance
        self.paths = None
        self.replans = self.failures = 0
        self._plan(instance.starts, 0)

    def _plan(self, positions: Sequence[Cell], step: int) -> None:
        try:
            inst = replace(self.instance, starts=tuple(positions))
        except MapError:
            self.paths = None
            self.failures += 1
            return
        self.last_result = self._search(inst)
        if self.last_result.solved:
            self.paths, self.plan_start = self.last_result.paths, step
        else:
            self.paths = None
            self.failures += 1

    def _search(self, instance: MAPFInstance):
        """One plan from the instance's starts (a result with ``solved`` and ``paths``)."""
        return solve_cbs(instance, self.options)

    def expected(self, step: int) -> Optional[list[Cell]]:
        """Where the plan puts every robot at ``step`` (None without a plan)."""
        if self.paths is None:
            return None
        t = step - self.plan_start
        return [p[min(max(t, 0), len(p) - 1)] for p in self.paths]

    def remaining_paths(self, step: int) -> Optional[list[list[Cell]]]:
        """Each robot's planned cells from ``step`` to the end of its path (None without a plan)."""
        if self.paths is None:
            return None
        t = step - self.plan_start
        return [list(p[min(max(t, 0), len(p) - 1):]) for p in self.paths]

    def act(self, positions: Sequence[Cell], step: int) -> list[int]:
        if self.instance is None:
            raise RuntimeError("act() before reset()")
        positions = [tuple(p) for p in positions]
        if self.expected(step) != positions:
            self.replans += 1
            self._plan(positions, step)
        if self.paths is None:
            return [0] * len(positions)  # no plan within the budget: everyone stays
        actions = plan_actions(self.paths, step - self.plan_start)
        # The plan is conflict-free; the rules are applied anyway so that nothing else is ever published.
        _, executed, _, _ = resolve_joint_action(self.instance.grid, positions, actions)
        return executed
