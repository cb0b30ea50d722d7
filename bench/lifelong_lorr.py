#!/usr/bin/env python3
"""The LoRR example problems (data/lorr/example_problems) run with ``llm-nar lifelong``: tasks finished,
throughput, per-step planning time (p50/p95/max) and executed collisions, one row per (problem, robots,
planner), into ``lifelong-lorr.jsonl`` (rows already there are skipped: resume) and a table beside it (.md).

The warehouse example has 2,500 robots; its 1,000-robot row (the first 1,000 of its agent file) is the
issue's 1 s-per-step check at fleet size (LoRR's budget: one step per second of wall clock).

    python bench/lifelong_lorr.py                       # every example, pibt, 500 steps
    python bench/lifelong_lorr.py --planners pibt,nar --steps 300 --record
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from llm_nar_ros.eval.jsonl import read_json_lines
from record import ROOT, add_out_arguments, out_path  # bench/record.py: measuring apart from recording

EXAMPLES = ROOT / "data" / "lorr" / "example_problems"
# (problem file, robots: None = its teamSize)
PROBLEMS = [("maze.domain/maze-example_40.json", None), ("room.domain/room-example_150.json", None),
            ("random.domain/random-example_400.json", None), ("warehouse.domain/fulfill-example_2500.json", 1000)]
COLUMNS = ("problem", "robots", "planner", "steps", "tasks_finished", "errands_finished", "throughput_per_step",
           "plan_time_p50_s", "plan_time_p95_s", "plan_time_max_s", "idle_share", "task_latency_p50_steps",
           "executed_collisions")


def run(problem: str, robots, planner: str, steps: int, seed: int, out_dir: Path) -> dict:
    name = Path(problem).stem
    cmd = ["llm-nar", "lifelong", "--problem", str(EXAMPLES / problem), "--planner", planner, "--steps",
           str(steps), "--seed", str(seed), "--json", "--no-progress",
           "--out", str(out_dir / f"{name}-{robots or 'all'}-{planner}-s{seed}")]
    if robots:
        cmd += ["--agents", str(robots)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit {done.returncode}\n{done.stderr[-2000:]}")
    m = json.loads(done.stdout.strip().splitlines()[-1])
    return {"problem": name, **m}


def table(rows) -> str:
    out = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    out += ["| " + " | ".join(str(r.get(c)) for c in COLUMNS) + " |" for r in rows]
    return "\n".join(out) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planners", default="pibt", help="comma-separated lifelong planners (default pibt)")
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    add_out_arguments(ap, "lifelong-lorr.jsonl")
    args = ap.parse_args()
    path = out_path(args, "lifelong-lorr.jsonl")
    print(f"seed {args.seed}; rows to {path}", file=sys.stderr)
    rows = read_json_lines(path)[0] if path.exists() else []
    have = {(r["problem"], r["robots"], r["planner"], r["steps"]) for r in rows}
    for planner in args.planners.split(","):
        for problem, robots in PROBLEMS:
            key_robots = robots
            name = Path(problem).stem
            if any(k[0] == name and k[2] == planner and k[3] == args.steps and (key_robots is None or
                   k[1] == key_robots) for k in have):
                continue
            print(f"{name} {robots or 'teamSize'} robots, {planner}, {args.steps} steps ...", file=sys.stderr)
            # Each run's own folder (LoRR output, plot, snapshots) under out/, not in the record: the record is the row.
            row = run(problem, robots, planner, args.steps, args.seed, ROOT / "out" / "bench" / "lifelong-lorr-runs")
            rows.append(row)
            with open(path, "a") as f:
                f.write(json.dumps(row) + "\n")
    text = table(rows)
    path.with_suffix(".md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
