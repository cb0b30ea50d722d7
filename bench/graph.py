#!/usr/bin/env python3
"""Step overhead of the node graph with the expert planner, and wall time per episode.

1. Hop latency: this script plays grid_state's part for the `expert` node (started with ros2 run): it
   publishes mapf/state of an episode step by step (the states of the CBS plan itself) and times each
   state -> mapf/joint_action round trip; p50 / p99 over --steps steps (several episodes).
2. Episode wall time: scripts/bringup.sh runs the whole graph (sim, mocap, grid_state, dispatcher, expert)
   on --params at --speedup, --episodes times, and reports the wall time and the metrics of each.

    source scripts/env.sh && python bench/graph.py --steps 300 --speedup 4

3. The graph at fleet size (``--robots N``, N = 32, 64, 128, ...): ``llm-nar make-params`` places N robots on
   a MovingAI map (random-32-32-10; seeded random starts and goals, fleet frames: ``pose_topics: fleet``) and
   scripts/bringup.sh runs one whole episode (planner ``--planner``, default lacam: planned once, followed)
   at ``--speedup`` (default 1). Measured: the step overhead, from each state's stamp until the joint action
   arrived at the dispatcher and until every robot that the step moves had a non-zero drive command (the
   dispatcher's ``log_step_timing`` lines; graph clock), p50/p95 over the episode's steps; CPU per node
   (utime + stime of each node's process over its lifetime, from /proc, sampled every second); dropped
   messages: pose frames of the simulator and of mocap that a probe subscribed beside the graph never saw
   (gaps in the stamps at the simulator's rate), and every node's own count of dropped messages (bad,
   oversized, another fleet's; from its heartbeats). Rows go to ``--fleet-out`` (default
   bench/results/graph-fleet.jsonl); a second run skips sizes already there (--force re-measures).

    python bench/graph.py --robots 32,64,128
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

from llm_nar_ros.domains import domain as project_domain
from llm_nar_ros.eval.jsonl import read_json_lines
from record import add_out_arguments, out_path  # bench/record.py: measuring apart from recording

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


FLEET_MAP = ROOT / "llm_nar_ros" / "eval" / "maps" / "random-32-32-10.map"
NODE_RE = (r"step timing: step (\d+), (\d+) robots to move, joint action ([\d.]+) ms and every robot "
           r"commanded ([\d.]+) ms")


def _cpu_seconds(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


class FleetProbe:
    """Beside the graph: counts pose frames per stamp and reads every node's dropped count from heartbeats."""

    def __init__(self, domain: int):
        import threading

        import rclpy
        from geometry_msgs.msg import PoseArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from std_msgs.msg import String

        from llm_nar_ros.nodes.common import SENSOR_QOS

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node("bench_graph_probe", context=self.context)
        self.stamps: dict[str, set] = {"sim": set(), "mocap": set()}
        self.dropped: dict[str, int] = {}
        for prefix in self.stamps:
            self.node.create_subscription(
                PoseArray, f"{prefix}/poses",
                lambda m, k=prefix: self.stamps[k].add(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec),
                SENSOR_QOS)
        self.node.create_subscription(String, "mapf/heartbeat", self._on_beat, 100)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.running = True
        self.thread.start()

    def _on_beat(self, msg) -> None:
        beat = json.loads(msg.data)
        self.dropped[beat["node"]] = max(self.dropped.get(beat["node"], 0), int(beat.get("dropped", 0)))

    def _spin(self) -> None:
        while self.running:
            self.executor.spin_once(timeout_sec=0.1)

    def close(self, tick_ns: int) -> dict:
        import rclpy

        self.running = False
        self.thread.join(timeout=5)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
        sim = sorted(self.stamps["sim"])
        expected = (sim[-1] - sim[0]) // tick_ns + 1 if sim else 0
        return {"sim_frames_expected": expected, "sim_frames_seen": len(sim),
                "mocap_frames_seen": len(self.stamps["mocap"] & self.stamps["sim"]),
                "node_dropped": dict(sorted(self.dropped.items()))}


