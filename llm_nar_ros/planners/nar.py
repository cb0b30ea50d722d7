"""The GNN-NAR planner among the planners (``make_planner("nar")``); it lives in ``nar/planner.py`` beside the
network it runs, so that the NAR's own pipelines (``nar/aggregate.py``) roll it out without importing upwards."""

from ..nar.planner import NarPlanner

__all__ = ["NarPlanner"]
