"""The delay model: parse errors, measured rates and durations, seeded timelines, integer ticks, speed factors."""

import math
import re

import numpy as np
import pytest

from llm_nar_ros.core.delays import DelayModel, DelaySpec, Hold, parse_hand_hold
from llm_nar_ros.core.errors import ConfigError


def timeline(model: DelayModel, steps: int, dt: float) -> list[Hold]:
    holds = []
    for _ in range(steps):
        holds.extend(model.advance(dt))
    return holds


# --- DelaySpec ---------------------------------------------------------------------------------------------

def test_parse_reads_rate_and_range():
    assert DelaySpec.parse("0.02,2,10") == DelaySpec(0.02, 2.0, 10.0)
    assert DelaySpec.parse(" 0.5 , 1 , 1 ") == DelaySpec(0.5, 1.0, 1.0)


@pytest.mark.parametrize("text", ["", "0", "  ", "0,2,10"])
def test_parse_no_delays(text):
    assert DelaySpec.parse(text).none


@pytest.mark.parametrize("text, part", [
    ("x,2,10", "rate"), ("-0.1,2,10", "rate"), ("nan,2,10", "rate"),
    ("0.02,a,10", "lo"), ("0.02,0,10", "lo"), ("0.02,-1,10", "lo"),
    ("0.02,2,b", "hi"), ("0.02,5,3", "hi"), ("0.02,2,inf", "hi"),
])
def test_parse_errors_name_the_part(text, part):
    with pytest.raises(ConfigError, match=rf"delays: {part} "):
        DelaySpec.parse(text)


@pytest.mark.parametrize("text", ["0.02,2", "0.02,2,10,4", "0.02;2;10", "1"])
def test_parse_wrong_shape(text):
    with pytest.raises(ConfigError, match="P,LO,HI"):
        DelaySpec.parse(text)


# --- rates and durations, measured over many draws ------------------------------------------------------------

def test_continuous_rate_and_durations_match_the_spec():
    rate, lo, hi, dt = 0.05, 2.0, 10.0, 0.1
    model = DelayModel(50, DelaySpec(rate, lo, hi), seed=7)
    holds = timeline(model, 40_000, dt)  # 4000 s x 50 robots
    # holds start only in free time: starts per free robot-second estimate the rate
    held_time = sum(h.duration for h in holds)
    free_time = 50 * 4000.0 - held_time
    measured = len(holds) / free_time
    assert measured == pytest.approx(rate, rel=0.05)  # ~5000 holds: 1.4 % std
    durations = np.array([h.duration for h in holds])
    assert durations.min() >= lo and durations.max() <= hi
    assert durations.mean() == pytest.approx((lo + hi) / 2, rel=0.02)
    assert durations.std() == pytest.approx((hi - lo) / math.sqrt(12), rel=0.05)


def test_integer_mode_is_p_per_tick_with_whole_tick_durations():
    p, lo, hi = 0.02, 2, 10
    model = DelayModel(40, DelaySpec(p, lo, hi), seed=3, integer=True)
    ticks = 20_000
    holds, held_ticks = [], 0
    for _ in range(ticks):
        holds.extend(model.advance(1))
        held_ticks += sum(model.held(i) for i in range(40))
    # a hold of d ticks keeps its robot for exactly d ticks
    assert held_ticks == pytest.approx(sum(h.duration for h in holds), abs=40 * hi)
    free_ticks = 40 * ticks - held_ticks
    assert len(holds) / free_ticks == pytest.approx(p, rel=0.05)  # ~10000 holds
    durations = [h.duration for h in holds]
    assert all(d == int(d) for d in durations)
    assert set(durations) == set(range(lo, hi + 1))  # every whole tick of lo..hi, no other
    counts = np.bincount(np.array(durations, dtype=int))[lo:]
    assert counts.min() > 0.8 * len(durations) / (hi - lo + 1)  # uniform


def test_integer_hold_covers_exactly_its_ticks():
    model = DelayModel(2, DelaySpec(), seed=0, integer=True)
    model.advance(1)
    model.hold(1, 3)
    held = []
    for _ in range(5):
        model.advance(1)
        held.append(model.held(1))
    assert held == [True, True, True, False, False]
    assert not model.held(0)
    assert [h.cause for h in model.released] == [] and model.remaining(1) == 0.0


def test_release_is_reported_once_and_robot_may_be_held_again():
    model = DelayModel(1, DelaySpec(1.0, 2, 2), seed=0, integer=True)  # p = 1: a hold every free tick
    starts, releases = [], []
    for tick in range(7):
        starts += [(tick, h.duration) for h in model.advance(1)]
        releases += [(tick, h.start) for h in model.released]
    assert starts == [(0, 2.0), (2, 2.0), (4, 2.0), (6, 2.0)]
    assert releases == [(2, 0.0), (4, 2.0), (6, 4.0)]


# --- seeded timelines ----------------------------------------------------------------------------------------

def test_same_seed_same_timeline_whatever_is_queried():
    spec = DelaySpec(0.1, 1.0, 3.0)
    quiet = DelayModel(8, spec, seed=11)
    busy = DelayModel(8, spec, seed=11)
    a = timeline(quiet, 2000, 0.05)
    b = []
    for _ in range(2000):
        b.extend(busy.advance(0.05))
        [(busy.held(i), busy.remaining(i), busy.current(i)) for i in range(8)]
    assert a == b and len(a) > 50
    other = timeline(DelayModel(8, spec, seed=12), 2000, 0.05)
    assert other != a


