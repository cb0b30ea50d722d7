"""choose_source: the fusion node's choice of what one step acts on, every branch, sync and realtime."""

import pytest

from llm_nar_ros.core.source_choice import Choice, Limits, choose_source, newest_answer

LIMITS = Limits(llm_timeout_s=12.0, nar_timeout_s=3.0, step_budget_s=0.5, llm_max_age_steps=2)
X_L, THETA = "x_l", "theta"        # stand-ins: the choice only passes them on
OK = {"fallback": False, "error": "", "actions": [1, 2]}
FELL = {"fallback": True, "error": "timeout after 10 s", "actions": [0, 0]}
NO_LLM = "no LLM answer within llm_timeout_s 12 s"
NO_XL = "no X_L within nar_timeout_s 3 s"
FELL_WHY = "the LLM fell back (timeout after 10 s)"


def sync(mode, waited=0.0, **inputs):
    return choose_source(mode, inputs, waited, LIMITS)


@pytest.mark.parametrize("mode, waited, inputs, expected", [
    # llm_nar: fused when all three are there, else the NAR once the LLM cannot come, else the LLM, else stay.
    ("llm_nar", 0.1, {"x_l": X_L, "theta": THETA, "llm": OK}, Choice("llm_nar", theta=THETA, x_l=X_L)),
    ("llm_nar", 0.1, {}, None),
    ("llm_nar", 0.1, {"x_l": X_L}, None),
    ("llm_nar", 0.1, {"x_l": X_L, "theta": THETA, "llm": FELL},
     Choice("nar", x_l=X_L, missing="llm", why=FELL_WHY)),
    ("llm_nar", 0.1, {"x_l": X_L, "llm": {**FELL, "error": ""}},
     Choice("nar", x_l=X_L, missing="llm", why="the LLM fell back (backend failure)")),
    ("llm_nar", 0.1, {"x_l": X_L, "llm": OK, "theta_bad": "Theta is 7 wide"},
     Choice("nar", x_l=X_L, missing="llm", why="Theta is 7 wide")),
    ("llm_nar", 12.0, {"x_l": X_L, "theta": THETA}, Choice("nar", x_l=X_L, missing="llm", why=NO_LLM)),
    ("llm_nar", 12.0, {"x_l": X_L, "llm": OK},
     Choice("nar", x_l=X_L, missing="llm", why="no Theta within llm_timeout_s 12 s")),
    ("llm_nar", 3.0, {"theta": THETA, "llm": OK}, Choice("llm", llm=OK, missing="nar", why=NO_XL)),
    ("llm_nar", 3.0, {"llm": FELL}, Choice("stay", missing="llm+nar", why=f"{NO_XL}; {FELL_WHY}")),
    ("llm_nar", 12.0, {}, Choice("stay", missing="llm+nar", why=f"{NO_XL}; {NO_LLM}")),
    ("llm_nar", 3.0, {}, None),                                         # the LLM may still come
    # nar: X_L is enough; without it the LLM's own answer, else stay.
    ("nar", 0.0, {"x_l": X_L, "llm": FELL}, Choice("nar", x_l=X_L)),
    ("nar", 3.0, {"llm": OK}, Choice("llm", llm=OK, missing="nar", why=NO_XL)),
    ("nar", 3.0, {"llm": FELL}, Choice("stay", missing="llm+nar", why=f"{NO_XL}; {FELL_WHY}")),
    ("nar", 3.0, {}, None),
    ("nar", 1.0, {"llm": OK}, None),
    # llm: the LLM's answer; once it failed the NAR, else stay.
    ("llm", 0.0, {"llm": OK}, Choice("llm", llm=OK)),
    ("llm", 0.0, {"llm": FELL, "x_l": X_L}, Choice("nar", x_l=X_L, missing="llm", why=FELL_WHY)),
    ("llm", 12.0, {"x_l": X_L}, Choice("nar", x_l=X_L, missing="llm", why=NO_LLM)),
    ("llm", 3.0, {"llm": FELL}, Choice("stay", missing="llm+nar", why=f"{NO_XL}; {FELL_WHY}")),
    ("llm", 1.0, {"llm": FELL}, None),                                  # X_L may still come
    ("llm", 11.0, {"x_l": X_L}, None),
])
def test_sync(mode, waited, inputs, expected):
    assert sync(mode, waited, **inputs) == expected


