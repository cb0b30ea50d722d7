"""core/stamps: which sample of a robot to keep, and what counts as fresh, across a clock that jumps back."""

from llm_nar_ros.core.stamps import describe_age, fresh, replaces, speed_scale


def test_a_newer_sample_replaces_and_a_slightly_older_one_does_not():
    assert replaces(10.0, 10.0, 0.5) and replaces(10.0, 10.2, 0.5)
    assert not replaces(10.0, 9.6, 0.5)            # reordered in transport


def test_a_much_older_sample_is_a_new_clock_and_replaces():
    assert replaces(100.0, 90.0, 0.5)


def test_fresh_is_bounded_on_both_sides():
    assert fresh(10.0, 9.6, 0.5) and fresh(10.0, 10.4, 0.5)
    assert fresh(10.0, 11.5, 0.5)                  # the reader's /clock lags on a busy machine: still fresh
    assert not fresh(10.0, 9.4, 0.5)               # old
    assert not fresh(10.0, 20.0, 0.5)              # from a clock the graph has left


def test_describe_age_says_which_way():
    assert describe_age(10.0, 9.38) == "0.62 s old"
    assert describe_age(10.0, 14.1).startswith("4.10 s ahead of the graph clock")


def test_speed_scale_falls_from_half_the_bound_to_zero():
    assert speed_scale(10.0, 9.9, 0.4) == 1.0
    assert speed_scale(10.0, 9.8, 0.4) == 1.0
    assert abs(speed_scale(10.0, 9.7, 0.4) - 0.5) < 1e-9
    assert speed_scale(10.0, 9.6, 0.4) == 0.0 and speed_scale(10.0, 9.0, 0.4) == 0.0
    assert speed_scale(10.0, 10.5, 0.4) == 1.0     # ahead: the reader's clock lags, the pose is new
    assert speed_scale(10.0, 13.0, 0.4) == 0.0     # from a clock the graph has left
