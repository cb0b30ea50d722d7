#!/usr/bin/env python3
"""Each part of the refinement on and off: the second searches, which neighbourhoods ALNS may choose, the
compiled core.

For each cell and instance seed, LaCAM* (unguided) with a fixed budget and one variant: ``all`` (the default:
best-of-10 PIBT searches after the first plan, every other one preferring spread-out paths, then LNS with
random, agent- and map-based neighbourhoods chosen adaptively), ``no-second`` (LNS straight from the first
plan), ``one-pibt`` (the second searches with one PIBT run per step), ``scatter-first`` (spread-out paths
before the first search, as LaCAM3), ``lacam-star`` (LaCAM*'s own anytime search instead of the second searches
and LNS), each neighbourhood alone, ``python`` (the default in the Python core: the same steps, fewer of them
in the time), and ``size-2`` ... ``size-16`` (robots per LNS round, fixed; the default is 8, or 4 on a dense
fleet). Prints the mean sum of costs and LNS rounds per variant; rows go to ``lns-ablation.jsonl`` (a second run
resumes), the table beside it (``.md``).

    python bench/lns_ablation.py                       # warehouse-10-20-10-2-1-128a, maze-32-32-2-128a, 10 s
    python bench/lns_ablation.py --cells random-32-32-10-256a --seeds 0,1 --budget 5 --record
    python bench/lns_ablation.py --cells den312d-1000a --seeds 0 --budget 30 --variants all,size-2,size-4,size-8 \
        --record --out bench/results/lns-sizes.jsonl
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

from tqdm import tqdm

from llm_nar_ros.core.lacam import LaCAMOptions, solve_lacam
from llm_nar_ros.core.plan import check_plan
from llm_nar_ros.eval.evaluate import select_cells
from llm_nar_ros.eval.jsonl import read_json_lines
from record import add_out_arguments, out_path  # bench/record.py: measuring apart from recording

VARIANTS = {
    "all": {},
    "no-second": {"scatter": "off"},
    "one-pibt": {"monte_carlo": 1},
    "scatter-first": {"scatter": "first"},
    "lacam-star": {"refine_with": "lacam"},
    "random": {"lns_neighbourhoods": ("random",)},
    "agent": {"lns_neighbourhoods": ("agent",)},
    "map": {"lns_neighbourhoods": ("map",)},
    "python": {"lns_native": False},
    "astar": {"lns_replanner": "astar"},
    # Robots replanned per LNS round (the default: LaCAM.lns_size(), 8 or 4 where the fleet is dense).
    "size-2": {"lns_neighbourhood": 2},
    "size-4": {"lns_neighbourhood": 4},
    "size-8": {"lns_neighbourhood": 8},
    "size-16": {"lns_neighbourhood": 16},
}


def run_one(cell, seed: int, variant: str, budget: float) -> dict:
    inst = cell.instance(seed)
    r = solve_lacam(inst, LaCAMOptions(time_limit_s=budget, seed=seed, **VARIANTS[variant]))
    lns = r.stats.get("lns", {})
    return {"cell": cell.name, "seed": seed, "variant": variant, "budget_s": budget,
            "solved": r.solved and not check_plan(inst, r.paths), "first_soc": r.first_soc, "soc": r.soc,
            "rounds": lns.get("rounds", 0), "improved": lns.get("improved", 0), "chosen": lns.get("chosen"),
            "gains": lns.get("gains"), "second_socs": (r.stats.get("scatter") or {}).get("second_socs")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cells", default="warehouse-10-20-10-2-1-128a,maze-32-32-2-128a")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--budget", type=float, default=10.0)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    add_out_arguments(ap, "lns-ablation.jsonl")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    variants = [v for v in args.variants.split(",") if v]
    if set(variants) - set(VARIANTS):
        print(f"error: --variants: known are {', '.join(VARIANTS)}", file=sys.stderr)
        return 2
    print(f"seeds: {seeds} (instance seeds; LaCAM* is seeded with the same)", file=sys.stderr)
    out = out_path(args, "lns-ablation.jsonl", script="lns_ablation")
    done = {}
    if out.is_file():
        done = {(r["cell"], r["seed"], r["variant"]): r for r in read_json_lines(out)[0]
                if r["budget_s"] == args.budget}
    cells = select_cells(args.cells)
    todo = [(c, s, v) for c in cells for s in seeds for v in variants if (c.name, s, v) not in done]
    with out.open("a") as fh:
        for cell, seed, variant in tqdm(todo, desc="lns ablation", unit="run"):
            row = run_one(cell, seed, variant, args.budget)
            done[(cell.name, seed, variant)] = row
            fh.write(json.dumps(row) + "\n")
            fh.flush()
    lines = [f"# The refinement, part by part ({args.budget:g} s budget, seeds {args.seeds}, this 2-core machine)",
             "", "`python bench/lns_ablation.py`: mean sum of costs (mean LNS rounds) per variant. First plan: "
             "LaCAM*'s, before any refinement (scatter-first's is its own); second searches: the cheapest plan "
             "of the best-of-10 PIBT searches in `all`, before LNS.", "",
             "| cell | first plan | second searches | " + " | ".join(variants) + " |",
             "|---|---:|---:|" + "---:|" * len(variants)]
    for cell in cells:
        rows = {v: [done[(cell.name, s, v)] for s in seeds if (cell.name, s, v) in done] for v in variants}
        firsts = [r["first_soc"] for v, rs in rows.items() if v != "scatter-first" for r in rs]
        seconds = [min(x for x in r["second_socs"] if x is not None) for r in rows.get("all", [])
                   if any(x is not None for x in r.get("second_socs") or [])]
        cols = [f"{statistics.mean(r['soc'] for r in rs):.0f} ({statistics.mean(r['rounds'] for r in rs):.0f})"
                if rs and all(r["solved"] for r in rs) else "-" for rs in rows.values()]
        second = f"{statistics.mean(seconds):.0f}" if seconds else "-"
        first = f"{statistics.mean(firsts):.0f}" if firsts else "-"
        lines.append(f"| {cell.name} | {first} | {second} | " + " | ".join(cols) + " |")
    text = "\n".join(lines) + "\n"
    out.with_suffix(".md").write_text(text)
    print(text)
    return 0 if all(r["solved"] for r in done.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
