"""argparse ``type=`` functions for the ``llm-nar`` options that hold a count, size, limit or seed.

Each refuses what cannot mean anything (a negative count, a zero time limit, ``nan``, ``inf``) with an
``argparse.ArgumentTypeError``: argparse then prints ``error: argument --agents: ...`` and exits with 2.
``default_of`` (core.defaults) reads an option's default from the library field or keyword it sets.
"""

from __future__ import annotations

import argparse
import math
import re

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


def delays(text: str):
    """``--delays P,LO,HI`` (offline: the probability per robot per tick that a hold starts, and its length in
    ticks; ``0``: none), as a ``core.delays.DelaySpec``; a bad part is named (rate, lo, hi)."""
    from ..core.delays import DelaySpec
    from ..core.errors import ConfigError

    try:
        spec = DelaySpec.parse(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if spec.rate > 1:
        raise argparse.ArgumentTypeError(f"delays: rate is a probability per tick offline, must be <= 1, "
                                         f"got {spec.rate:g}")
    return spec


def add_execution_arguments(parser) -> None:
    """``--execution``, ``--delays``, ``--window`` of ``llm-nar evaluate`` and ``llm-nar lifelong``."""
    from ..eval.execution import DEFAULT_WINDOW, EXECUTIONS

    parser.add_argument("--execution", choices=EXECUTIONS, default="lockstep",
                        help="lockstep (the paper's: every step waits for every moving robot; the default) or tpg "
                        "(a temporal plan graph of the planner's window: a robot waits only for the robots whose "
                        "cells it needs); measured in ticks, one move's time")
    parser.add_argument("--delays", type=delays, default=None, metavar="P,LO,HI",
                        help="random holds: probability per robot per tick that a hold starts, and its length "
                        "LO..HI ticks (e.g. 0.02,2,10; default 0: none); seeded by the episode's seed")
    parser.add_argument("--window", type=positive_int, default=DEFAULT_WINDOW, metavar="STEPS",
                        help=f"--execution tpg: steps of each plan window (default {DEFAULT_WINDOW}; re-made when "
                        "half of its moves are done)")


def scheduler_address(text: str) -> str:
    """A Dask scheduler's address: tcp://HOST:PORT (or tls://, inproc://)."""
    if not re.fullmatch(r"(tcp|tls|inproc|ucx)://[^\s/]+(:\d+)?/?", text):
        raise argparse.ArgumentTypeError(f"expected a Dask scheduler address such as tcp://HOST:8786, got {text!r}")
    return text


def add_cluster_arguments(parser, what: str = "episodes") -> None:
    """``--workers`` and ``--scheduler``: the Dask cluster that runs the ``what`` (``eval.cluster``)."""
    parser.add_argument("--workers", type=positive_int, default=1,
                        help=f"{what} on a local Dask cluster of N worker processes (default 1: serial, in this "
                        "process); each worker builds its planner once, results arrive here as they finish and the "
                        "results file stays resumable")
    parser.add_argument("--scheduler", type=scheduler_address, default=None, metavar="tcp://HOST:PORT",
                        help=f"{what} on the Dask cluster of this scheduler (`dask scheduler`, `dask worker "
                        "ADDRESS --nthreads 1` on each machine, with this package and its files at the same paths); "
                        "--workers is then ignored")
