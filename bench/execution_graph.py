#!/usr/bin/env python3
"""Execution on the node graph: lockstep against a temporal plan graph (execution: tpg) with the simulator's
delays (issue 28's graph targets). Each case is one bring-up of the whole graph (scripts/bringup.sh, real DDS):

- ``oneshot-128``: 128 robots on random-32-32-10 (llm-nar make-params, seed 0), LaCAM* (`--planner lacam`),
  one episode: makespan in graph seconds;
- ``lifelong-150``: LoRR's room example (150 robots, its task file), pibt, ``--duration`` graph seconds: tasks
  done per graph minute.

Each runs with ``--execution`` lockstep and tpg and ``--delays`` (per robot per graph second, holds of LO..HI
graph seconds; kinematic_sim's seeded model, the same timeline for both executions). A row per run: the figures
of the monitor's last line (executed collisions, tpg_refusals, windows, moves) and the run's overhead per robot
move (graph seconds per move and robot). One JSON row per run goes to --out (default
bench/results/execution-graph.jsonl with --record); a run already there is skipped (--force runs it again).

    source scripts/env.sh && python bench/execution_graph.py --record [--cases oneshot-128,lifelong-150]
        [--executions lockstep,tpg] [--delays 0.02,2,10] [--duration 300] [--speedup 1]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

from record import add_out_arguments, out_path  # bench/record.py: measuring apart from recording

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from llm_nar_ros.domains import domain as project_domain  # noqa: E402
from llm_nar_ros.eval.jsonl import read_json_lines  # noqa: E402

ROOM = ROOT / "data" / "lorr" / "example_problems" / "room.domain" / "room-example_150.json"
RANDOM_MAP = ROOT / "test" / "data" / "maps" / "random-32-32-10.map"


def run(cmd: list[str], timeout: float) -> subprocess.CompletedProcess:
    print("+ " + " ".join(cmd), file=sys.stderr, flush=True)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def last_json(text: str) -> dict:
    for line in reversed(text.strip().splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    return {}


def params_for(name: str, work: Path, seed: int, step_timeout_s: float, footprint_m: float) -> tuple[Path, list[str]]:
    """The params file and the bring-up arguments of a case."""
    work.mkdir(parents=True, exist_ok=True)
    if name == "oneshot-128":
        res = run(["llm-nar", "make-params", "--map", str(RANDOM_MAP), "--agents", "128", "--seed", str(seed),
                   "--out", str(work)], 300)
        params = next(work.glob("random-32-32-10_agents-128*.yaml"), None)
        args = ["--planner", "lacam"]
    elif name == "lifelong-150":
        res = run(["llm-nar", "make-params", "--lorr", str(ROOM), "--out", str(work)], 300)
        params = work / f"{ROOM.stem}_lifelong.yaml"
        args = ["--lifelong", "--planner", "pibt", "--tasks", str(ROOM)]
    else:
        raise SystemExit(f"unknown case {name!r} (known: oneshot-128, lifelong-150)")
    if res.returncode != 0 or params is None or not params.is_file():
        raise SystemExit(f"make-params failed: {res.stderr[-2000:]}")
    # A move may meet several holds back to back (at 0.02 per robot per second, 128 robots and 10 s holds a robot
    # held twice on one move is a matter of minutes): grid_state's step_timeout_s (20 s in every params file) is
    # a fault bound, set here above the delays the run injects.
    text = params.read_text()
    pattern = re.compile(r"step_timeout_s: [0-9.]+")
    if not pattern.search(text):
        raise SystemExit(f"{params}: no grid_state step_timeout_s to set")
    # grid_state's footprint_m (execution tpg: a cell is free once its robot's centre is half a cell plus this away)
    params.write_text(pattern.sub(f"step_timeout_s: {float(step_timeout_s)}, footprint_m: {float(footprint_m)}",
                                  text, count=1))
    return params, args


def one(name: str, execution: str, args, work: Path) -> dict:
    params, extra = params_for(name, work, args.seed, args.step_timeout, args.footprint)
    log_dir = work / f"bringup-{execution}"
    cmd = [str(ROOT / "scripts/bringup.sh"), str(params), *extra, "--execution", execution, "--seed", str(args.seed),
           "--domain", str(args.domain), "--timeout", str(args.timeout), "--log-dir", str(log_dir), "--no-view",
           "--no-picture"]
    if args.delays and args.delays != "0":
        cmd += ["--delays", args.delays]
    if name.startswith("lifelong"):
        cmd += ["--duration", str(args.duration)]
    if args.speedup != 1:
        cmd += ["--speedup", str(args.speedup)]
    t0 = time.perf_counter()
    res = run(cmd, timeout=args.timeout + 900)
    wall = time.perf_counter() - t0
    m = last_json(res.stdout)
    if not m:
        raise SystemExit(f"bring-up gave no metrics (exit {res.returncode}): {res.stderr[-2000:]}")
    events = [json.loads(line) for line in (log_dir / "events.jsonl").read_text().splitlines() if line.strip()]
    start = next((e["stamp"] for e in events if e["event"] == "episode_start"), None)
    finish = next((e["stamp"] for e in events if e["event"] == "episode_finish"), None)
    graph_s = (finish - start) if start is not None and finish is not None else None
    robots = 128 if name == "oneshot-128" else 150
    moves = m.get("moves")
    if moves is None and execution == "lockstep":
        moves = None   # lockstep counts steps, not moves (soc is the robots' steps off their goals)
    row = {"case": name, "execution": execution, "delays": args.delays, "robots": robots, "seed": args.seed,
           "speedup": args.speedup, "step_timeout_s": args.step_timeout,
           "footprint_m": args.footprint if execution == "tpg" else None, "exit": res.returncode, "ok": m.get("ok"),
           "reason": m.get("reason"),
           "wall_s": round(wall, 1), "graph_s": None if graph_s is None else round(graph_s, 2),
           "steps": m.get("steps"), "executed_collisions": m.get("executed_collisions"),
           "tpg_refusals": m.get("tpg_refusals"), "refused": m.get("events", {}).get("refused", 0),
           "holds": m.get("events", {}).get("robot_delayed", 0), "windows": m.get("windows"), "moves": moves,
           "tpg_waits": m.get("tpg_waits"), "success_rate": m.get("success_rate"), "makespan_s": m.get("makespan_s"),
           "tasks_done": m.get("tasks_done"), "tasks_per_minute": m.get("tasks_per_minute"),
           "idle_per_move_s": m.get("idle_per_move_s"),
           "log_dir": str(log_dir.relative_to(ROOT)) if ROOT in log_dir.parents else str(log_dir)}
    if moves and graph_s:
        # The graph's time per robot move: graph seconds x robots / moves (lower is better; lockstep has none).
        row["graph_s_per_move_per_robot"] = round(graph_s * robots / moves, 3)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="oneshot-128,lifelong-150")
    ap.add_argument("--executions", default="lockstep,tpg")
    ap.add_argument("--delays", default="0.02,2,10", help="P,LO,HI per robot per graph second ('0': none)")
    ap.add_argument("--duration", type=float, default=300.0, help="lifelong: graph seconds per run (default 300)")
    ap.add_argument("--speedup", type=float, default=1.0, help="sim time speedup (default 1: 128+ robots on 2 cores)")
    ap.add_argument("--timeout", type=float, default=1800.0, help="wall seconds a one-shot run may take")
    ap.add_argument("--step-timeout", type=float, default=60.0,
                    help="grid_state step_timeout_s of the runs (default 60: above 10 s holds met back to back)")
    ap.add_argument("--footprint", type=float, default=0.2,
                    help="grid_state footprint_m of the tpg runs (default 0.2, the robot's radius)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--domain", type=int, default=None)
    ap.add_argument("--force", action="store_true")
    add_out_arguments(ap, "execution-graph.jsonl")
    args = ap.parse_args(argv)
    args.domain = project_domain("bench-graph", 0) if args.domain is None else args.domain
    out = out_path(args, "execution-graph.jsonl")
    print(f"seed {args.seed}, delays {args.delays}, speedup x{args.speedup:g}, out {out}", file=sys.stderr)
    key = lambda r: (r["case"], r["execution"], r["delays"], r["seed"],  # noqa: E731
                     r.get("footprint_m", 0.2) if r["execution"] == "tpg" else None)
    for name in args.cases.split(","):
        for execution in args.executions.split(","):
            rows = read_json_lines(out)[0] if out.is_file() else []
            want = (name, execution, args.delays, args.seed, args.footprint if execution == "tpg" else None)
            if any(key(r) == want for r in rows) and not args.force:
                print(f"{name} {execution}: already in {out} (--force runs it again)", file=sys.stderr)
                continue
            work = ROOT / "out" / "execution-graph" / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"
            row = one(name, execution, args, work)
            rows = [r for r in rows if key(r) != want] + [row]
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text("".join(json.dumps(r) + "\n" for r in rows))
            print(json.dumps(row), flush=True)
    for r in read_json_lines(out)[0] if out.is_file() else []:
        print(f"{r['case']:13s} {r['execution']:8s} delays {r['delays']:10s} {r['reason']!s:12s} graph "
              f"{r['graph_s']} s  makespan {r.get('makespan_s')}  tasks/min {r.get('tasks_per_minute')}  "
              f"collisions {r['executed_collisions']}  tpg refusals {r.get('tpg_refusals')}  holds {r['holds']}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    raise SystemExit(main())
