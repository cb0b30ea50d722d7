#!/usr/bin/env python3
"""One cell of the paper suite with llm_nar, serially and on a local Dask cluster (``--workers``): wall time,
memory per process and whether the episodes are the same.

Both runs are ``llm-nar evaluate`` subprocesses on fresh results directories, the serial one first. While each
runs, every process of its tree (the command, and with ``--workers`` Dask's nannies and worker processes) is
sampled for its resident memory every 0.2 s; the peak per process is reported. The episodes are compared on
what the planner decides (soc, makespan, steps, success, each robot's path), not on timings.

    python bench/cluster.py --record              # 8x8-10pct-4a, 4 episodes, --workers 2, into bench/results/
    python bench/cluster.py --cell 8x8-0pct-2a --episodes 2
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

from record import ROOT, add_out_arguments, out_path  # bench/record.py: measuring apart from recording

DECIDED = ("cell", "seed", "soc", "makespan", "success_rate", "average_step", "steps", "executed_collisions",
           "positions")


def _peak_memory(proc: subprocess.Popen, stop: threading.Event, peaks: dict) -> None:
    """Peak RSS (MiB) per process of ``proc``'s tree, keyed by pid with its role."""
    root = psutil.Process(proc.pid)
    while not stop.is_set():
        try:
            tree = [root] + root.children(recursive=True)
        except psutil.NoSuchProcess:
            return
        for p in tree:
            try:
                rss = p.memory_info().rss / 2**20
                cmd = " ".join(p.cmdline())
            except psutil.Error:
                continue
            worker = "spawn_main" in cmd and "resource_tracker" not in cmd   # Dask's worker processes
            role = "parent" if p.pid == proc.pid else ("worker" if worker else "other")
            key = (p.pid, role)
            peaks[key] = max(peaks.get(key, 0.0), rss)
        stop.wait(0.2)


def run(args, out: Path, workers: int) -> dict:
    cmd = [sys.executable, "-m", "llm_nar_ros.cli", "evaluate", "--planner", "llm_nar", "--cells", args.cell,
           "--episodes", str(args.episodes), "--out", str(out), "--no-progress", "--no-plots"]
    if workers > 1:
        cmd += ["--workers", str(workers)]
    peaks: dict = {}
    stop = threading.Event()
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    sampler = threading.Thread(target=_peak_memory, args=(proc, stop, peaks), daemon=True)
    sampler.start()
    stdout, stderr = proc.communicate()
    wall = time.perf_counter() - t0
    stop.set()
    sampler.join()
    if proc.returncode != 0:
        sys.exit(f"error: {' '.join(cmd)} exited {proc.returncode}:\n{stderr[-2000:]}")
    rows = [json.loads(line) for line in (out / "llm_nar.jsonl").read_text().splitlines()]
    workers_mib = sorted(round(v) for (pid, role), v in peaks.items() if role == "worker")
    parent = max((v for (pid, role), v in peaks.items() if role == "parent"), default=0.0)
    return {"workers": workers, "wall_s": round(wall, 1), "episodes": len(rows), "parent_peak_mib": round(parent),
            "worker_peak_mib": workers_mib, "rows": rows, "command": " ".join(cmd[2:])}


def decided(rows: list[dict]) -> list:
    return sorted(tuple(json.dumps(r.get(f), sort_keys=True) for f in DECIDED) for r in rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cell", default="8x8-10pct-4a")
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    add_out_arguments(ap, "cluster.jsonl")
    args = ap.parse_args()
    path = out_path(args, "cluster.jsonl")
    print(f"seeds 0..{args.episodes - 1}: {args.cell}, llm_nar, serial then --workers {args.workers}", file=sys.stderr)
    with tempfile.TemporaryDirectory() as tmp:
        serial = run(args, Path(tmp) / "serial", 1)
        spread = run(args, Path(tmp) / "workers", args.workers)
    same = decided(serial["rows"]) == decided(spread["rows"])
    row = {"cell": args.cell, "planner": "llm_nar", "episodes": args.episodes, "workers": args.workers,
           "serial_wall_s": serial["wall_s"], "workers_wall_s": spread["wall_s"],
           "speedup": round(serial["wall_s"] / spread["wall_s"], 2), "same_episodes": same,
           "serial_peak_mib": serial["parent_peak_mib"], "parent_peak_mib": spread["parent_peak_mib"],
           "worker_peak_mib": spread["worker_peak_mib"], "cpus": psutil.cpu_count(),
           "machine": f"{platform.processor() or platform.machine()}, {psutil.cpu_count()} CPUs",
           "date": time.strftime("%Y-%m-%d %H:%M")}
    with open(path, "a") as f:
        f.write(json.dumps(row) + "\n")
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    head = ("cell", "episodes", "workers", "serial_wall_s", "workers_wall_s", "speedup", "same_episodes",
            "serial_peak_mib", "parent_peak_mib", "worker_peak_mib", "machine", "date")
    lines = ["# llm_nar on a local Dask cluster against serial", "",
             "`python bench/cluster.py --record`: `llm-nar evaluate --planner llm_nar` on one paper cell, serially "
             "and with `--workers`; peak resident memory per process (MiB); `same_episodes`: soc, makespan, steps, "
             "success and every path equal.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(str(r.get(h)) for h in head) + " |" for r in rows]
    path.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
