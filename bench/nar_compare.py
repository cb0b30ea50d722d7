#!/usr/bin/env python3
"""Side by side: several `llm-nar evaluate` result files (jsonl) of GNN-NAR variants, per cell and overall.

    python bench/nar_compare.py --out bench/results/nar-variants.md \
        "v1 greedy=bench/results/nar-greedy.jsonl" "DAgger greedy=out/eval-dagger/nar-greedy.jsonl" ...

Each argument is LABEL=PATH (.jsonl or .jsonl.gz); cells present in every file are compared: success rate
(paper definition) and average step, means over the episodes; the last row is the mean over those cells. A
header line for the report can be given with --title / --note.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

from llm_nar_ros.eval.jsonl import read_json_lines


def load(path: str) -> dict[str, list[dict]]:
    cells: dict[str, list[dict]] = defaultdict(list)
    for rec in read_json_lines(path)[0]:
        cells[rec["cell"]].append(rec)
    return cells


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("variants", nargs="+", metavar="LABEL=PATH")
    ap.add_argument("--out", required=True)
    ap.add_argument("--title", default="GNN-NAR variants")
    ap.add_argument("--note", default="")
    args = ap.parse_args()
    runs = []
    for item in args.variants:
        label, _, path = item.partition("=")
        runs.append((label, path, load(path)))
    order = list(runs[0][2])
    cells = [c for c in order if all(c in r[2] for r in runs)]
    mean = lambda xs: sum(xs) / len(xs)  # noqa: E731
    lines = [f"# {args.title}", ""] + ([args.note, ""] if args.note else [])
    lines += ["Files: " + "; ".join(f"{label} = `{path}`" for label, path, _ in runs), "",
              "Success rate / average step per cell (means over the episodes).", "",
              "| cell | episodes | " + " | ".join(label for label, _, _ in runs) + " |",
              "|---|---:|" + "---:|" * len(runs)]
    totals = [[] for _ in runs]
    for c in cells:
        vals = []
        for k, (_, _, data) in enumerate(runs):
            eps = data[c]
            s, d = mean([e["success_rate"] for e in eps]), mean([e["average_step"] for e in eps])
            totals[k].append((s, d, mean([float(e["csr"]) for e in eps])))
            vals.append(f"{100 * s:.2f}% / {d:.3f}")
        lines.append(f"| {c} | {len(runs[0][2][c])} | " + " | ".join(vals) + " |")
    lines.append(f"| **mean of {len(cells)} cells** | | " + " | ".join(
        f"**{100 * mean([t[0] for t in tot]):.2f}% / {mean([t[1] for t in tot]):.3f}** (CSR "
        f"{100 * mean([t[2] for t in tot]):.1f}%)" for tot in totals) + " |")
    Path(args.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines[-1:]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
