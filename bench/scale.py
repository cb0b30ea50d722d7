#!/usr/bin/env python3
"""LaCAM* (``lacam``, ``lacam_nar``) on the scale suite: is every robot planned home, how fast, at what cost.

For each cell of ``llm-nar evaluate --suite scale`` (3 MovingAI maps x 32..256 robots) and seeds 0..4 (the
same instances as the suite and as docs/reference/lacam3-scale.md): solved, time to the first plan, its
sum of costs, the sum of costs after the budget's refinement, the ratio to the lower bound (sum of shortest
paths), and LaCAM3's 10 s sum of costs on the same instances beside it. Every plan is replayed with
``core.plan.check_plan`` (no invalid or reverted move, every robot resting on its goal). Rows go to
``bench/results/scale-lacam.jsonl`` (``fleet-lacam.jsonl`` for ``--cells fleet``) as they finish; a second run
skips the rows already there (resume), and prints the table (also written beside it as ``.md``).

    python bench/scale.py                                  # lacam, 10 s budget, every cell and seed
    python bench/scale.py --planner lacam_nar --budget 30  # guided by the GNN-NAR
    python bench/scale.py --cells maze-32-32-2-256a --seeds 0
    python bench/scale.py --cells fleet --budget 60         # 512 and 1,000 robots (evaluate --cells fleet)

Each row also records the instance horizon (``evaluate --horizon instance``): a plan longer than it would not
get every robot home in an episode under that limit; the table counts the plans within it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

from tqdm import tqdm

from llm_nar_ros.core.lacam import LaCAMOptions, solve_lacam
from llm_nar_ros.core.plan import check_plan, lower_bound
from llm_nar_ros.eval.evaluate import fleet_cells, scale_cells, select_cells
from llm_nar_ros.eval.jsonl import read_json_lines
from llm_nar_ros.eval.reference import LACAM3
from record import add_out_arguments, out_path  # bench/record.py: measuring apart from recording



def run_one(cell, seed: int, planner: str, budget: float) -> dict:
    inst = cell.instance(seed)
    options = LaCAMOptions(time_limit_s=budget, seed=seed)
    if planner == "lacam_nar":
        from llm_nar_ros.planners.lacam import solve_lacam_nar

        r = solve_lacam_nar(inst, options)
    else:
        r = solve_lacam(inst, options)
    problems = check_plan(inst, r.paths) if r.paths else ["no plan"]
    return {"cell": cell.name, "seed": seed, "planner": planner, "budget_s": budget, "agents": inst.num_agents,
            "solved": r.solved and not problems, "status": r.status, "problems": problems[:3],
            "first_solution_s": r.first_solution_s, "first_soc": r.first_soc, "soc": r.soc,
            "makespan": r.makespan, "lower_bound": lower_bound(inst), "runtime_s": r.runtime_s,
            "horizon": inst.horizon(),
            "lns_rounds": r.stats.get("lns", {}).get("rounds", 0)}


def table(rows: list[dict], planner: str, budget: float) -> str:
    out = [f"# {planner} on the scale suite ({budget:g} s budget, this 2-core machine)", "",
           "`python bench/scale.py" + (f" --planner {planner}" if planner != "lacam" else "")
           + (f" --budget {budget:g}" if budget != 10 else "") + "`. LaCAM3: docs/reference/lacam3-scale.md "
           "(10 s, mean of the same 5 instances).", "",
           "| cell | solved | within the instance horizon | first plan: max s, mean SoC | after refinement: mean SoC "
           "| SoC / lower bound | LaCAM3 10 s: SoC, first plan | SoC / LaCAM3 |",
           "|---|---:|---:|---|---:|---:|---|---:|"]
    for cell in scale_cells() + fleet_cells():
        rs = [r for r in rows if r["cell"] == cell.name]
        if not rs:
            continue
        ok = [r for r in rs if r["solved"]]
        ref = LACAM3.get(cell.name)
        if ok:
            soc = statistics.mean(r["soc"] for r in ok)
            first = f"{max(r['first_solution_s'] for r in ok):.2f} s, {statistics.mean(r['first_soc'] for r in ok):.0f}"
            lb = statistics.mean(r["soc"] / r["lower_bound"] for r in ok)
            vs = f"{soc / ref[0]:.2f}" if ref and len(ok) == len(rs) == 5 else "-"   # the same 5 instances
            within = [r for r in ok if "horizon" in r]
            fits = f"{sum(r['makespan'] <= r['horizon'] for r in within)}/{len(within)}" if within else "-"
            out.append(f"| {cell.name} | {len(ok)}/{len(rs)} | {fits} | {first} | {soc:.0f} | {lb:.2f} | "
                       f"{ref[0]}, {ref[1]} s | {vs} |" if ref else
                       f"| {cell.name} | {len(ok)}/{len(rs)} | {fits} | {first} | {soc:.0f} | {lb:.2f} | - | - |")
        else:
            out.append(f"| {cell.name} | 0/{len(rs)} | - | - | - | - | - | - |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--planner", choices=("lacam", "lacam_nar"), default="lacam")
    ap.add_argument("--budget", type=float, default=10.0, help="seconds per instance (default 10)")
    ap.add_argument("--cells", default="scale", help="'scale', 'fleet' (512 and 1,000 robots) or cell names, "
                    "comma-separated")
    ap.add_argument("--seeds", default="0,1,2,3,4", help="instance seeds (default 0..4)")
    add_out_arguments(ap, "scale-<planner>.jsonl (fleet-<planner>.jsonl for --cells fleet)")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    print(f"seeds: {seeds} (instance seeds; LaCAM* is seeded with the same)", file=sys.stderr)
    out = out_path(args, f"{'fleet' if args.cells == 'fleet' else 'scale'}-{args.planner}.jsonl", script="scale")
    done = {}
    if out.is_file():
        for r in read_json_lines(out)[0]:
            if r["budget_s"] == args.budget:
                done[(r["cell"], r["seed"])] = r
    todo = [(c, s) for c in select_cells(args.cells) for s in seeds if (c.name, s) not in done]
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("a") as fh:
        for cell, seed in tqdm(todo, desc=args.planner, unit="instance"):
            row = run_one(cell, seed, args.planner, args.budget)
            done[(cell.name, seed)] = row
            fh.write(json.dumps(row) + "\n")
            fh.flush()
    text = table(list(done.values()), args.planner, args.budget)
    out.with_suffix(".md").write_text(text)
    print(text)
    return 0 if all(r["solved"] for r in done.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
