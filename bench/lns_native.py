#!/usr/bin/env python3
"""The compiled LNS core against its Python fallback: the same rounds from the same first plan, how long each.

For each case (a scale cell, instance seed 0): LaCAM*'s first plan, then ``--rounds`` LNS rounds with the
compiled core (``core/_lns_native.cpp``) and with the Python (``core/lns.py``), same seed; prints the seconds
per round of each, the speed-up, the sum of costs before and after, and whether the plans are identical.
This is the benchmark that justified the compiled core (the profile: docs/RESULTS.md, "Plan quality").

    python bench/lns_native.py                      # random-32-32-10-128a, warehouse-10-20-10-2-1-128a
    python bench/lns_native.py --cells maze-32-32-2-128a --rounds 200 --record
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from llm_nar_ros.core import lns
from llm_nar_ros.core.lacam import LNS_NEIGHBOURHOOD, LaCAM, LaCAMOptions, solve_lacam
from llm_nar_ros.eval.evaluate import select_cells
from record import add_out_arguments, out_path  # bench/record.py: measuring apart from recording


def run_case(cell, rounds: int, seed: int) -> dict:
    inst = cell.instance(0)
    first = solve_lacam(inst, LaCAMOptions(time_limit_s=60.0, anytime=False))
    search, grid = LaCAM(inst, LaCAMOptions()), inst.grid
    ids = [[grid.index(c) for c in p] for p in first.paths]
    row = {"cell": cell.name, "agents": inst.num_agents, "rounds": rounds, "seed": seed, "first_soc": first.soc}
    plans = {}
    for name, native in (("native", True), ("python", False)):
        t = time.perf_counter()
        plans[name], stats = lns.refine(grid, search.goals, search.dist, ids, float("inf"), seed,
                                        LNS_NEIGHBOURHOOD, rounds, native=native)
        row[f"{name}_s"] = round(time.perf_counter() - t, 3)
        row[f"{name}_soc"] = stats.soc_after
        row[f"{name}_rounds"] = stats.rounds
    row["identical"] = plans["native"] == plans["python"]
    row["speedup"] = round(row["python_s"] / max(row["native_s"], 1e-6), 1)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cells", default="random-32-32-10-128a,warehouse-10-20-10-2-1-128a")
    ap.add_argument("--rounds", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1, help="the LNS seed (default 1)")
    add_out_arguments(ap, "lns-native.jsonl")
    args = ap.parse_args(argv)
    if lns._lns_native is None:
        print("error: the compiled LNS core is not built (make build)", file=sys.stderr)
        return 2
    print(f"seed: {args.seed}", file=sys.stderr)
    out = out_path(args, "lns-native.jsonl", script="lns_native")
    rows = [run_case(c, args.rounds, args.seed) for c in select_cells(args.cells)]
    with out.open("w") as fh:
        for r in rows:
            fh.write(json.dumps(r) + "\n")
    lines = ["| cell | rounds | Python: s per round | compiled: s per round | speed-up | SoC first -> refined | "
             "identical plans |", "|---|---:|---:|---:|---:|---|---|"]
    for r in rows:
        lines.append(f"| {r['cell']} | {r['rounds']} | {r['python_s'] / r['rounds']:.4f} | "
                     f"{r['native_s'] / r['rounds']:.4f} | {r['speedup']} | {r['first_soc']} -> {r['native_soc']} | "
                     f"{'yes' if r['identical'] else 'NO'} |")
    text = "\n".join(lines) + "\n"
    out.with_suffix(".md").write_text(f"# The compiled LNS core against the Python\n\n`python bench/lns_native.py`"
                                      f" (seed {args.seed}, this 2-core machine)\n\n" + text)
    print(text)
    return 0 if all(r["identical"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
