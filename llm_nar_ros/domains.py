"""The DDS domains (ROS_DOMAIN_ID) that the project picks by itself: one table, all moved by one variable.

What a user points at a fleet (every node, ``bringup.sh``, ``record.sh``, ``replay.sh``) takes the caller's
ROS_DOMAIN_ID (default 0), as every ROS 2 tool does. Where the project chooses a domain itself (the demo, the
benchmarks, the tests), it is a block of ``BLOCKS`` shifted by ``$LLM_NAR_DOMAIN_BASE`` (default 0) and
wrapped into 1..101: ids above 101 make Fast DDS's default ports run into Linux's ephemeral range, and 0 is
left to the user. The blocks do not overlap, so the demo, a benchmark and the tests can run at once; a second
checkout testing on the same host sets another base (the tests draw one per run where it is unset:
``test/conftest.py``).

    python -m llm_nar_ros.domains           # the table, with the base applied
    python -m llm_nar_ros.domains demo      # the first domain of one block (for shell scripts)
"""

from __future__ import annotations

import os
import sys

from .core.errors import ConfigError

BASE_VARIABLE = "LLM_NAR_DOMAIN_BASE"
HIGHEST = 101

# name: (first offset, size, who uses it)
BLOCKS: dict[str, tuple[int, int, str]] = {
    "tests-nodes": (1, 50, "node tests (test/nodes): one domain per test, in turn"),
    "tests-faults": (51, 16, "fault tests (test/faults): one bring-up per fault, the shared faults in one"),
    "tests-graph": (67, 12, "whole-graph tests (test/test_graph.py: one per bring-up; test/test_readme_tables.py: "
                            "index 10; test_lifelong_bringup.py 1, test_tpg_bringup.py 3)"),
    "tests-multihost": (79, 1, "the two-network-namespace test (test/test_multihost.py)"),
    "demo": (80, 1, "make demo (scripts/demo.sh)"),
    "bench-graph": (81, 2, "python bench/graph.py: hop latency, then episodes; bench/lifelong_graph.py (the first) "
                           "and bench/lifelong_soak.py (the second)"),
    "bench-realtime": (83, 1, "python bench/realtime.py"),
    "bench-faults": (84, 16, "python bench/faults.py: one bring-up per fault group"),
    "tests-scripts": (100, 2, "script tests (test/test_scripts.py): the bring-up without the venv, then the "
                              "exit-code bring-ups one after the other"),
}


def base() -> int:
    raw = os.environ.get(BASE_VARIABLE, "").strip() or "0"
    try:
        return int(raw)
    except ValueError:
        raise ConfigError(f"${BASE_VARIABLE}: {raw!r} is not an integer") from None


def domain(block: str, index: int = 0) -> int:
    """The ``index``-th domain of ``block`` under the current base (an index past the block's size wraps
    around inside it: a block is reused in turn, never spills into the next)."""
    if block not in BLOCKS:
        raise KeyError(f"unknown domain block {block!r} (known: {', '.join(BLOCKS)})")
    first, size, _ = BLOCKS[block]
    offset = first + index % size
    return (offset - 1 + base()) % HIGHEST + 1


def table() -> str:
    lines = [f"${BASE_VARIABLE} = {base()} (domains wrap into 1..{HIGHEST})", ""]
    for name, (_first, size, what) in BLOCKS.items():
        ids = [domain(name, i) for i in range(size)]
        runs = [[ids[0]]]
        for d in ids[1:]:   # a block that wraps past HIGHEST shows as two runs
            if d == runs[-1][-1] + 1:
                runs[-1].append(d)
            else:
                runs.append([d])
        span = ", ".join(str(r[0]) if len(r) == 1 else f"{r[0]}..{r[-1]}" for r in runs)
        lines.append(f"{name:16} {span:12} {what}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    try:
        if not args:
            print(table())
        else:
            print(domain(args[0], int(args[1]) if len(args) > 1 else 0))
    except (KeyError, ValueError) as exc:
        print(f"error: {exc.args[0]}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
