#!/usr/bin/env python3
"""A long lifelong run of the whole graph, with faults on a schedule (issue 27's soak).

scripts/bringup.sh --lifelong runs --robots robots (default 64) on POGEMA's warehouse map with the seeded
generator for --duration graph seconds (default 3,600: an hour of graph time; sim time at --speedup). The
script watches the graph's clock in the monitor's events.jsonl and, at fixed shares of the run:

- 10%: every node's memory (RSS of its process group) - again at 97%, near the end;
- 15%: task_manager killed (SIGKILL), back (scripts/restart_node.sh) 30 graph s later, from its journal;
- 30% / 40%: one robot taken offline and back by ``mapf/fleet`` (a real publisher, reliable);
- 50%: another robot's mocap dropped for 30 graph s (mocap's live dropout parameters, set as
  ``ros2 param set`` would set them);
- 65%: grid_state killed (SIGKILL), back 5 wall s later, from its journal.

At the end it checks what the issue asks: every task is finished, in flight, queued or refused with a reason
(task_manager's journal against every task event), none lost, none finished twice, zero executed collisions;
both robots went offline and came back. The figures go to --out (bench/results/lifelong-soak.jsonl with
--record).

    source scripts/env.sh && python bench/lifelong_soak.py --record [--duration 3600] [--speedup 4]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

from record import add_out_arguments, out_path  # bench/record.py: measuring apart from recording

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
from lifelong_graph import warehouse_map  # noqa: E402
from llm_nar_ros.domains import domain as project_domain  # noqa: E402
from llm_nar_ros.eval.lifelong_graph import heard_once  # noqa: E402

TASK_EVENTS = ("task_added", "task_assigned", "errand_done", "task_done", "task_refused", "task_cancelled",
               "task_reassigned")


def group_rss_mb(pgid: int) -> float | None:
    """Resident memory of every process of a process group (a node and what `ros2 run` started), MiB."""
    total, seen = 0, False
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            if int(stat[2]) != pgid:
                continue
            for line in (entry / "status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
                    seen = True
        except (OSError, IndexError, ValueError):
            continue
    return round(total / 1024, 1) if seen else None


def node_memory(log_dir: Path) -> dict[str, float]:
    newest: dict[str, int] = {}
    for line in (log_dir / "pids").read_text().splitlines():
        if line.strip():
            pid, name = line.split()
            newest[name] = int(pid)
    return {name: mb for name, pid in sorted(newest.items()) if (mb := group_rss_mb(pid)) is not None}


class Events:
    """The monitor's events.jsonl, read as it grows: the graph's clock is the newest stamp of this run."""

    def __init__(self, path: Path):
        self.path, self.offset, self.rows = path, 0, []
        self.start: float | None = None

    def poll(self) -> None:
        if not self.path.is_file():
            return
        with open(self.path) as f:
            f.seek(self.offset)
            chunk = f.read()
        end = chunk.rfind("\n") + 1
        self.offset += end
        for line in chunk[:end].splitlines():
            e = json.loads(line)
            self.rows.append(e)
            if e["event"] == "episode_start" and e.get("source") == "grid_state" and self.start is None:
                self.start = float(e["stamp"])

    def graph_seconds(self) -> float:
        if self.start is None:
            return 0.0
        stamps = [float(e["stamp"]) for e in self.rows[-50:] if e.get("source") in ("grid_state", "task_manager")]
        return max(stamps, default=self.start) - self.start


class Operator:
    """The operator's hands on the graph: mapf/fleet commands and mocap parameters, over real DDS."""

    def __init__(self, domain: int, fleet_id: str):
        import rclpy
        from rclpy.node import Node
        from rclpy.parameter_client import AsyncParameterClient
        from std_msgs.msg import String

        from llm_nar_ros.qos import RELIABLE_QOS

        self.rclpy, self.String, self.fleet_id = rclpy, String, fleet_id
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node("soak_operator", context=self.context)
        self.pub = self.node.create_publisher(String, "mapf/fleet", RELIABLE_QOS)
        self.mocap = AsyncParameterClient(self.node, "mocap")

    def _spin_until(self, done, timeout: float = 20.0) -> bool:
        from rclpy.executors import SingleThreadedExecutor

        ex = SingleThreadedExecutor(context=self.context)
        ex.add_node(self.node)
        t0 = time.monotonic()
        while not done() and time.monotonic() - t0 < timeout:
            ex.spin_once(timeout_sec=0.1)
        ex.remove_node(self.node)
        return done()

    def fleet(self, robot: str, command: str) -> None:
        self._spin_until(lambda: self.pub.get_subscription_count() > 0)
        self.pub.publish(self.String(data=json.dumps({"robot": robot, "command": command, "fleet": self.fleet_id})))
        self.pub.wait_for_all_acked(self.rclpy.duration.Duration(seconds=5))

    def mocap_dropout(self, robots: list[str], prob: float) -> None:
        from rclpy.parameter import Parameter

        self._spin_until(lambda: self.mocap.services_are_ready(), 20.0)
        future = self.mocap.set_parameters([Parameter("dropout_robots", value=robots or [""]),
                                            Parameter("dropout_prob", value=float(prob))])
        self._spin_until(future.done, 20.0)
        results = future.result().results if future.done() else []
        if not results or not all(r.successful for r in results):
            raise RuntimeError(f"mocap refused the dropout parameters: {results}")

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)


