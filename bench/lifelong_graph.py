#!/usr/bin/env python3
"""The lifelong graph against ``llm-nar lifelong`` on the same tasks (issue 27's first target).

Two runs of the whole node graph (scripts/bringup.sh --lifelong: simulator, mocap, grid_state, dispatcher,
task_manager, lifelong_planner, monitor), ``--duration`` graph seconds each (sim time, ``--speedup`` x):

- ``room``: the LoRR room example (data/lorr/.../room-example_150.json: 150 robots, 64 x 64, its task file);
- ``warehouse``: 32 robots on POGEMA's warehouse map, the seeded generator (POGEMA's on_target: restart).

Then ``llm-nar lifelong`` runs the same planner on the same tasks (the same problem file; the same map, seed and
per-robot goal generators) for as many steps as the graph made, and the row compares tasks finished. The graph
keeps >= 90% of the offline throughput (the target). One JSON row per run goes to --out (default
bench/results/lifelong-graph.jsonl with --record); a case already there is skipped (--force re-runs it).

    source scripts/env.sh && python bench/lifelong_graph.py --record [--cases room,warehouse] [--speedup 4]
"""

from __future__ import annotations

import argparse
import json
import os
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
WAREHOUSE_MAPS = ROOT / "bench" / "pogema" / "lifelong" / "03-warehouse-maps.yaml"
TARGET = 0.9


def warehouse_map(out: Path) -> Path:
    """POGEMA's warehouse map as an ASCII file ('.' free, '@' blocked), for make-params and llm-nar lifelong."""
    import yaml

    maps = yaml.safe_load(WAREHOUSE_MAPS.read_text())
    name, text = next(iter(maps.items()))
    rows = [r.strip() for r in text.strip().splitlines() if r.strip()]
    # POGEMA: '#' is an obstacle; '.', '@' (start cells), '$' (target cells) and '!' are free.
    path = out / f"{name}.txt"
    path.write_text("\n".join("".join("@" if ch == "#" else "." for ch in r) for r in rows) + "\n")
    return path


def run(cmd: list[str], timeout: float, **kw) -> subprocess.CompletedProcess:
    print("+ " + " ".join(cmd), file=sys.stderr, flush=True)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kw)


def last_json(text: str) -> dict:
    for line in reversed(text.strip().splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    return {}


def case(name: str, args, work: Path) -> dict:
    work.mkdir(parents=True, exist_ok=True)
    seed = args.seed
    if name == "room":
        make = ["llm-nar", "make-params", "--lorr", str(ROOM), "--out", str(work)]
        params = work / f"{ROOM.stem}_lifelong.yaml"
        tasks = ["--tasks", str(ROOM)]
        offline_src = ["--problem", str(ROOM)]
    else:
        mp = warehouse_map(work)
        make = ["llm-nar", "make-params", "--map", str(mp), "--agents", "32", "--lifelong", "--seed", str(seed),
                "--out", str(work)]
        params = work / f"{mp.stem}_agents-32_lifelong.yaml"
        tasks = []
        offline_src = ["--map", str(mp), "--agents", "32"]
    res = run(make, 120)
    if res.returncode != 0:
        raise SystemExit(f"make-params failed: {res.stderr}")
    log_dir = work / "bringup"
    cmd = [str(ROOT / "scripts/bringup.sh"), str(params), "--lifelong", "--planner", args.planner, *tasks,
           "--duration", str(args.duration), "--seed", str(seed), "--domain", str(args.domain),
           "--timeout", "600", "--log-dir", str(log_dir), "--no-view"]
    if args.speedup != 1:
        cmd += ["--speedup", str(args.speedup)]
    t0 = time.perf_counter()
    res = run(cmd, timeout=args.duration / args.speedup * 20 + 900)
    wall = time.perf_counter() - t0
    graph = last_json(res.stdout)
    if not graph:
        raise SystemExit(f"bring-up gave no metrics (exit {res.returncode}): {res.stderr[-2000:]}")
    steps = int(graph["steps"])
    off_dir = work / "offline"
    res = run(["llm-nar", "lifelong", *offline_src, "--planner", args.planner, "--steps", str(steps), "--seed",
               str(seed), "--out", str(off_dir), "--no-progress", "--json"], timeout=3600)
    offline = last_json(res.stdout)
    if not offline:
        raise SystemExit(f"llm-nar lifelong gave no metrics: {res.stderr[-2000:]}")
    done_graph, done_off = int(graph.get("tasks_done", 0)), int(offline["tasks_finished"])
    ratio = done_graph / done_off if done_off else None
    return {"case": name, "planner": args.planner, "robots": 150 if name == "room" else 32, "seed": seed,
            "graph_seconds": graph.get("graph_seconds"), "duration_s": args.duration, "speedup": args.speedup,
            "wall_s": round(wall, 1), "exit": res.returncode, "steps": steps, "graph_tasks_done": done_graph,
            "offline_tasks_finished": done_off, "ratio": None if ratio is None else round(ratio, 4),
            "target": TARGET, "meets_target": ratio is not None and ratio >= TARGET,
            "graph_throughput_per_step": round(done_graph / steps, 4) if steps else None,
            "offline_throughput_per_step": offline.get("throughput_per_step"),
            "executed_collisions": graph.get("executed_collisions"), "graph_ok": graph.get("ok"),
            "graph_reason": graph.get("reason"), "offline_events": graph.get("offline_events"),
            "log_dir": str(log_dir.relative_to(ROOT)) if ROOT in log_dir.parents else str(log_dir)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="room,warehouse")
    ap.add_argument("--planner", default="pibt")
    ap.add_argument("--duration", type=float, default=600.0, help="graph seconds per run (default 600)")
    # x2: at x4 on this 2-core machine, busy, the dispatcher's poses lagged enough for robots to overshoot a cell
    ap.add_argument("--speedup", type=float, default=2.0, help="sim time speedup (default 2)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--domain", type=int, default=None)
    ap.add_argument("--force", action="store_true")
    add_out_arguments(ap, "lifelong-graph.jsonl")
    args = ap.parse_args(argv)
    # bench-graph's first domain (bench/graph.py's, not run at the same time); the soak takes its second
    args.domain = project_domain("bench-graph", 0) if args.domain is None else args.domain
    out = out_path(args, "lifelong-graph.jsonl")
    print(f"seed {args.seed}, planner {args.planner}, {args.duration:g} graph s at x{args.speedup:g}, out {out}",
          file=sys.stderr)
    done = {r["case"]: r for r in read_json_lines(out)[0]} if out.is_file() else {}
    for name in args.cases.split(","):
        if name in done and not args.force:
            print(f"{name}: already in {out} (--force re-runs it)", file=sys.stderr)
            continue
        row = case(name, args, ROOT / "out" / "lifelong-graph" / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}")
        rows = [r for r in (read_json_lines(out)[0] if out.is_file() else []) if r["case"] != name] + [row]
        out.write_text("".join(json.dumps(r) + "\n" for r in rows))
        print(json.dumps(row), flush=True)
    for r in read_json_lines(out)[0]:
        print(f"{r['case']:10s} {r['robots']:4d} robots  steps {r['steps']:5d}  graph {r['graph_tasks_done']:5d}  "
              f"offline {r['offline_tasks_finished']:5d}  ratio {r['ratio']}  "
              f"({'meets' if r['meets_target'] else 'BELOW'} {TARGET:.0%})  collisions {r['executed_collisions']}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    raise SystemExit(main())
