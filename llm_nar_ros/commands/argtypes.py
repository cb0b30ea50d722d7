"""argparse ``type=`` functions for the ``llm-nar`` options that hold a count, size, limit or seed.

Each refuses what cannot mean anything (a negative count, a zero time limit, ``nan``, ``inf``) with an
``argparse.ArgumentTypeError``: argparse then prints ``error: argument --agents: ...`` and exits with 2.
``default_of`` (core.defaults) reads an option's default from the library field or keyword it sets.
"""

from __future__ import annotations

import argparse
import math

from ..core.errors import LlmNarError


class UsageError(LlmNarError):
    """A command line that names no instance or two of them, or options that do not go together."""


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def _float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """A count or size that must be at least 1 (agents, episodes, threads, steps, ...)."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def nonnegative_int(text: str) -> int:
    """A seed, or a count where 0 has a documented meaning (0 = all)."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
    return value


def positive_float(text: str) -> float:
    """A finite quantity above 0 (time limits in seconds, learning rates, lengths)."""
    value = _float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number above 0, got {text}")
    return value


def nonnegative_float(text: str) -> float:
    """A finite quantity of 0 or more (a noise scale, 0 = off)."""
    value = _float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number of 0 or more, got {text}")
    return value


def fraction(text: str) -> float:
    """A fraction in [0, 1) (an obstacle ratio: 1 would leave no free cell)."""
    value = _float(text)
    if not 0 <= value < 1:
        raise argparse.ArgumentTypeError(f"must be in [0, 1), got {text}")
    return value