def realtime(waited=0.0, step=5, answers=None, **inputs):
    return choose_source("llm_nar", inputs, waited, LIMITS, realtime=True, step=step, answers=answers)


OLD = {"theta": "old theta", "llm": OK}


@pytest.mark.parametrize("waited, inputs, answers, expected", [
    # Without X_L: wait nar_timeout_s, then only this step's own answer may drive, else stay.
    (2.9, {"llm": OK}, None, None),
    (3.0, {"llm": OK}, None, Choice("llm", llm=OK, missing="nar", why=NO_XL, llm_use="fresh")),
    (3.0, {"llm": FELL}, {4: OLD}, Choice("stay", missing="llm+nar", why=f"{NO_XL}; no LLM answer to this step",
                                          llm_use="none")),
    # With X_L: this step's answer fused at once, fresh.
    (0.0, {"x_l": X_L, "theta": THETA, "llm": OK}, {4: OLD},
     Choice("llm_nar", theta=THETA, x_l=X_L, llm_use="fresh", llm_age=0)),
    # Waiting for it within step_budget_s; past it (or once it failed) the newest older answer, stale.
    (0.4, {"x_l": X_L}, {4: OLD}, None),
    (0.4, {"x_l": X_L, "theta": THETA}, {4: OLD}, None),
    (0.5, {"x_l": X_L}, {3: OLD}, Choice("llm_nar", theta="old theta", x_l=X_L, llm_use="stale", llm_age=2)),
    (0.0, {"x_l": X_L, "theta": THETA, "llm": FELL}, {4: OLD},
     Choice("llm_nar", theta="old theta", x_l=X_L, llm_use="stale", llm_age=1)),
    (0.0, {"x_l": X_L, "theta": THETA, "llm": OK, "theta_bad": "Theta is 7 wide"}, {4: OLD},
     Choice("llm_nar", theta="old theta", x_l=X_L, llm_use="stale", llm_age=1)),
    # No usable older answer: the NAR alone, saying why.
    (0.5, {"x_l": X_L}, {2: OLD}, Choice("nar", x_l=X_L, missing="llm", llm_use="none", why=(
        "no LLM answer within step_budget_s 0.5 s and none from the last 2 steps"))),
    (0.0, {"x_l": X_L, "theta_bad": "Theta is 7 wide"}, None,
     Choice("nar", x_l=X_L, missing="llm", why="Theta is 7 wide", llm_use="none")),
    (0.0, {"x_l": X_L, "llm": FELL}, None, Choice("nar", x_l=X_L, missing="llm", why=FELL_WHY, llm_use="none")),
])
def test_realtime(waited, inputs, answers, expected):
    assert realtime(waited, answers=answers, **inputs) == expected


def test_realtime_applies_only_when_asked():
    inputs = {"x_l": X_L}
    assert choose_source("llm_nar", inputs, 0.5, LIMITS, step=5, answers={4: OLD}) is None   # sync waits
    assert realtime(0.5, answers={4: OLD}, **inputs).llm_use == "stale"


def test_newest_answer_takes_the_newest_complete_usable_answer_before_the_step():
    answers = {1: OLD, 2: {"theta": "t2"}, 3: {"theta": "t3", "llm": FELL}, 5: OLD, 6: OLD}
    assert newest_answer(answers, 5, 4) == (4, OLD)           # 2 lacks its actions, 3 fell back, 5 is not before
    assert newest_answer(answers, 5, 3) is None               # 1 is too old
    assert newest_answer({}, 5, 2) is None
    assert newest_answer({4: OLD, 3: {"theta": "t", "llm": OK}}, 5, 2) == (1, OLD)
