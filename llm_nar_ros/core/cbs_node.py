"""A node of CBS's high-level search tree (``cbs.py`` has the search): the agents' paths, their conflicts and
the constraints added at the node. Its own module so that the mixins of ``CBS`` (``cbs_conflicts.py``,
``cbs_heuristics.py``) can name it without importing the solver they are part of."""

from __future__ import annotations

from typing import Optional


class CBSNode:
    """A node of the high-level search tree: the agents' paths, their conflicts, the constraints added here."""

    __slots__ = ("paths", "soc", "conflicts", "parent", "constraints", "mdds", "h", "order", "choice", "deltas",
                 "cat")

    def __init__(self, paths, conflicts, parent, constraints, mdds):
        self.paths: list[list[int]] = paths
        self.soc = sum(len(p) - 1 for p in paths)
        self.conflicts: list[tuple] = conflicts
        self.parent: Optional[CBSNode] = parent
        self.constraints: tuple = constraints  # ((agent, constraint), ...) added at this node
        self.mdds: dict[int, list] = mdds
        self.h: Optional[int] = None  # computed lazily on first expansion
        self.order = 0
        self.choice: Optional[tuple] = None  # (conflict to split on, its cardinality)
        self.deltas: dict[tuple[int, int], int] = {}  # WDG pair weights, valid lower bounds here
        self.cat = None  # conflict-avoidance table of these paths, built for the first child
