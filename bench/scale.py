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

``--lacam3`` re-measures LaCAM3 (C++, default settings, ``--lacam3-budget`` 10 s; the binary from
``bench/build_lacam3.sh``) on each instance right after ours, in the same run, into ``scale-lacam3.jsonl``
(resumed the same way; one measurement serves ``lacam`` and ``lacam_nar``); the table then compares against
those rows instead of the reference, and gives each instance's first-plan time over LaCAM3's (the target: 2 x).

    python bench/scale.py --planner lacam_nar --budget 30 --lacam3

Each row also records the instance horizon (``evaluate --horizon instance``): a plan longer than it would not
get every robot home in an episode under that limit; the table counts the plans within it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from llm_nar_ros.core.lacam import LaCAMOptions, solve_lacam
from llm_nar_ros.core.movingai import read_map
from llm_nar_ros.core.plan import check_plan, lower_bound
from llm_nar_ros.eval.evaluate import EvalCell, fleet_cells, scale_cells, select_cells
from llm_nar_ros.eval.jsonl import read_json_lines
from llm_nar_ros.eval.reference import LACAM3
from lacam3 import DEFAULT_BINARY, run_lacam3  # bench/lacam3.py: the C++ anchor on our instances
from record import add_out_arguments, out_path  # bench/record.py: measuring apart from recording

LACAM3_BUDGET_S = 10.0
# Held-out cells (``--cells heldout``): MovingAI maps that no test, tuning or other benchmark uses (bench/maps/),
# random starts and goals in the largest connected component, as the suite's cells.
MAPS = Path(__file__).resolve().parent / "maps"
HELDOUT = (("room-64-64-8", 200), ("room-64-64-8", 400), ("warehouse-20-40-10-2-1", 300),
           ("warehouse-20-40-10-2-1", 600), ("Paris_1_256", 250), ("Paris_1_256", 500))


def heldout_cells() -> list[EvalCell]:
    cells = []
    for name, agents in HELDOUT:
        grid = read_map(MAPS / f"{name}.map")
        blocked = float(np.count_nonzero(grid.blocked)) / grid.blocked.size
        cells.append(EvalCell(max(grid.width, grid.height), round(blocked, 3), agents, str(MAPS / f"{name}.map")))
    return cells


def pick_cells(spec: str) -> list[EvalCell]:
    """``heldout``, or select_cells's sets and names, held-out names among them."""
    held = {c.name: c for c in heldout_cells()}
    if spec == "heldout":
        return list(held.values())
    names = [s.strip() for s in spec.split(",") if s.strip()]
    if names and all(n in held for n in names):
        return [held[n] for n in names]
    return select_cells(spec)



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
            "lns_rounds": r.stats.get("lns", {}).get("rounds", 0),
            "lns_native": r.stats.get("lns", {}).get("native"), "guide_s": r.stats.get("guide_s"),
            "second_socs": (r.stats.get("scatter") or {}).get("second_socs")}


def run_reference(cell, seed: int, binary: str, budget: float) -> dict:
    inst = cell.instance(seed)
    row = {"cell": cell.name, "seed": seed, "planner": "lacam3", "budget_s": budget, "agents": inst.num_agents,
           "lower_bound": lower_bound(inst)}
    crashes = []
    # LaCAM3 (multi-threaded) now and then dies of a segmentation fault on the same instance it solves on the
    # next try (maze-32-32-2-256a seed 4: exit -11, then solved): up to 3 tries, each crash kept in the row.
    for _ in range(3):
        try:
            r = run_lacam3(inst, budget, binary, seed=0)   # default settings: its own seed 0, as the reference
        except RuntimeError as err:
            crashes.append(str(err)[:200])
            continue
        return {**row, "solved": r["solved"], "first_solution_s": r["first_solution_s"], "soc": r["soc"],
                "makespan": r["makespan"], "runtime_s": r["runtime_s"], "wall_s": r["wall_s"], "crashes": crashes}
    return {**row, "solved": False, "first_solution_s": None, "soc": None, "makespan": None, "crashes": crashes}


