"""Pose stamps in the graph's clock: which of two samples of one robot to keep, and whether a stamp is fresh.

A clock source that starts again (a restarted simulator under ``--speedup``, a bag played from its start)
makes the graph's clock jump back: its new samples are stamped *before* the last ones of the old clock. A
sample older than the newest by no more than ``jump_s`` is a reordering and is dropped; one older by more is
a new clock and replaces the old sample (dropping it would keep a robot on its pre-restart pose until the new
clock caught up, and judge it against robots already on the new one). For the same reason a stamp ahead of
the reader's clock by more than ``CLOCK_JUMP_S`` (or the bound, if larger) is not fresh: it belongs to a clock
the graph has left. Less far ahead is the reader's own clock lagging (its ``/clock`` read late on a busy
machine), and the sample is fresh.

``speed_scale`` lets a controller slow down as its data ages instead of driving at full speed up to the
staleness bound and only then braking from full speed.
"""

from __future__ import annotations


def replaces(newest_t: float, t: float, jump_s: float) -> bool:
    """A sample stamped ``t`` replaces the newest one (``newest_t``): it is newer, or older by more than
    ``jump_s`` (the clock jumped back)."""
    return t >= newest_t or newest_t - t > jump_s


CLOCK_JUMP_S = 2.0   # seconds: a stamp further ahead of the reader's clock than this is from an abandoned clock


def fresh(now: float, t: float, bound: float) -> bool:
    """A stamp ``t`` is fresh at ``now``: no older than ``bound`` and not from a clock the graph has left
    (ahead by more than CLOCK_JUMP_S, or ``bound`` if larger)."""
    return -max(bound, CLOCK_JUMP_S) <= now - t <= bound


def describe_age(now: float, t: float) -> str:
    """'0.62 s old' or '4.10 s ahead of the graph clock' (for an event)."""
    age = now - t
    return f"{age:.2f} s old" if age >= 0 else f"{-age:.2f} s ahead of the graph clock (the clock jumped back?)"


def speed_scale(now: float, t: float, bound: float) -> float:
    """1.0 for a pose up to half ``bound`` old, falling linearly to 0.0 at ``bound`` (and beyond, or ahead)."""
    if not fresh(now, t, bound):
        return 0.0
    age = max(0.0, now - t)
    return max(0.0, min(1.0, (bound - age) / (bound / 2)))
