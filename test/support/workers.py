"""Domains per test process when pytest-xdist runs the suite in several workers (``-n N``).

Every domain block of ``llm_nar_ros.domains`` that tests take domains from in turn (tests-nodes, tests-faults)
is shared out: worker k of N uses the indices k, k + N, k + 2N, ... of the block, so no two workers ever hold
the same domain, whatever tests they run at the same time. Without xdist the one process uses the whole block.
``next_domain(block)`` hands this process's share out, one domain per call in turn.
"""

from __future__ import annotations

import itertools
import os
from typing import Iterator


def worker_slots(size: int) -> list[int]:
    """The indices of a domain block of ``size`` that this test process uses (all of them without xdist)."""
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
    count = max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
    if count > size:
        raise RuntimeError(f"{count} pytest-xdist workers for a block of {size} domains")
    return list(range(worker, size - (size % count), count))


_turns: dict[str, Iterator[int]] = {}


def next_domain(block: str) -> int:
    """The next domain of ``block`` (llm_nar_ros.domains) for this test process: its share of the block, in
    turn, one per call, so that a node left over from one test never meets the next test's. Every test that
    starts a node outside a bring-up takes its domain here (tests-nodes: the ``ros_env`` fixture, test_package)."""
    from llm_nar_ros.domains import BLOCKS, domain

    if block not in _turns:
        _turns[block] = itertools.cycle(worker_slots(BLOCKS[block][1]))
    return domain(block, next(_turns[block]))