def table(rows: list[dict], planner: str, budget: float, measured: dict | None = None, suite: str = "scale") -> str:
    """Markdown; ``measured``: LaCAM3 rows of this run by (cell, seed), compared where every seed has one."""
    measured = measured or {}
    source = ("LaCAM3 re-measured in the same run (`--lacam3`, 10 s, default settings)" if measured else
              "LaCAM3: docs/reference/lacam3-scale.md (10 s, mean of the same 5 instances)")
    what = {"scale": "the scale suite", "fleet": "the fleet cells", "heldout": "held-out MovingAI maps"}[suite]
    out = [f"# {planner} on {what} ({budget:g} s budget, this 2-core machine)", "",
           "`python bench/scale.py" + (f" --planner {planner}" if planner != "lacam" else "")
           + (f" --cells {suite}" if suite != "scale" else "")
           + (f" --budget {budget:g}" if budget != 10 else "") + (" --lacam3" if measured else "") + f"`. {source}.",
           "", "| cell | solved | within the instance horizon | first plan: max s, mean SoC "
           "| after refinement: mean SoC "
           "| SoC / lower bound | LaCAM3 10 s: SoC, first plan | SoC / LaCAM3 | first plan / LaCAM3's, worst |",
           "|---|---:|---:|---|---:|---:|---|---:|---:|"]
    for cell in scale_cells() + fleet_cells() + heldout_cells():
        rs = [r for r in rows if r["cell"] == cell.name]
        if not rs:
            continue
        ok = [r for r in rs if r["solved"]]
        refs = [measured.get((cell.name, r["seed"])) for r in rs]
        if not ok:
            out.append(f"| {cell.name} | 0/{len(rs)} | - | - | - | - | - | - | - |")
            continue
        soc = statistics.mean(r["soc"] for r in ok)
        first = f"{max(r['first_solution_s'] for r in ok):.2f} s, {statistics.mean(r['first_soc'] for r in ok):.0f}"
        lb = statistics.mean(r["soc"] / r["lower_bound"] for r in ok)
        within = [r for r in ok if "horizon" in r]
        fits = f"{sum(r['makespan'] <= r['horizon'] for r in within)}/{len(within)}" if within else "-"
        ref, vs, speed = "-", "-", "-"
        if measured and all(refs) and all(x["solved"] for x in refs) and len(ok) == len(rs):
            ref_soc = statistics.mean(x["soc"] for x in refs)
            ref = f"{ref_soc:.0f}, {max(x['first_solution_s'] for x in refs):.2f} s"
            vs = f"{soc / ref_soc:.3f}"
            # LaCAM3 reports whole milliseconds: a first plan in under 1 ms counts as 1 ms.
            speed = f"{max(r['first_solution_s'] / max(x['first_solution_s'], 1e-3) for r, x in zip(rs, refs)):.2f}"
        elif not measured and cell.name in LACAM3:
            ref_soc, ref_first = LACAM3[cell.name]
            ref = f"{ref_soc}, {ref_first} s"
            vs = f"{soc / ref_soc:.3f}" if len(ok) == len(rs) == 5 else "-"   # the same 5 instances
        out.append(f"| {cell.name} | {len(ok)}/{len(rs)} | {fits} | {first} | {soc:.0f} | {lb:.2f} | {ref} | {vs} "
                   f"| {speed} |")
    return "\n".join(out) + "\n"


