#!/usr/bin/env python3
"""How much of a sum-of-costs gap is the planners' own seed: `lacam` and LaCAM3 on one instance, seed by seed.

Both planners draw random tie-breaks, so one run each on one instance compares two draws. For each cell (instance
seed 0 unless ``--instance-seed``) and each planner seed, `lacam` (``LaCAMOptions(seed=s)``, ``--budget``
seconds) and LaCAM3 (``--seed s``, its default settings, ``--lacam3-budget`` seconds; built by
``bench/build_lacam3.sh``) plan the same instance; both plans are replayed by ``check_plan``. Rows go to
``planner-seeds.jsonl`` (a second run resumes), the table of sums of costs per seed, their means and the ratio of
the means beside it (``.md``).

    python bench/planner_seeds.py --cells den312d-1000a --seeds 0,1,2,3,4 --record
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

from tqdm import tqdm

from lacam3 import DEFAULT_BINARY, run_lacam3   # bench/lacam3.py
from llm_nar_ros.core.lacam import LaCAMOptions, solve_lacam
from llm_nar_ros.core.plan import check_plan
from llm_nar_ros.eval.evaluate import select_cells
from llm_nar_ros.eval.jsonl import read_json_lines
from record import add_out_arguments, out_path  # bench/record.py: measuring apart from recording

PLANNERS = ("lacam", "lacam3")


def run_one(cell, instance_seed: int, planner: str, seed: int, budget: float, binary: str) -> dict:
    inst = cell.instance(instance_seed)
    row = {"cell": cell.name, "instance_seed": instance_seed, "planner": planner, "seed": seed,
           "budget_s": budget}
    if planner == "lacam":
        r = solve_lacam(inst, LaCAMOptions(time_limit_s=budget, seed=seed))
        row.update(solved=r.solved and not check_plan(inst, r.paths), soc=r.soc, first_soc=r.first_soc,
                   first_solution_s=r.first_solution_s,
                   second_socs=(r.stats.get("scatter") or {}).get("second_socs"))
    else:
        r = run_lacam3(inst, budget, binary, seed=seed)      # replays the plan itself (RuntimeError if invalid)
        row.update(solved=r["solved"], soc=r["soc"], first_solution_s=r["first_solution_s"])
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cells", default="den312d-1000a")
    ap.add_argument("--instance-seed", type=int, default=0)
    ap.add_argument("--seeds", default="0,1,2,3,4", help="planner seeds, the same for both planners")
    ap.add_argument("--budget", type=float, default=30.0, help="lacam's time limit, seconds")
    ap.add_argument("--lacam3-budget", type=float, default=10.0, help="LaCAM3's time limit, whole seconds")
    ap.add_argument("--binary", default=DEFAULT_BINARY, help="LaCAM3 executable (bench/build_lacam3.sh)")
    add_out_arguments(ap, "planner-seeds.jsonl")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    print(f"planner seeds: {seeds}; instance seed: {args.instance_seed}", file=sys.stderr)
    out = out_path(args, "planner-seeds.jsonl", script="planner_seeds")
    budgets = {"lacam": args.budget, "lacam3": args.lacam3_budget}
    done = {}
    if out.is_file():
        done = {(r["cell"], r["planner"], r["seed"]): r for r in read_json_lines(out)[0]
                if r["instance_seed"] == args.instance_seed and r["budget_s"] == budgets[r["planner"]]}
    cells = select_cells(args.cells)
    todo = [(c, p, s) for c in cells for s in seeds for p in PLANNERS if (c.name, p, s) not in done]
    with out.open("a") as fh:
        for cell, planner, seed in tqdm(todo, desc="planner seeds", unit="run"):
            row = run_one(cell, args.instance_seed, planner, seed, budgets[planner], args.binary)
            done[(cell.name, planner, seed)] = row
            fh.write(json.dumps(row) + "\n")
            fh.flush()
    lines = [f"# The planners' own seeds (lacam {args.budget:g} s, LaCAM3 {args.lacam3_budget:g} s, instance seed "
             f"{args.instance_seed}, this 2-core machine)", "",
             "`python bench/planner_seeds.py`: sum of costs per planner seed; `-` where unsolved.", "",
             "| cell | planner | " + " | ".join(f"seed {s}" for s in seeds) + " | mean |",
             "|---|---|" + "---:|" * (len(seeds) + 1)]
    for cell in cells:
        means = {}
        for planner in PLANNERS:
            rows = [done.get((cell.name, planner, s)) for s in seeds]
            socs = [r["soc"] if r and r["solved"] else None for r in rows]
            solved = [x for x in socs if x is not None]
            means[planner] = statistics.mean(solved) if solved and len(solved) == len(socs) else None
            cols = [f"{x:,}" if x is not None else "-" for x in socs]
            mean = f"{means[planner]:,.0f}" if means[planner] is not None else "-"
            lines.append(f"| {cell.name} | {planner} | " + " | ".join(cols) + f" | {mean} |")
        if means["lacam"] and means["lacam3"]:
            lines.append(f"| {cell.name} | lacam / LaCAM3 | " + " | ".join(
                f"{done[(cell.name, 'lacam', s)]['soc'] / done[(cell.name, 'lacam3', s)]['soc']:.3f}"
                for s in seeds) + f" | {means['lacam'] / means['lacam3']:.3f} |")
    text = "\n".join(lines) + "\n"
    out.with_suffix(".md").write_text(text)
    print(text)
    return 0 if all(r["solved"] for r in done.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
