#!/usr/bin/env python3
"""How long a TPG window takes to make: ``planners.window.plan_window`` for lifelong PIBT in LoRR's room.

While a window request is open the graph starts no new move (core/tpg_clock.py), so the planner's time per
window is fleet time lost. Two cases per fleet size: a *fresh* state, and the same state asked for again (a
repeated joint state: the shield sends every robot away from its goal on a detour round the parked ones,
nar/acting.PibtShield's escape, one breadth-first search per such robot). Prints the median and worst of
``--repeats`` windows per case, in ms.

    python bench/window_latency.py                  # 64 and 150 robots, 16-step windows
    python bench/window_latency.py --robots 150 --repeats 5
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from types import SimpleNamespace

from record import ROOT   # bench/record.py

ROOM = ROOT / "data" / "lorr" / "example_problems" / "room.domain" / "room-example_150.json"


def measure(robots: int, repeats: int, length: int, seed: int) -> dict:
    from llm_nar_ros.commands.lifelong import build_env
    from llm_nar_ros.planners.lifelong import make_lifelong_planner
    from llm_nar_ros.planners.window import plan_window

    env, _ = build_env(SimpleNamespace(problem=str(ROOM), map=None, agents=robots, assign="nearest", seed=seed))
    out = {"robots": robots, "window": length, "seed": seed}
    for case in ("fresh", "repeated"):
        times = []
        for _ in range(repeats):
            planner = make_lifelong_planner("pibt", seed=seed)
            planner.reset(env.grid, env.starts)
            positions = [tuple(p) for p in env.positions]
            if case == "repeated":   # the state was asked for once already
                plan_window(planner, positions, env.goals(), 0, length, env.grid)
            t0 = time.perf_counter()
            plan_window(planner, positions, env.goals(), 1, length, env.grid)
            times.append(1000.0 * (time.perf_counter() - t0))
        out[case] = {"median_ms": round(statistics.median(times), 1), "max_ms": round(max(times), 1)}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", default="64,150", help="fleet sizes (default 64,150)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--window", type=int, default=16, help="plan steps (default 16, grid_state's)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"seed {args.seed}", file=sys.stderr)
    for n in (int(v) for v in args.robots.split(",")):
        print(json.dumps(measure(n, args.repeats, args.window, args.seed)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
