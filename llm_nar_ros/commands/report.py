"""``llm-nar report``: the argparse part of the command that renders docs/RESULTS.md (``eval/report``)."""

from __future__ import annotations

import json
import sys

from ..eval.report import DEFAULT_FIGURES, DEFAULT_OUT, DEFAULT_RESULTS, build_report


def add_report(sub) -> None:
    p = sub.add_parser("report", help="write docs/RESULTS.md and its figures from the raw results",
                       description="Render the paper's tables beside ours, running time, training cost, scale, "
                                   "ablations, CSR, sum-of-costs gap and executed collisions as one Markdown file, "
                                   "with its figures, from the committed raw results (nothing is re-run).")
    p.add_argument("--results", default=DEFAULT_RESULTS, help=f"raw results directory (default {DEFAULT_RESULTS})")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"Markdown file to write (default {DEFAULT_OUT})")
    p.add_argument("--figures", default=DEFAULT_FIGURES, help=f"folder for the PNGs (default {DEFAULT_FIGURES}; "
                   "the Markdown links them as figures/<name>.png)")
    p.add_argument("--no-figures", action="store_true", help="write the Markdown only")
    p.set_defaults(func=_cmd_report)


def _cmd_report(args) -> int:
    rep = build_report(args.results, args.out, args.figures, figures=not args.no_figures,
                       label=args.results.rstrip("/"))
    if rep.missing:
        print(f"report: not measured (files missing): {', '.join(rep.missing)}", file=sys.stderr)
    print(json.dumps({"out": str(rep.out_md), "figures": [str(f) for f in rep.figures], "missing": rep.missing}))
    return 0
