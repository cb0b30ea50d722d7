"""Domains per test process when pytest-xdist runs the suite in several workers (``-n N``).

Every domain block of ``llm_nar_ros.domains`` that tests take domains from in turn (tests-nodes, tests-faults)
is shared out: worker k of N uses the indices k, k + N, k + 2N, ... of the block, so no two workers ever hold
the same domain, whatever tests they run at the same time. Without xdist the one process uses the whole block.
"""

from __future__ import annotations

import os


def worker_slots(size: int) -> list[int]:
    """The indices of a domain block of ``size`` that this test process uses (all of them without xdist)."""
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
    count = max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
    if count > size:
        raise RuntimeError(f"{count} pytest-xdist workers for a block of {size} domains")
    return list(range(worker, size - (size % count), count))
