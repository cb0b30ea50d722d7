#!/usr/bin/env python3
"""The floor under a one-shot makespan with delays: what no execution of the same paths can beat.

For each one-shot run of bench/execution.py (map, robots, planner, seed) the TPG run without delays gives each
robot's moves; then each robot alone makes those moves under the run's delay timeline (``eval.execution.
solo_finish``: held whenever the delay model holds it while it still has moves to make, nobody to wait for).
The slowest robot's finish is a floor under the makespan of any execution that takes the robots along those
paths (pins re-route robots, so they may beat it, rarely); its loss against TPG without delays tells how much of
the 15% target delays alone use up before any robot waits on another.

One JSON line per run and delay rate, appended as it ends (resume: rows already in the file are skipped), then
the table of floor and measured TPG loss (TPG from bench/results/execution.jsonl where recorded).

    nice -n 10 python bench/execution_floor.py --record    # into bench/results/execution-floor.jsonl
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from execution import DELAYS, EXECUTIONS, ONE_SHOT   # bench/execution.py: the same runs
from llm_nar_ros.core.instance import random_instance
from llm_nar_ros.core.movingai import read_map
from llm_nar_ros.eval.evaluate import MAPS_DIR
from llm_nar_ros.eval.execution import make_delays, moves_per_robot, run_execution_episode, solo_finish
from llm_nar_ros.eval.jsonl import read_json_lines
from llm_nar_ros.eval.report.execution import floor_lines
from record import RECORD, add_out_arguments, out_path  # bench/record.py: measuring apart from recording


def key(row: dict) -> tuple:
    return row["map"], row["robots"], row["planner"], row["delays"], row["seed"]


def floors(map_name: str, robots: int, planner: str, seed: int, delays: list[str]) -> list[dict]:
    """The run's rows, one per delay rate: the TPG makespan without delays and the solo floor."""
    from llm_nar_ros.planners import make_planner

    inst = random_instance(read_map(MAPS_DIR / f"{map_name}.map"), robots, np.random.default_rng(seed))
    p = make_planner(planner, time_limit_s=5.0, anytime=False, seed=seed)
    t_max = inst.horizon()
    base = run_execution_episode(p, inst, "tpg", make_delays(robots, "0", seed), t_max, tpg=EXECUTIONS["tpg"])
    moves = moves_per_robot(base["positions"])
    out = []
    for d in delays:
        done = solo_finish(moves, make_delays(robots, d, seed), t_max)
        out.append({"kind": "one-shot", "map": map_name, "robots": robots, "planner": planner, "delays": d,
                    "seed": seed, "tpg0_makespan": base["makespan"], "tpg0_csr": base["csr"],
                    "max_moves": max(moves), "floor_makespan": max(t_max if f is None else f for f in done)})
    return out


def main() -> int:
    from tqdm import tqdm

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    add_out_arguments(ap, "execution-floor.jsonl")
    args = ap.parse_args()
    path = out_path(args, "execution-floor.jsonl")
    rows = read_json_lines(path)[0] if path.exists() else []
    have = {key(r) for r in rows}
    delays = [d for d in DELAYS if d != "0"]
    todo = [(m, n, p, s) for m, n, p in ONE_SHOT for s in range(args.seeds)
            if any((m, n, p, d, s) not in have for d in delays)]
    print(f"seeds {list(range(args.seeds))}; {len(todo)} run(s) to do", file=sys.stderr)
    with open(path, "a") as f:
        for m, n, p, s in tqdm(todo, desc="floor", unit="run", file=sys.stderr):
            for row in floors(m, n, p, s, delays):
                if key(row) not in have:
                    rows.append(row)
                    f.write(json.dumps(row) + "\n")
                    f.flush()
    recorded = RECORD / "execution.jsonl"     # the measured TPG runs, where recorded
    text = "\n".join(floor_lines(rows, read_json_lines(recorded)[0] if recorded.exists() else [])) + "\n"
    path.with_suffix(".md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