def plot(rows: list[dict], measured: dict, path: Path, title: str) -> bool:
    """Per cell: our mean SoC over LaCAM3's, and our worst first-plan time over LaCAM3's (the targets: 1 and 2)."""
    import matplotlib.pyplot as plt

    cells, soc, first = [], [], []
    for name in dict.fromkeys(r["cell"] for r in rows):
        pairs = [(r, measured.get((name, r["seed"]))) for r in rows if r["cell"] == name]
        if not pairs or not all(r["solved"] and x and x["solved"] for r, x in pairs):
            continue
        cells.append(name)
        soc.append(statistics.mean(r["soc"] for r, _ in pairs) / statistics.mean(x["soc"] for _, x in pairs))
        first.append(max(r["first_solution_s"] / max(x["first_solution_s"], 1e-3) for r, x in pairs))
    if not cells:
        return False
    fig, axes = plt.subplots(1, 2, figsize=(12, 0.35 * len(cells) + 1.6), sharey=True)
    for ax, values, target, label in ((axes[0], soc, 1.0, "sum of costs / LaCAM3's (mean)"),
                                      (axes[1], first, 2.0, "first plan s / LaCAM3's (worst instance)")):
        ax.barh(cells, values, color=["tab:green" if v <= target else "tab:red" for v in values])
        ax.axvline(target, color="black", linestyle="--", linewidth=1)
        ax.set_xlabel(label)
    axes[0].set_xlim(min(0.8, min(soc) - 0.02), max(1.1, max(soc) + 0.02))
    axes[0].invert_yaxis()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--planner", choices=("lacam", "lacam_nar"), default="lacam")
    ap.add_argument("--budget", type=float, default=10.0, help="seconds per instance (default 10)")
    ap.add_argument("--cells", default="scale", help="'scale', 'fleet' (512 and 1,000 robots), 'heldout' "
                    "(bench/maps: maps nothing else uses) or cell names, "
                    "comma-separated")
    ap.add_argument("--seeds", default="0,1,2,3,4", help="instance seeds (default 0..4)")
    ap.add_argument("--lacam3", nargs="?", const=DEFAULT_BINARY, default=None, metavar="BINARY",
                    help="also run LaCAM3 on each instance (default binary: bench/build_lacam3.sh's)")
    ap.add_argument("--lacam3-budget", type=float, default=LACAM3_BUDGET_S, help="LaCAM3's seconds (default 10)")
    add_out_arguments(ap, "scale-<planner>.jsonl (fleet-<planner>.jsonl for --cells fleet)")
    args = ap.parse_args(argv)
    if args.lacam3 and not Path(args.lacam3).is_file():
        print(f"error: no LaCAM3 binary at {args.lacam3}: build it with bench/build_lacam3.sh", file=sys.stderr)
        return 2
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    print(f"seeds: {seeds} (instance seeds; LaCAM* is seeded with the same)", file=sys.stderr)
    suite = args.cells if args.cells in ("fleet", "heldout") else "scale"
    out = out_path(args, f"{suite}-{args.planner}.jsonl", script="scale")
    done = {}
    if out.is_file():
        for r in read_json_lines(out)[0]:
            if r["budget_s"] == args.budget:
                done[(r["cell"], r["seed"])] = r
    ref_out = out.with_name(out.name.replace(f"-{args.planner}.", "-lacam3."))
    measured = {}
    if args.lacam3 and ref_out.is_file():
        measured = {(r["cell"], r["seed"]): r for r in read_json_lines(ref_out)[0]
                    if r["budget_s"] == args.lacam3_budget}
    wanted = [(c, s) for c in pick_cells(args.cells) for s in seeds]
    todo = [(c, s) for c, s in wanted if (c.name, s) not in done or (args.lacam3 and (c.name, s) not in measured)]
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("a") as fh, ref_out.open("a") if args.lacam3 else open("/dev/null", "w") as ref_fh:
        for cell, seed in tqdm(todo, desc=args.planner, unit="instance"):
            if (cell.name, seed) not in done:
                row = run_one(cell, seed, args.planner, args.budget)
                done[(cell.name, seed)] = row
                fh.write(json.dumps(row) + "\n")
                fh.flush()
            if args.lacam3 and (cell.name, seed) not in measured:
                ref = run_reference(cell, seed, args.lacam3, args.lacam3_budget)
                measured[(cell.name, seed)] = ref
                ref_fh.write(json.dumps(ref) + "\n")
                ref_fh.flush()
    text = table(list(done.values()), args.planner, args.budget, measured, suite)
    if measured and plot(list(done.values()), measured, out.with_suffix(".png"),
                         f"{args.planner}, {args.budget:g} s, against LaCAM3 at {args.lacam3_budget:g} s"):
        text += f"\n![{args.planner} against LaCAM3: green meets the target]({out.with_suffix('.png').name})\n"
    out.with_suffix(".md").write_text(text)
    print(text)
    return 0 if all(r["solved"] for r in done.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