def check_tasks(journal: dict, rows: list[dict]) -> dict:
    """Every task of the events, against task_manager's final journal."""
    events = [e for e in heard_once(rows) if e["event"] in TASK_EVENTS and "task" in e]
    added = {e["task"]["id"] for e in events if e["event"] == "task_added"}
    done = Counter(e["task"]["id"] for e in events if e["event"] == "task_done")
    refused_ok = all(e.get("detail") for e in events if e["event"] == "task_refused")
    status = {str(t["id"]): t["status"] for t in journal["tasks"]}
    lost = sorted(added - set(status))
    by_status = Counter(status.values())
    journal_done = {i for i, s in status.items() if s == "done"}
    return {"tasks_added": len(added), "by_status": dict(sorted(by_status.items())),
            "tasks_done_events": sum(done.values()), "finished_twice": sorted(i for i, k in done.items() if k > 1),
            "lost": lost, "done_without_event": sorted(journal_done - set(done)),
            "event_done_not_in_journal": sorted(set(done) - journal_done), "refusals_have_reasons": refused_ok}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=64)
    ap.add_argument("--planner", default="pibt")
    ap.add_argument("--duration", type=float, default=3600.0, help="graph seconds (default 3600)")
    ap.add_argument("--speedup", type=float, default=2.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--domain", type=int, default=None)
    add_out_arguments(ap, "lifelong-soak.jsonl")
    args = ap.parse_args(argv)
    domain = project_domain("bench-graph", 1) if args.domain is None else args.domain
    out = out_path(args, "lifelong-soak.jsonl")
    work = ROOT / "out" / "lifelong-soak" / time.strftime("%Y%m%d-%H%M%S")
    work.mkdir(parents=True, exist_ok=True)
    print(f"seed {args.seed}, {args.robots} robots, planner {args.planner}, {args.duration:g} graph s at "
          f"x{args.speedup:g}, domain {domain}, work {work}", file=sys.stderr, flush=True)
    mp = warehouse_map(work)
    subprocess.run(["llm-nar", "make-params", "--map", str(mp), "--agents", str(args.robots), "--lifelong",
                    "--seed", str(args.seed), "--out", str(work)], check=True, capture_output=True)
    params = work / f"{mp.stem}_agents-{args.robots}_lifelong.yaml"
    log_dir = work / "bringup"
    fleet_id = f"soak-{os.getpid()}"
    cmd = [str(ROOT / "scripts/bringup.sh"), str(params), "--lifelong", "--planner", args.planner,
           "--duration", str(args.duration), "--seed", str(args.seed), "--domain", str(domain), "--timeout", "900",
           "--log-dir", str(log_dir), "--no-view", "--fleet-id", fleet_id, "--record", str(work / "bag")]
    if args.speedup != 1:
        cmd += ["--speedup", str(args.speedup)]
    print("+ " + " ".join(cmd), file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    bringup = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=open(work / "bringup.err", "w"), text=True)
    events = Events(log_dir / "events.jsonl")
    operator = Operator(domain, fleet_id)
    off_robot, dark_robot = "limo5", "limo9"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    memory: dict[str, dict] = {}
    done_marks: list[str] = []
    actions = [
        (0.10, "memory_start", lambda: memory.__setitem__("start", node_memory(log_dir))),
        (0.15, "kill_task_manager", lambda: os.killpg(pid_of(log_dir, "task_manager"), signal.SIGKILL)),
        (0.15 + 30 / args.duration, "restart_task_manager",
         lambda: subprocess.run([str(ROOT / "scripts/restart_node.sh"), str(log_dir), "task_manager"], env=env,
                                check=True, capture_output=True)),
        (0.30, "robot_offline", lambda: operator.fleet(off_robot, "offline")),
        (0.40, "robot_online", lambda: operator.fleet(off_robot, "online")),
        (0.50, "mocap_dropped", lambda: operator.mocap_dropout([dark_robot], 1.0)),
        (0.50 + 30 / args.duration, "mocap_back", lambda: operator.mocap_dropout([], 0.02)),
        (0.65, "kill_grid_state", lambda: (os.killpg(pid_of(log_dir, "grid_state"), signal.SIGKILL), time.sleep(5),
                                           subprocess.run([str(ROOT / "scripts/restart_node.sh"), str(log_dir),
                                                           "grid_state"], env=env, check=True,
                                                          capture_output=True))),
        (0.97, "memory_end", lambda: memory.__setitem__("end", node_memory(log_dir))),
    ]
    timeline = []
    last_print = 0.0
    while bringup.poll() is None:
        events.poll()
        g = events.graph_seconds()
        for share, name, act in actions:
            if name not in done_marks and events.start is not None and g >= share * args.duration:
                done_marks.append(name)
                act()
                timeline.append({"action": name, "graph_s": round(g, 1), "wall_s": round(time.perf_counter() - t0, 1)})
                print(f"[{g:7.1f} graph s] {name}", file=sys.stderr, flush=True)
        if time.monotonic() - last_print > 60:
            last_print = time.monotonic()
            print(f"[{g:7.1f} graph s, {time.perf_counter() - t0:6.0f} wall s] "
                  f"{sum(e['event'] == 'task_done' for e in events.rows)} tasks done", file=sys.stderr, flush=True)
        time.sleep(1.0)
    wall = time.perf_counter() - t0
    events.poll()
    operator.close()
    stdout = bringup.stdout.read()
    final = next((json.loads(line) for line in reversed(stdout.splitlines()) if line.startswith("{")), {})
    journal = json.loads((log_dir / "task_journal.json").read_text())
    tasks = check_tasks(journal, events.rows)
    offline = [(e["robot"], e.get("cause"), round(float(e["stamp"]) - events.start, 1))
               for e in events.rows if e["event"] == "robot_offline"]
    online = [(e["robot"], round(float(e["stamp"]) - events.start, 1)) for e in events.rows
              if e["event"] == "robot_online"]
    restarts = [e.get("detail", "") for e in events.rows if e["event"] == "info" and "restarted" in e.get("detail", "")]
    bag_root = work / "bag"
    bags = sorted(str(p.relative_to(work)) for p in bag_root.rglob("metadata.yaml")) if bag_root.exists() else []
    row = {"robots": args.robots, "planner": args.planner, "seed": args.seed, "duration_s": args.duration,
           "speedup": args.speedup, "wall_s": round(wall, 1), "exit": bringup.returncode,
           "graph_seconds": final.get("graph_seconds"), "steps": final.get("steps"), "ok": final.get("ok"),
           "reason": final.get("reason"), "executed_collisions": final.get("executed_collisions"),
           "tasks_done": final.get("tasks_done"), "tasks": tasks, "memory_mb": memory,
           "timeline": timeline, "robot_offline": offline, "robot_online": online, "restarts": restarts,
           "bag_parts": bags, "work": str(work.relative_to(ROOT))}
    verdict = {
        "none_lost": not tasks["lost"], "none_twice": not tasks["finished_twice"],
        "journal_matches_events": not tasks["done_without_event"] and not tasks["event_done_not_in_journal"],
        "zero_collisions": final.get("executed_collisions") == 0,
        "offline_and_back": {off_robot, dark_robot} <= {r for r, *_ in offline} and
                            {off_robot, dark_robot} <= {r for r, _ in online},
        "clean_end": bringup.returncode == 0 and final.get("ok") is True}
    row["verdict"] = verdict
    out.write_text(json.dumps(row) + "\n")   # one row: docs/RESULTS.md is rendered from JSON lines
    print(json.dumps(row))
    for k, v in verdict.items():
        print(f"{k:24s} {'yes' if v else 'NO'}")
    return 0 if all(verdict.values()) else 1


def pid_of(log_dir: Path, name: str) -> int:
    pid = None
    for line in (log_dir / "pids").read_text().splitlines():
        if line.strip() and line.split()[1] == name:
            pid = int(line.split()[0])
    if pid is None:
        raise RuntimeError(f"{name} is not in {log_dir}/pids")
    return pid


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    raise SystemExit(main())