def fleet_episode(robots: int, planner: str, speedup: float, domain: int, seed: int, timeout: float,
                  view: bool) -> dict:
    """One whole episode of the graph with ``robots`` robots; the figures of item 3 of the docstring."""
    import re
    import threading

    import numpy as np

    from llm_nar_ros.core.instance import random_instance
    from llm_nar_ros.core.movingai import read_map
    from llm_nar_ros.core.params_file import params_document, write_params

    inst = random_instance(read_map(FLEET_MAP), robots, np.random.default_rng(seed),
                           source=f"{FLEET_MAP.stem}-{robots}a-seed{seed}")
    doc = params_document(inst, [f"limo{i + 1}" for i in range(robots)], 0.5)
    doc["/**/dispatcher"]["ros__parameters"]["log_step_timing"] = True
    doc["/**/grid_state"]["ros__parameters"]["start_timeout_s"] = 60.0  # the fleet's first settle on a busy host
    log_dir = ROOT / "out" / "graph-fleet" / f"robots-{robots}-{planner}-x{speedup:g}-{time.strftime('%H%M%S')}"
    params = write_params(log_dir / "params.yaml", doc, f"bench/graph.py --robots {robots}, seed {seed}")
    sim_rate = float(doc["/**/kinematic_sim"]["ros__parameters"]["rate_hz"])
    probe = FleetProbe(domain)
    cpu: dict[str, float] = {}
    done = threading.Event()

    def sample() -> None:
        while not done.wait(1.0):
            pids = log_dir / "bringup" / "pids"
            if not pids.is_file():
                continue
            for line in pids.read_text().split("\n"):
                if line.strip():
                    pid, name = line.split()
                    seconds = _cpu_seconds(int(pid))
                    if seconds is not None:
                        cpu[name] = seconds

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    cmd = [str(ROOT / "scripts/bringup.sh"), str(params), "--planner", planner, "--domain", str(domain),
           "--timeout", str(int(timeout)), "--log-dir", str(log_dir / "bringup")]
    if speedup != 1:
        cmd += ["--speedup", str(speedup)]
    if not view:
        cmd.append("--no-view")
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout + 300)
    wall = time.perf_counter() - t0
    done.set()
    sampler.join()
    drops = probe.close(int(round(1e9 * speedup / sim_rate)))
    last = res.stdout.strip().splitlines()[-1] if res.stdout.strip() else "{}"
    metrics = json.loads(last) if last.startswith("{") else {}
    dispatcher_log = log_dir / "bringup" / "dispatcher.log"
    text = dispatcher_log.read_text() if dispatcher_log.is_file() else ""
    timings = [(int(m[0]), int(m[1]), float(m[2]), float(m[3])) for m in re.findall(NODE_RE, text)]
    # Step 0's joint action includes the search (the plan of the whole episode): reported apart.
    later = sorted(t[3] for t in timings if t[0] > 0)

    def pct(q: float) -> float | None:
        return round(later[min(len(later) - 1, int(q * len(later)))], 1) if later else None

    return {"robots": robots, "planner": planner, "speedup": speedup, "seed": seed, "exit": res.returncode,
            "wall_s": round(wall, 1), "finished": metrics.get("finished"), "reason": metrics.get("reason"),
            "success_rate": metrics.get("success_rate"), "csr": metrics.get("csr"), "steps": metrics.get("steps"),
            "executed_collisions": metrics.get("executed_collisions"), "events": metrics.get("events", {}),
            "steps_timed": len(later), "overhead_p50_ms": pct(0.5), "overhead_p95_ms": pct(0.95),
            "action_p50_ms": (round(statistics.median(t[2] for t in timings if t[0] > 0), 1)
                              if later else None),
            "first_step_ms": next((t[3] for t in timings if t[0] == 0), None),
            "cpu_s": {k: round(v, 1) for k, v in sorted(cpu.items())},
            "cpu_share": {k: round(v / wall, 3) for k, v in sorted(cpu.items())}, **drops,
            "log_dir": str(log_dir.relative_to(ROOT))}