def test_a_hand_hold_leaves_the_other_robots_timeline_alone():
    spec = DelaySpec(0.1, 1.0, 3.0)
    plain, touched = DelayModel(6, spec, seed=5), DelayModel(6, spec, seed=5)
    a = timeline(plain, 100, 0.1)
    b = timeline(touched, 100, 0.1)
    touched.hold(2, 50.0)  # from t = 10 s to 60 s, over any random hold it had
    a += timeline(plain, 1000, 0.1)
    b += timeline(touched, 1000, 0.1)
    assert [h for h in a if h.robot != 2] == [h for h in b if h.robot != 2]
    assert any(h.robot == 2 and 10.0 <= h.start < 60.0 for h in a)
    assert not any(h.robot == 2 and 10.0 - 1e-9 <= h.start < 60.0 - 1e-9 for h in b)


def test_a_rate_change_keeps_the_stream():
    """Draws do not depend on the rate: a model that had no delays, changed live, is on the seed's numbers."""
    spec = DelaySpec(0.2, 1.0, 2.0)
    a = DelayModel(4, DelaySpec(), seed=9)
    b = DelayModel(4, spec, seed=9)
    timeline(a, 300, 0.1)
    assert timeline(b, 300, 0.1)
    a.spec = spec
    later_a = timeline(a, 3000, 0.1)
    later_b = timeline(b, 3000, 0.1)
    # a robot free in both at one interval draws the same from then on: the last 200 s coincide
    assert [h for h in later_a if h.start > 100.0] == [h for h in later_b if h.start > 100.0]
    assert len([h for h in later_a if h.start > 100.0]) > 50


def test_no_delays_never_holds():
    model = DelayModel(10, DelaySpec.parse("0"), seed=1)
    assert timeline(model, 5000, 0.1) == []
    assert not any(model.held(i) for i in range(10))


# --- by hand --------------------------------------------------------------------------------------------------

def test_hand_hold_seconds():
    model = DelayModel(3, DelaySpec(), seed=0)
    timeline(model, 10, 0.02)
    hold = model.hold(1, 0.5)
    assert hold == Hold(1, pytest.approx(0.2), 0.5, "hand")
    assert model.held(1) and not model.held(0)
    assert model.remaining(1) == pytest.approx(0.5)
    steps = 0
    while model.held(1) or steps == 0:
        model.advance(0.02)
        steps += 1
        if model.released:
            break
    assert model.released == [hold]
    assert steps * 0.02 == pytest.approx(0.5 + 0.02)  # released at the start of the first interval after it


def test_hand_hold_keeps_a_longer_running_hold():
    model = DelayModel(1, DelaySpec(), seed=0)
    model.hold(0, 10.0)
    model.hold(0, 1.0)
    assert model.remaining(0) == pytest.approx(10.0)
    model.hold(0, 20.0)
    assert model.remaining(0) == pytest.approx(20.0)


@pytest.mark.parametrize("robot, duration, field", [(3, 1.0, "robot index"), (-1, 1.0, "robot index"),
                                                    (0, 0.0, "duration"), (0, float("nan"), "duration")])
def test_hand_hold_errors(robot, duration, field):
    with pytest.raises(ConfigError, match=field):
        DelayModel(3, DelaySpec(), seed=0).hold(robot, duration)


# --- model errors and speed factors ------------------------------------------------------------------------

def test_integer_mode_refuses_what_ticks_cannot_hold():
    with pytest.raises(ConfigError, match="rate .*<= 1"):
        DelayModel(2, DelaySpec(1.5, 1, 2), seed=0, integer=True)
    with pytest.raises(ConfigError, match="lo..hi"):
        DelayModel(2, DelaySpec(0.1, 1.2, 1.8), seed=0, integer=True)
    with pytest.raises(ConfigError, match="dt must be whole ticks"):
        DelayModel(2, DelaySpec(), seed=0, integer=True).advance(0.5)
    with pytest.raises(ConfigError, match="dt must be"):
        DelayModel(2, DelaySpec(), seed=0).advance(-1.0)


def test_speed_factors():
    model = DelayModel(3, DelaySpec(), seed=0)
    assert model.speed == (1.0, 1.0, 1.0)
    model.speed = [1.0, 0.5, 0.3]
    assert model.speed == (1.0, 0.5, 0.3)
    assert [model.move_ticks(i) for i in range(3)] == [1, 2, 4]  # ceil(1 / factor)
    model.speed = [2.0, 1.0, 1.0 / 3.0]
    assert [model.move_ticks(i) for i in range(3)] == [1, 1, 3]
    model.speed = []
    assert model.speed == (1.0, 1.0, 1.0)


@pytest.mark.parametrize("speed, why", [([1.0, 1.0], "one factor per robot"), ([1.0, 0.0, 1.0], "robot 1"),
                                        ([1.0, 1.0, float("inf")], "robot 2"), ([-1.0, 1, 1], "robot 0")])
def test_speed_factor_errors(speed, why):
    with pytest.raises(ConfigError, match=why):
        DelayModel(3, DelaySpec(), seed=0, speed=speed)


# --- kinematic_sim's hold_robot --------------------------------------------------------------------------------

def test_parse_hand_hold():
    robots = ("limo1", "limo2", "limo_3")
    assert parse_hand_hold("", robots) is None and parse_hand_hold("  ", robots) is None
    assert parse_hand_hold("limo_3:5.0", robots) == (2, 5.0)
    assert parse_hand_hold(" limo1:0.5 ", robots) == (0, 0.5)


@pytest.mark.parametrize("text, why", [("limo1", "expected '<robot>:<seconds>'"), (":5", "expected"),
                                       ("limo9:5", "unknown robot 'limo9'"), ("limo1:x", "seconds > 0"),
                                       ("limo1:0", "seconds > 0"), ("limo1:nan", "seconds > 0")])
def test_parse_hand_hold_errors(text, why):
    with pytest.raises(ConfigError, match=re.escape(why)):
        parse_hand_hold(text, ("limo1", "limo2"))
