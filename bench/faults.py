#!/usr/bin/env python3
"""Faults on the real graph: bring-ups of the room with faults injected, and the table of what happened.

A bring-up per fault, or per group of faults after which the episode goes on (llm_nar_ros/eval/faults.py).

    source scripts/env.sh && python bench/faults.py                 # every fault (about 20-40 s each)
    python bench/faults.py --faults kill_dispatcher,mocap_latency_1s --force
    python bench/faults.py --record --records test/data/faults/records   # the record, and the recorded runs

Rows go to <out>/faults.jsonl (one per fault; faults already there are skipped unless --force, so an
interrupted run resumes), the table to <out>/faults.md and stdout; `llm-nar report` puts it in docs/RESULTS.md.
Each fault's RunRecord (what its verdict judges) goes to <records>/<fault>.json; test/faults/test_verdicts.py
applies every verdict to the recorded runs of test/data/faults/records/.
"""

from __future__ import annotations

import argparse
import json
import sys
import shutil
from pathlib import Path

from tqdm import tqdm

from llm_nar_ros.domains import domain as project_domain
from llm_nar_ros.eval.faults import SCENARIOS, SPEEDUP, bring_ups, row, run_faults
from llm_nar_ros.eval.jsonl import read_json_lines
from record import add_out_arguments, out_path  # bench/record.py: measuring apart from recording

ROOT = Path(__file__).resolve().parents[1]


def table(rows: list[dict]) -> str:
    head = ["fault", "what", "exit", "reason", "time to stop (graph s)", "collisions", "max outside map (m)",
            "events", "data kept", "passed"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        ev = ", ".join(f"{k} {v}" for k, v in sorted(r["events"].items())
                       if k not in ("episode_start", "episode_finish", "step"))
        stop = "n/a" if r["time_to_stop_s"] is None else f"{r['time_to_stop_s']:.2f}"
        failed = [k for k, ok in r["checks"].items() if not ok]
        what = SCENARIOS[r["fault"]].what if r["fault"] in SCENARIOS else ""
        lines.append("| " + " | ".join([r["fault"], what, str(r["exit_code"]), str(r.get("reason")), stop,
                                        str(r["collisions"]), f"{r['max_outside_m']:.3f}", ev or "-",
                                        "yes" if r["data_kept"] else "no",
                                        "yes" if r["passed"] else "no: " + ", ".join(failed)]) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--faults", default="", help="comma-separated fault names (default: all)")
    add_out_arguments(ap, "faults.jsonl (and faults.md beside it)")
    ap.add_argument("--domain", type=int, help="first ROS domain, one per bring-up after it (default: the "
                    "bench-faults block of llm_nar_ros/domains.py)")
    ap.add_argument("--force", action="store_true", help="re-run faults already in faults.jsonl")
    ap.add_argument("--records", type=Path, default=None, help="also write each fault's run record here as "
                    "<fault>.json (test/data/faults/records: the recorded runs the verdicts' unit test reads)")
    ap.add_argument("--logs", type=Path, default=ROOT / "out" / "faults",
                    help="where each fault's bring-up logs go (<logs>/<fault>/logs; default out/faults)")
    args = ap.parse_args(argv)
    names = [n for n in args.faults.split(",") if n] or list(SCENARIOS)
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown:
        ap.error(f"unknown faults {unknown} (known: {', '.join(SCENARIOS)})")
    path = out_path(args, "faults.jsonl", script="faults")
    args.out = path.parent
    rows = {}
    if path.exists():
        for line in read_json_lines(path)[0]:
            rows[line["fault"]] = line
    todo = [n for n in names if args.force or n not in rows]
    print(f"faults: {len(todo)} to run, {len(names) - len(todo)} already in {path} (speedup {SPEEDUP}; "
          "no randomness: the injections are deterministic, the machine's timing is not)", file=sys.stderr)
    # The faults of a group in eval/faults.GROUPS share a bring-up (as in test/faults), every other runs alone.
    groups = bring_ups(todo)
    with tqdm(total=len(todo), desc="faults", unit="fault") as bar:
        for k, group in enumerate(groups):
            work = args.logs / (group[0] if len(group) == 1 else f"{group[0]}+{len(group) - 1}")
            if work.exists():
                shutil.rmtree(work)
            dom = project_domain("bench-faults", k) if args.domain is None else args.domain + k
            for name, record in run_faults(group, work, dom).items():
                rows[name] = row(record)
                if args.records is not None:
                    args.records.mkdir(parents=True, exist_ok=True)
                    (args.records / f"{name}.json").write_text(json.dumps(record.to_json(), indent=1) + "\n")
            bar.update(len(group))
            ordered = [rows[n] for n in SCENARIOS if n in rows]
            path.write_text("".join(json.dumps(r) + "\n" for r in ordered))
    ordered = [rows[n] for n in SCENARIOS if n in rows]
    text = table(ordered)
    (args.out / "faults.md").write_text("# Faults on the real graph\n\n`python bench/faults.py` (room, 4 robots, "
                                        f"expert planner, speedup {SPEEDUP}).\n\n" + text + "\n")
    print(text)
    return 0 if all(r["passed"] for r in ordered) else 1


if __name__ == "__main__":
    raise SystemExit(main())
