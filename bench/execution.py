#!/usr/bin/env python3
"""Offline execution under robot delays, lockstep against a temporal plan graph (TPG), in ticks (one move's time).

One-shot: random-32-32-10, warehouse-10-20-10-2-1 and den312d with 32 and 128 robots, planners lacam (first
solution, no refinement: the same search for both executions) and pibt: makespan in move times (t_max: the
instance horizon; a robot not home by then counts as t_max). Lifelong: pibt on the LoRR room example with 64 and
150 robots for 300 ticks: tasks per tick. Delays 0, 0.005 and 0.02 per robot per move time, holds of 2-10 move
times; the same seeds (instance, planner and delay timeline) for every execution of a run. Executions:
``lockstep``; ``tpg`` (``eval.execution.TpgOptions()``: sub-ticks, release on leaving, overdue robots pinned and
routed round when the re-made window's critical path says it pays, lifelong goal changes batched);
``tpg-strict`` (the first executor: release on arrival, no pins, a re-make on every goal change) on the
32-robot one-shot and 64-robot lifelong runs, the before of the before/after, and ``tpg-centre`` there too (a
cell free once its robot's centre has left it: half a move). Every row also carries the executed collisions
(must be 0), window re-makes (and those with a robot pinned, and pins judged not to pay and kept waiting),
robot pinned), rotation groups moved and ticks with a robot waiting on another.

One JSON line per run, appended as it ends (rows already in the file are skipped: resume), then a table with
each row's loss against the same execution without delays, lockstep's loss on the same runs and the
TPG / lockstep ratio.

    nice -n 10 python bench/execution.py --record   # the whole set, into bench/results/execution.jsonl
    nice -n 10 python bench/execution.py --record --kinds lifelong   # one kind of run only
    python bench/execution.py --quick               # one seed, random-32-32-10 32 robots, room 64 robots 100
                                                    # ticks, delays 0 and 0.02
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
from llm_nar_ros.eval.execution import STRICT, TpgOptions, make_delays, run_execution_episode, run_execution_lifelong
from llm_nar_ros.eval.jsonl import read_json_lines
from llm_nar_ros.eval.report.execution import markdown_table
from record import ROOT, add_out_arguments, out_path  # bench/record.py: measuring apart from recording

DELAYS = ("0", "0.005,2,10", "0.02,2,10")
# tpg-centre: a cell is free once its robot's centre has left it (half a move; grid_state's footprint_m 0), for
# robots small against their cells; the default keeps a 0.2 m radius robot's body clear of 0.6 m cells.
EXECUTIONS = {"lockstep": None, "tpg": TpgOptions(), "tpg-strict": STRICT, "tpg-centre": TpgOptions(release_share=0.5)}
SMALL_ONLY = ("tpg-strict", "tpg-centre")
MAPS = ("random-32-32-10", "warehouse-10-20-10-2-1", "den312d")
ONE_SHOT = [(m, n, planner) for n in (32, 128) for m in MAPS for planner in ("lacam", "pibt")]
ROOM = ROOT / "data" / "lorr" / "example_problems" / "room.domain" / "room-example_150.json"
LIFELONG = [("room-example_150", ROOM, n, "pibt") for n in (64, 150)]
QUICK_ONE_SHOT, QUICK_LIFELONG = ONE_SHOT[:2], LIFELONG[:1]
COUNTERS = ("executed_collisions", "window_remakes", "pin_remakes", "pins_kept", "rotation_groups_moved",
            "dependency_wait_ticks", "holds")


def executions(robots: int, kind: str) -> list[str]:
    """Every run gets lockstep and tpg; the small ones also the first executor (the before)."""
    small = robots == (32 if kind == "one-shot" else 64)
    return [e for e in EXECUTIONS if e not in SMALL_ONLY or small]


def key(row: dict) -> tuple:
    return (row["kind"], row["map"], row["robots"], row["planner"], row["execution"], row["delays"], row["seed"],
            row.get("ticks_run"))


def one_shot(map_name: str, robots: int, planner: str, execution: str, delays: str, seed: int) -> dict:
    from llm_nar_ros.planners import make_planner

    inst = random_instance(read_map(MAPS_DIR / f"{map_name}.map"), robots, np.random.default_rng(seed))
    p = make_planner(planner, time_limit_s=5.0, anytime=False, seed=seed)
    res = run_execution_episode(p, inst, "lockstep" if execution == "lockstep" else "tpg",
                                make_delays(robots, delays, seed), inst.horizon(), tpg=EXECUTIONS[execution])
    return {"kind": "one-shot", "map": map_name, "robots": robots, "planner": planner, "execution": execution,
            "delays": delays, "seed": seed, "makespan": res["makespan"], "soc": res["soc"],
            "success_rate": res["success_rate"], "t_max": res["t_max"], "wall_s": round(res["wall_s"], 3),
            **{k: res.get(k, 0) for k in COUNTERS}}


def lifelong(name: str, problem, robots: int, planner: str, execution: str, delays: str, seed: int,
             ticks: int) -> dict:
    from llm_nar_ros.commands.lifelong import build_env
    from llm_nar_ros.planners.lifelong import make_lifelong_planner

    env, _ = build_env(SimpleNamespace(problem=str(problem), map=None, agents=robots, assign="nearest", seed=seed))
    res = run_execution_lifelong(env, make_lifelong_planner(planner, seed=seed), ticks,
                                 "lockstep" if execution == "lockstep" else "tpg", make_delays(robots, delays, seed),
                                 tpg=EXECUTIONS[execution])
    return {"kind": "lifelong", "map": name, "robots": robots, "planner": planner, "execution": execution,
            "delays": delays, "seed": seed, "ticks_run": ticks, "tasks_finished": res["tasks_finished"],
            "throughput_per_tick": res["throughput_per_tick"], "wall_s": round(res["wall_s"], 3),
            **{k: res.get(k, 0) for k in COUNTERS}}


def main() -> int:
    from tqdm import tqdm

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one seed, random-32-32-10 32 robots and room 64 robots "
                    "(100 ticks), delays 0 and 0.02")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--ticks", type=int, default=300, help="lifelong ticks (default 300)")
    ap.add_argument("--kinds", default="one-shot,lifelong", help="the kinds of run to do (default both)")
    add_out_arguments(ap, "execution.jsonl")
    args = ap.parse_args()
    seeds = range(1 if args.quick else args.seeds)
    delays = (DELAYS[0], DELAYS[2]) if args.quick else DELAYS
    ticks = 100 if args.quick else args.ticks
    path = out_path(args, "execution.jsonl")
    rows = read_json_lines(path)[0] if path.exists() else []
    have = {key(r) for r in rows}
    one, life = (QUICK_ONE_SHOT, QUICK_LIFELONG) if args.quick else (ONE_SHOT, LIFELONG)
    # runs in order of size, so a partial record holds whole small sets first
    jobs = [("one-shot", (m, n, p, e, d, s), (m, n, p, e, d, s, None)) for m, n, p in one for d in delays
            for s in seeds for e in executions(n, "one-shot")]
    jobs += [("lifelong", (name, prob, n, p, e, d, s, ticks), (name, n, p, e, d, s, ticks))
             for name, prob, n, p in life for d in delays for s in seeds for e in executions(n, "lifelong")]
    jobs.sort(key=lambda j: j[1][1] if j[0] == "one-shot" else j[1][2] * 2)
    kinds = set(args.kinds.split(","))
    if kinds - {"one-shot", "lifelong"}:
        ap.error(f"--kinds: {sorted(kinds - {'one-shot', 'lifelong'})} (known: one-shot, lifelong)")
    jobs = [j for j in jobs if j[0] in kinds]
    todo = [(kind, a) for kind, a, k in jobs if (kind,) + k not in have]
    print(f"seeds {list(seeds)}; {len(todo)} run(s) to do, {len(jobs) - len(todo)} already in {path}", file=sys.stderr)
    with open(path, "a") as f:
        for kind, a in tqdm(todo, desc="execution", unit="run", file=sys.stderr):
            row = one_shot(*a) if kind == "one-shot" else lifelong(*a)
            rows.append(row)
            f.write(json.dumps(row) + "\n")
            f.flush()
    text = markdown_table(rows)
    path.with_suffix(".md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
