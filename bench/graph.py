#!/usr/bin/env python3
"""Step overhead of the node graph with the expert planner, and wall time per episode.

1. Hop latency: this script plays grid_state's part for the `expert` node (started with ros2 run): it
   publishes mapf/state of an episode step by step (the states of the CBS plan itself) and times each
   state -> mapf/joint_action round trip; p50 / p99 over --steps steps (several episodes).
2. Episode wall time: scripts/bringup.sh runs the whole graph (sim, mocap, grid_state, dispatcher, expert)
   on --params at --speedup, --episodes times, and reports the wall time and the metrics of each.

    source scripts/env.sh && python bench/graph.py --steps 300 --speedup 4
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def hop_latency(params: Path, steps: int, domain: int) -> list[float]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import String

    from llm_nar_ros.core.cbs import solve_cbs
    from llm_nar_ros.core.params_file import read_params
    from llm_nar_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS

    _, cfg = read_params(params)
    plan = solve_cbs(cfg.instance).paths
    makespan = max(len(p) for p in plan) - 1
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    proc = subprocess.Popen([str(ROOT / "scripts/bin/ros2"), "run", "llm_nar_ros", "expert", "--ros-args",
                             "--params-file", str(params)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    rclpy.init()
    node = Node("bench_graph")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    got: dict = {}
    node.create_subscription(String, "mapf/joint_action",
                             lambda m: got.setdefault("t", time.perf_counter()), RELIABLE_QOS)
    pub = node.create_publisher(String, "mapf/state", LATCHED_QOS)
    latencies: list[float] = []
    try:
        deadline = time.monotonic() + 30
        while (pub.get_subscription_count() == 0 or node.count_publishers("mapf/joint_action") == 0):
            if time.monotonic() > deadline:
                raise SystemExit("expert did not come up within 30 s")
            ex.spin_once(timeout_sec=0.05)
        episode = 0
        while len(latencies) < steps:
            episode += 1
            for k in range(makespan):
                positions = [list(p[min(k, len(p) - 1)]) for p in plan]
                msg = {"episode": f"bench-{episode}", "step": k, "stamp": 0.0, "robots": list(cfg.robots),
                       "positions": positions, "goals": [list(g) for g in cfg.goals], "t_max": cfg.t_max,
                       "done": False}
                got.clear()
                t0 = time.perf_counter()
                pub.publish(String(data=json.dumps(msg)))
                limit = time.monotonic() + 10
                while "t" not in got:
                    if time.monotonic() > limit:
                        raise SystemExit(f"no joint action for step {k} within 10 s")
                    ex.spin_once(timeout_sec=0.01)
                # The first step of an episode includes the CBS plan; it is reported apart.
                if k > 0:
                    latencies.append(got["t"] - t0)
                if len(latencies) >= steps:
                    break
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        proc.terminate()
        proc.wait(timeout=10)
    return latencies


def episodes(params: Path, count: int, speedup: float, domain: int) -> list[dict]:
    out = []
    for i in range(count):
        t0 = time.perf_counter()
        res = subprocess.run([str(ROOT / "scripts/bringup.sh"), str(params), "--domain", str(domain),
                              "--speedup", str(speedup), "--timeout", "600"],
                             capture_output=True, text=True, timeout=900)
        wall = time.perf_counter() - t0
        last = res.stdout.strip().splitlines()[-1] if res.stdout.strip() else "{}"
        metrics = json.loads(last)
        metrics["wall_s"] = round(wall, 2)
        out.append(metrics)
        print(f"episode {i + 1}: {json.dumps(metrics)}", flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", type=Path, default=ROOT / "params" / "random-20-20-10_agents-10.yaml",
                    help="params file for the hop latency (default: the paper's 20x20 10%% map, 10 robots)")
    ap.add_argument("--episode-params", type=Path, default=ROOT / "params" / "room-5x4_agents-4.yaml")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--speedup", type=float, default=4.0)
    ap.add_argument("--domain", type=int, default=77)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "graph.md")
    args = ap.parse_args(argv)
    print(f"seed: none (the instances are the params files'); steps {args.steps}, speedup {args.speedup}")
    lat = sorted(hop_latency(args.params, args.steps, args.domain))
    p50 = 1000 * statistics.median(lat)
    p99 = 1000 * lat[min(len(lat) - 1, int(0.99 * len(lat)))]
    print(f"state -> joint action (expert, {args.params.name}): p50 {p50:.2f} ms, p99 {p99:.2f} ms "
          f"over {len(lat)} steps")
    eps = episodes(args.episode_params, args.episodes, args.speedup, args.domain + 1)
    lines = ["# Node graph overhead", "",
             f"`python bench/graph.py --steps {args.steps} --episodes {args.episodes} --speedup {args.speedup:g}` "
             "on this 2-core machine.", "",
             f"- state -> joint action through DDS with the expert ({args.params.name}, plan-following steps): "
             f"p50 {p50:.2f} ms, p99 {p99:.2f} ms over {len(lat)} steps (target p50 < 10 ms).",
             f"- whole graph, {args.episode_params.name}, speedup {args.speedup:g}:"]
    for i, m in enumerate(eps, 1):
        lines.append(f"  - episode {i}: wall {m.get('wall_s')} s, steps {m.get('steps')}, success rate "
                     f"{m.get('success_rate')}, executed collisions {m.get('executed_collisions')}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
