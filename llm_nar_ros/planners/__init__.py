"""One interface for every policy: the state of a step in, one action per robot out.

``Planner.reset(instance)`` starts an episode; ``Planner.act(positions, step)`` returns the joint action
(indices into ``core.grid.ACTIONS``). Planners apply the environment's conflict rules themselves before
answering, so what they publish is executable as is; the dispatcher checks again.
"""

from __future__ import annotations

from typing import Protocol, Sequence

from ..core.grid import Cell
from ..core.instance import MAPFInstance


class Planner(Protocol):
    name: str

    def reset(self, instance: MAPFInstance) -> None: ...

    def act(self, positions: Sequence[Cell], step: int) -> list[int]: ...
