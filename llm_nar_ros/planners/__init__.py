"""One interface for every policy: the state of a step in, one action per robot out.

``Planner.reset(instance)`` starts an episode; ``Planner.act(positions, step)`` returns the joint action
(indices into ``core.grid.ACTIONS``). Planners apply the environment's conflict rules themselves before
answering, so what they publish is executable as is; the dispatcher checks again.
"""

from __future__ import annotations

from typing import Protocol, Sequence

from ..core.errors import ConfigError
from ..core.grid import Cell
from ..core.instance import MAPFInstance


class Planner(Protocol):
    name: str

    def reset(self, instance: MAPFInstance) -> None: ...

    def act(self, positions: Sequence[Cell], step: int) -> list[int]: ...


PLANNER_NAMES = ("expert", "nar", "pibt", "llm", "llm_nar", "lacam", "lacam_nar")


def make_planner(name: str, **options) -> Planner:
    """A planner by name: ``expert`` (CBS; ``time_limit_s``) or ``nar`` (GNN-NAR; ``checkpoint``, ``acting``,
    ``seed``, ``temperature``, ``threads``, ...), ``pibt`` (no network: the shield on true distances, a
    baseline) or ``llm`` (``backend`` = "embedded" | "http" | a backend object, ``backend_options``,
    ``rounds_per_session``, ``invalid_rounds``, ``transcript_dir``) or ``llm_nar`` (the same LLM options plus
    ``fusion_checkpoint``, ``nar_checkpoint``, ``acting``, ``close_gates``, ...) or ``lacam`` / ``lacam_nar``
    (LaCAM*, the second guided by the GNN-NAR; ``time_limit_s``, ``anytime``, ``seed``, ``checkpoint``).
    Unknown names raise ConfigError (a ValueError)."""
    if name in ("expert", "cbs"):
        from ..core.cbs import CBSOptions
        from .expert import ExpertPlanner

        return ExpertPlanner(CBSOptions(time_limit_s=float(options.get("time_limit_s", 5.0))))
    if name == "nar":
        from .nar import NarPlanner

        return NarPlanner(**options)
    if name == "llm":
        from ..llm.backends import make_backend
        from .llm import LlmPlanner

        backend = options.pop("backend", "embedded")
        if isinstance(backend, str):
            backend = make_backend(backend, **options.pop("backend_options", {}))
        return LlmPlanner(backend, **options)
    if name == "llm_nar":
        from ..llm.backends import make_backend
        from .llm_nar import LlmNarPlanner

        backend = options.pop("backend", "embedded")
        if isinstance(backend, str):
            backend = make_backend(backend, **options.pop("backend_options", {}))
        return LlmNarPlanner(backend, **options)
    if name in ("lacam", "lacam_nar"):
        from ..core.lacam import LaCAMOptions
        from .lacam import LacamPlanner

        opts = LaCAMOptions(time_limit_s=float(options.get("time_limit_s", 10.0)),
                            anytime=bool(options.get("anytime", True)), seed=int(options.get("seed", 0)))
        from .lacam import GUIDE_SHARE

        return LacamPlanner(opts, guided=name == "lacam_nar", checkpoint=options.get("checkpoint"),
                            threads=int(options.get("threads", 1)),
                            guide_share=float(options.get("guide_share", GUIDE_SHARE)))
    if name == "pibt":
        from .pibt import PibtPlanner

        return PibtPlanner(seed=int(options.get("seed", 0)))
    raise ConfigError(f"unknown planner {name!r} (known: {', '.join(PLANNER_NAMES)})")
