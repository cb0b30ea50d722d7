"""Writes bench/pogema/published.json, the published lifelong figures the judge prints beside ours, from the
raw result files of a pogema-benchmark checkout (Cognitive-AI-Systems/pogema-benchmark, Apache-2.0).

    python bench/pogema/published.py PATH/TO/pogema-benchmark [--commit HASH]

For each set (01-random, 02-mazes, 03-warehouse) and method (RHCR, Follower, MATS-LP) it keeps every
episode's ``avg_throughput`` from ``raw_data_LMAPF/<set>/<method>.json``, in the order of the set's experiment
grid (bench/pogema/lifelong/<set>.yaml: maps, then seeds), ``null`` where the method has no run (MATS-LP ran
50 of the 128 warehouse seeds), and the mean per agent count over the episodes it has. The judge then compares
a run of the first K episodes with the published figures of the same K episodes, not only with the means over
all 128: the maps differ a lot (a map with an isolated pocket scores an agent trapped there on every step).
Plain Python and pyyaml: runs under either venv.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import yaml

HERE = Path(__file__).resolve().parent
SETS = ("01-random", "02-mazes", "03-warehouse")
METHODS = ("RHCR", "Follower", "MATS-LP")


def episode_order(experiment: Path) -> tuple[list[int], list[tuple[str, int]], int]:
    env = yaml.safe_load(experiment.read_text())["environment"]

    def values(key):
        v = env[key]
        return v["grid_search"] if isinstance(v, dict) else [v]

    return (values("num_agents"), [(m, s) for m in values("map_name") for s in values("seed")],
            env["max_episode_steps"])


def build(checkout: Path, commit: str) -> dict:
    sets = {}
    for name in SETS:
        counts, order, steps = episode_order(HERE / "lifelong" / f"{name}.yaml")
        index = {pair: i for i, pair in enumerate(order)}
        episodes, means = {}, {}
        for method in METHODS:
            rows = json.loads((checkout / "raw_data_LMAPF" / name / f"{method}.json").read_text())
            per = {str(n): [None] * len(order) for n in counts}
            for row in rows:
                grid = row["env_grid_search"]
                pair = (grid.get("map_name", order[0][0]), grid.get("seed", order[0][1]))
                per[str(grid["num_agents"])][index[pair]] = row["metrics"]["avg_throughput"]
            episodes[method] = per
            for n, figures in per.items():
                have = [f for f in figures if f is not None]
                means.setdefault(n, {})[method] = sum(have) / len(have)
        sets[name] = {"max_episode_steps": steps, "episodes": [list(p) for p in order], "mean": means,
                      "avg_throughput": episodes}
    return {"source": f"Cognitive-AI-Systems/pogema-benchmark {commit}, raw_data_LMAPF/<set>/<method>.json "
                      "(Apache-2.0; POGEMA, ICLR 2025)",
            "methods": list(METHODS), "sets": sets}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkout", type=Path, help="a pogema-benchmark checkout (holds raw_data_LMAPF/)")
    ap.add_argument("--commit", default="(commit not given)", help="its commit, for the source line")
    ap.add_argument("--out", type=Path, default=HERE / "published.json")
    args = ap.parse_args()
    data = build(args.checkout, args.commit)
    with open(args.out, "w") as f:   # one line per list: diffable, and a tenth of the indented size
        f.write("{\n" + f'  "source": {json.dumps(data["source"])},\n  "methods": {json.dumps(data["methods"])},\n'
                '  "sets": {\n')
        for k, (name, s) in enumerate(data["sets"].items()):
            f.write(f'    "{name}": {{\n      "max_episode_steps": {s["max_episode_steps"]},\n'
                    f'      "episodes": {json.dumps(s["episodes"])},\n      "mean": {json.dumps(s["mean"])},\n'
                    '      "avg_throughput": {\n')
            for j, (method, per) in enumerate(s["avg_throughput"].items()):
                f.write(f'        "{method}": {{\n')
                f.write(",\n".join(f'          "{n}": {json.dumps(v)}' for n, v in per.items()))
                f.write("\n        }" + ("," if j < len(METHODS) - 1 else "") + "\n")
            f.write("      }\n    }" + ("," if k < len(SETS) - 1 else "") + "\n")
        f.write("  }\n}\n")
    json.loads(args.out.read_text())
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
