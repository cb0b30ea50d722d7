"""Where a measuring run writes by default: a fresh time-stamped directory, never an earlier run's.

Here, below the commands, because the benchmark scripts (bench/record.py) measure the same way.
"""

from __future__ import annotations

import time
from pathlib import Path


def fresh_run_dir(root: str) -> str:
    """``root/<YYYYmmdd-HHMMSS>`` (``-2``, ``-3``... where taken): where a command measures by default, so
    that a run never writes into an earlier one's results (or the committed record) unless told to."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    out, k = Path(root) / stamp, 1
    while out.exists():
        k += 1
        out = Path(root) / f"{stamp}-{k}"
    return str(out)
