"""The fusion node's choice of source for one step (no ROS, no torch): which inputs to act on, or wait.

``choose_source`` looks at the inputs of the step that arrived so far (``x_l``, ``theta``, ``theta_bad``: why
a Theta does not fit, ``llm``: the mapf/llm/actions payload), how long the step has waited and the node's
limits, and answers ``None`` (wait) or a ``Choice``: the source (``llm_nar``, ``nar``, ``llm`` or ``stay``),
the inputs to pass the decider, what was missing and why. The waits and the realtime timing are explained in
``nodes/fusion.py``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional


@dataclass(frozen=True)
class Limits:
    """The fusion node's waits (seconds, from the state's arrival) and how old an LLM answer may be."""

    llm_timeout_s: float
    nar_timeout_s: float
    step_budget_s: float = 0.5
    llm_max_age_steps: int = 2


@dataclass(frozen=True)
class Choice:
    """What one step acts on: ``source`` and the inputs for it; ``missing`` ("llm", "nar", "llm+nar") and
    ``why`` when it is degraded; ``llm_use`` (fresh, stale, none) and ``llm_age`` in realtime (None in sync:
    the node derives them from the source)."""

    source: str
    theta: Any = None
    x_l: Any = None
    llm: Optional[dict] = None
    missing: str = ""
    why: str = ""
    llm_use: Optional[str] = None
    llm_age: Optional[int] = None


def newest_answer(answers: dict, step: int, max_age: int) -> Optional[tuple[int, dict]]:
    """(age in steps, inputs) of the newest usable LLM answer to a state before ``step`` (``answers``: step ->
    {"theta", "llm"}): both parts there, not a fallback, at most ``max_age`` steps old."""
    for k in sorted(answers, reverse=True):
        a = answers[k]
        if k < step and step - k <= max_age and "theta" in a and "llm" in a and not a["llm"]["fallback"]:
            return step - k, a
    return None


def choose_source(mode: str, inputs: dict, waited: float, limits: Limits, *, realtime: bool = False,
                  step: int = 0, answers: Optional[dict] = None) -> Optional[Choice]:
    """The source of the current step, or None while what ``mode`` needs may still come.

    ``realtime`` (llm_nar mode only): act once X_L is there, fusing this step's LLM answer if it comes within
    ``step_budget_s``, else the newest of ``answers`` at most ``llm_max_age_steps`` before ``step``, else the
    NAR alone. Otherwise (sync) each mode waits for its own inputs up to its timeouts.
    """
    if realtime:
        return _realtime(inputs, waited, limits, step, answers or {})
    nar_late, llm_late = waited >= limits.nar_timeout_s, waited >= limits.llm_timeout_s
    x_l, theta, llm = inputs.get("x_l"), inputs.get("theta"), inputs.get("llm")
    llm_ok = llm is not None and not llm["fallback"]
    # Why the LLM cannot be fused (None while it may still come).
    llm_failed = None
    if llm is not None and llm["fallback"]:
        llm_failed = f"the LLM fell back ({llm['error'] or 'backend failure'})"
    elif llm_late and not llm_ok:
        llm_failed = f"no LLM answer within llm_timeout_s {limits.llm_timeout_s:g} s"
    fuse_failed = llm_failed
    if fuse_failed is None and "theta_bad" in inputs:
        fuse_failed = inputs["theta_bad"]
    elif fuse_failed is None and llm_late and theta is None:
        fuse_failed = f"no Theta within llm_timeout_s {limits.llm_timeout_s:g} s"
    nar_missing = f"no X_L within nar_timeout_s {limits.nar_timeout_s:g} s"

    if mode == "llm_nar":
        if x_l is not None and theta is not None and llm_ok:
            return Choice("llm_nar", theta=theta, x_l=x_l)
        if x_l is not None and fuse_failed:
            return Choice("nar", x_l=x_l, missing="llm", why=fuse_failed)
        if x_l is None and nar_late:
            if llm_ok:
                return Choice("llm", llm=llm, missing="nar", why=nar_missing)
            if llm_failed:
                return Choice("stay", missing="llm+nar", why=f"{nar_missing}; {llm_failed}")
    elif mode == "nar":
        if x_l is not None:
            return Choice("nar", x_l=x_l)
        if nar_late:
            if llm_ok:
                return Choice("llm", llm=llm, missing="nar", why=nar_missing)
            if llm_failed:
                return Choice("stay", missing="llm+nar", why=f"{nar_missing}; {llm_failed}")
    else:  # llm
        if llm_ok:
            return Choice("llm", llm=llm)
        if llm_failed:
            if x_l is not None:
                return Choice("nar", x_l=x_l, missing="llm", why=llm_failed)
            if nar_late:
                return Choice("stay", missing="llm+nar", why=f"{nar_missing}; {llm_failed}")
    return None


def _realtime(inputs: dict, waited: float, limits: Limits, step: int, answers: dict) -> Optional[Choice]:
    x_l, theta, llm = inputs.get("x_l"), inputs.get("theta"), inputs.get("llm")
    if x_l is None:
        if waited < limits.nar_timeout_s:
            return None
        nar_missing = f"no X_L within nar_timeout_s {limits.nar_timeout_s:g} s"
        # Without X_L only this step's own LLM answer may drive (an older one would act on a stale state).
        if llm is not None and not llm["fallback"]:
            return Choice("llm", llm=llm, missing="nar", why=nar_missing, llm_use="fresh")
        return Choice("stay", missing="llm+nar", why=f"{nar_missing}; no LLM answer to this step", llm_use="none")
    if theta is not None and llm is not None and not llm["fallback"] and "theta_bad" not in inputs:
        return Choice("llm_nar", theta=theta, x_l=x_l, llm_use="fresh", llm_age=0)
    this_failed = (llm is not None and llm["fallback"]) or "theta_bad" in inputs
    if waited < limits.step_budget_s and not this_failed:
        return None
    older = newest_answer(answers, step, limits.llm_max_age_steps)
    if older is not None:
        age, a = older
        return Choice("llm_nar", theta=a["theta"], x_l=x_l, llm_use="stale", llm_age=age)
    if "theta_bad" in inputs:
        why = inputs["theta_bad"]
    elif llm is not None and llm["fallback"]:
        why = f"the LLM fell back ({llm['error'] or 'backend failure'})"
    else:
        why = (f"no LLM answer within step_budget_s {limits.step_budget_s:g} s and none from the last "
               f"{limits.llm_max_age_steps} steps")
    return Choice("nar", x_l=x_l, missing="llm", why=why, llm_use="none")
