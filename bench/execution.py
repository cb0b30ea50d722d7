#!/usr/bin/env python3
"""Offline execution under robot delays, lockstep against a temporal plan graph (TPG), in ticks (one move's time).

One-shot: random-32-32-10 with 32 robots, planners lacam (first solution, no refinement: the same search for
both executions) and pibt, delays 0, 0.005 and 0.02 per robot per tick with holds of 2-10 ticks, seeds 0..2:
makespan in ticks (t_max: the instance horizon; a run that does not finish counts as t_max). Lifelong: pibt on
the LoRR room example with 64 robots for 300 ticks: tasks per tick. Every row also carries the executed
collisions (must be 0), window re-makes, rotation groups moved and ticks with a robot waiting on another.

One JSON line per run, appended as it ends (rows already in the file are skipped: resume), then a table with
each row's loss against the same execution without delays.

    python bench/execution.py                 # the whole set, into a fresh out/bench/execution/<time>/
    python bench/execution.py --quick         # one seed, delays 0 and 0.02, lifelong 100 ticks
    python bench/execution.py --record        # into bench/results/execution.jsonl
"""

from __future__ import annotations

import argparse
import json
import sys
from types import SimpleNamespace

import numpy as np

from llm_nar_ros.core.instance import random_instance
from llm_nar_ros.core.movingai import read_map
from llm_nar_ros.eval.evaluate import MAPS_DIR
from llm_nar_ros.eval.execution import EXECUTIONS, make_delays, run_execution_episode, run_execution_lifelong
from llm_nar_ros.eval.jsonl import read_json_lines
from record import ROOT, add_out_arguments, out_path  # bench/record.py: measuring apart from recording

DELAYS = ("0", "0.005,2,10", "0.02,2,10")
ONE_SHOT = [("random-32-32-10", 32, planner) for planner in ("lacam", "pibt")]
LIFELONG = [("room-example_150", ROOT / "data" / "lorr" / "example_problems" / "room.domain" /
             "room-example_150.json", 64, "pibt")]
COUNTERS = ("executed_collisions", "window_remakes", "rotation_groups_moved", "dependency_wait_ticks", "holds")


def key(row: dict) -> tuple:
    return (row["kind"], row["map"], row["robots"], row["planner"], row["execution"], row["delays"], row["seed"],
            row.get("ticks_run"))


def one_shot(map_name: str, robots: int, planner: str, execution: str, delays: str, seed: int) -> dict:
    from llm_nar_ros.planners import make_planner

    inst = random_instance(read_map(MAPS_DIR / f"{map_name}.map"), robots, np.random.default_rng(seed))
    p = make_planner(planner, time_limit_s=5.0, anytime=False, seed=seed)
    res = run_execution_episode(p, inst, execution, make_delays(robots, delays, seed), inst.horizon())
    return {"kind": "one-shot", "map": map_name, "robots": robots, "planner": planner, "execution": execution,
            "delays": delays, "seed": seed, "makespan": res["makespan"], "soc": res["soc"],
            "success_rate": res["success_rate"], "t_max": res["t_max"], "wall_s": round(res["wall_s"], 3),
            **{k: res[k] for k in COUNTERS}}


def lifelong(name: str, problem, robots: int, planner: str, execution: str, delays: str, seed: int,
             ticks: int) -> dict:
    from llm_nar_ros.commands.lifelong import build_env
    from llm_nar_ros.planners.lifelong import make_lifelong_planner

    env, _ = build_env(SimpleNamespace(problem=str(problem), map=None, agents=robots, assign="nearest", seed=seed))
    res = run_execution_lifelong(env, make_lifelong_planner(planner, seed=seed), ticks, execution,
                                 make_delays(robots, delays, seed))
    return {"kind": "lifelong", "map": name, "robots": robots, "planner": planner, "execution": execution,
            "delays": delays, "seed": seed, "ticks_run": ticks, "tasks_finished": res["tasks_finished"],
            "throughput_per_tick": res["throughput_per_tick"], "wall_s": round(res["wall_s"], 3),
            **{k: res[k] for k in COUNTERS}}


def table(rows: list[dict]) -> str:
    """Means over seeds per (run, execution, delays), and the loss against the same execution without delays."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["kind"], r["map"], r["robots"], r["planner"], r.get("ticks_run"), r["execution"],
                           r["delays"]), []).append(r)
    head = ["run", "planner", "execution", "delays", "seeds", "makespan (ticks)", "tasks per tick", "loss vs 0",
            "collisions", "re-makes", "rotations", "wait ticks"]
    out = ["| " + " | ".join(head) + " |", "|---|---|---|---|" + "---:|" * (len(head) - 4)]
    for k, rs in groups.items():
        metric = "makespan" if k[0] == "one-shot" else "throughput_per_tick"
        value = float(np.mean([r[metric] for r in rs]))
        base = groups.get(k[:-1] + ("0",))
        loss = "–"
        if base and k[-1] != "0":
            b = float(np.mean([r[metric] for r in base]))
            change = value / b - 1 if metric == "makespan" else 1 - value / b   # a loss is positive
            loss = f"{100 * change:+.0f}%"
        run = f"{k[1]} {k[2]} robots" + (f" {k[4]} ticks" if k[4] else "")
        out.append("| " + " | ".join([
            run, k[3], k[5], k[6], str(len(rs)),
            f"{value:.1f}" if metric == "makespan" else "–", f"{value:.3f}" if metric != "makespan" else "–", loss,
            str(sum(r["executed_collisions"] for r in rs)),
            *(f"{np.mean([r[c] for r in rs]):.0f}" for c in ("window_remakes", "rotation_groups_moved",
                                                                 "dependency_wait_ticks"))]) + " |")
    return "\n".join(out) + "\n"


def main() -> int:
    from tqdm import tqdm

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one seed, delays 0 and 0.02, lifelong 100 ticks")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--ticks", type=int, default=300, help="lifelong ticks (default 300)")
    add_out_arguments(ap, "execution.jsonl")
    args = ap.parse_args()
    seeds = range(1 if args.quick else args.seeds)
    delays = (DELAYS[0], DELAYS[2]) if args.quick else DELAYS
    ticks = 100 if args.quick else args.ticks
    path = out_path(args, "execution.jsonl")
    rows = read_json_lines(path)[0] if path.exists() else []
    have = {key(r) for r in rows}
    jobs = [("one-shot", (m, n, p, e, d, s), (m, n, p, e, d, s, None)) for m, n, p in ONE_SHOT for d in delays
            for e in EXECUTIONS for s in seeds]
    jobs += [("lifelong", (name, prob, n, p, e, d, s, ticks), (name, n, p, e, d, s, ticks))
             for name, prob, n, p in LIFELONG for d in delays for e in EXECUTIONS for s in seeds]
    todo = [(kind, a) for kind, a, k in jobs if (kind,) + k not in have]
    print(f"seeds {list(seeds)}; {len(todo)} run(s) to do, {len(jobs) - len(todo)} already in {path}", file=sys.stderr)
    with open(path, "a") as f:
        for kind, a in tqdm(todo, desc="execution", unit="run", file=sys.stderr):
            row = one_shot(*a) if kind == "one-shot" else lifelong(*a)
            rows.append(row)
            f.write(json.dumps(row) + "\n")
            f.flush()
    text = table(rows)
    path.with_suffix(".md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