def fleet_table(rows: list[dict]) -> str:
    out = ["# The node graph at fleet size", "",
           "`python bench/graph.py --robots " + ",".join(str(r["robots"]) for r in rows) + "` on this 2-core machine "
           "(random-32-32-10, one episode per size; `pose_topics: fleet`). Step overhead: from the state's stamp "
           "until every robot the step moves had a drive command (dispatcher's clock), steps 1.. (step 0 includes "
           "the search). CPU: share of one core over the episode's wall time. Sim frames missed: about (the span "
           "of the stamps at the simulator's rate, less the frames a probe beside the graph saw); mocap frames missed: "
           "simulator frames the probe saw that mocap never relayed.", "",
           "| robots | planner | speedup | exit | steps | success | overhead p50 / p95 ms | action p50 ms | wall s "
           "| CPU per node | sim frames missed (probe) | mocap frames missed | dropped by nodes | stale events |",
           "|---:|---|---:|---:|---:|---:|---|---:|---:|---|---:|---:|---:|---:|"]
    for r in rows:
        cpus = ", ".join(f"{k} {v:.2f}" for k, v in r["cpu_share"].items())
        missed_sim = max(0, r["sim_frames_expected"] - r["sim_frames_seen"])  # about: stamps follow the wall clock
        missed_mocap = r["sim_frames_seen"] - r["mocap_frames_seen"]
        out.append(f"| {r['robots']} | {r['planner']} | {r['speedup']:g} | {r['exit']} | {r['steps']} | "
                   f"{r['success_rate']} | {r['overhead_p50_ms']} / {r['overhead_p95_ms']} | {r['action_p50_ms']} | "
                   f"{r['wall_s']} | {cpus} | {missed_sim} of {r['sim_frames_expected']} | {missed_mocap} | "
                   f"{sum(r['node_dropped'].values())} | {r['events'].get('stale', 0)} |")
    return "\n".join(out) + "\n"


def fleet_main(args) -> int:
    rows = read_json_lines(args.fleet_out)[0] if args.fleet_out.is_file() else []
    for n in [int(v) for v in args.robots.split(",")]:
        if not args.force and any(r["robots"] == n and r["planner"] == args.planner and r["speedup"] == args.speedup
                                  for r in rows):
            print(f"{n} robots: already in {args.fleet_out} (--force re-measures)")
            continue
        print(f"{n} robots: one episode, planner {args.planner}, speedup {args.speedup:g}, seed {args.seed}",
              flush=True)
        row = fleet_episode(n, args.planner, args.speedup, args.domain, args.seed, args.timeout, not args.no_view)
        print(json.dumps(row), flush=True)
        rows = [r for r in rows if not (r["robots"] == n and r["planner"] == args.planner
                                        and r["speedup"] == args.speedup)] + [row]
        args.fleet_out.parent.mkdir(parents=True, exist_ok=True)
        args.fleet_out.write_text("".join(json.dumps(r) + "\n" for r in rows))
    table = fleet_table(sorted(rows, key=lambda r: (r["robots"], r["planner"], r["speedup"])))
    args.fleet_out.with_suffix(".md").write_text(table)
    print(table)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", type=Path, default=ROOT / "params" / "random-20-20-10_agents-10.yaml",
                    help="params file for the hop latency (default: the paper's 20x20 10%% map, 10 robots)")
    ap.add_argument("--episode-params", type=Path, default=ROOT / "params" / "room-5x4_agents-4.yaml")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--speedup", type=float, default=4.0)
    ap.add_argument("--domain", type=int, default=project_domain("bench-graph"),
                    help="ROS domain of the hop latency, the next one for the episodes (default: the bench-graph "
                    "block of llm_nar_ros/domains.py)")
    add_out_arguments(ap, "graph.md (graph-fleet.jsonl with --robots)")
    ap.add_argument("--robots", default="", help="fleet sizes, comma-separated (e.g. 32,64,128): item 3 only")
    ap.add_argument("--planner", default="lacam", help="--robots: the bring-up's planner (default lacam)")
    ap.add_argument("--seed", type=int, default=0, help="--robots: seed of the random starts and goals")
    ap.add_argument("--timeout", type=float, default=1800.0, help="--robots: bring-up timeout, s")
    ap.add_argument("--no-view", action="store_true", help="--robots: leave fleet_view out")
    ap.add_argument("--force", action="store_true", help="--robots: re-measure sizes already measured")
    args = ap.parse_args(argv)
    args.out = out_path(args, "graph-fleet.jsonl" if args.robots else "graph.md", script="graph")
    args.fleet_out = args.out
    if args.robots:
        if args.speedup == 4.0 and "--speedup" not in (argv or sys.argv):
            args.speedup = 1.0  # the fleet runs at real time unless told otherwise
        print(f"seed: {args.seed}")
        return fleet_main(args)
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
