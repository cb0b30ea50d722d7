"""The report's "Lifelong" section: POGEMA's lifelong benchmark judged by POGEMA (bench/pogema/judge.py --record:
``pogema/<set>-<planner>/episodes.jsonl``), ours beside the published RHCR / Follower / MATS-LP on the same
episodes (bench/pogema/published.json, per episode), throughput against fleet size as a figure, and the LoRR
examples run with ``llm-nar lifelong`` (bench/lifelong_lorr.py: ``lifelong-lorr.jsonl``); the node graph in
lifelong mode against it (bench/lifelong_graph.py: ``lifelong-graph.jsonl``) and the soak
(bench/lifelong_soak.py: ``lifelong-soak.jsonl``)."""

from __future__ import annotations

import json
import statistics
from pathlib import Path
from typing import Optional

from .results import Results
from ..formats import table

SETS = ("01-random", "02-mazes", "03-warehouse")
MIN_EPISODES = 3
SET_LABEL = {"01-random": "random", "02-mazes": "mazes", "03-warehouse": "warehouse"}


def pogema_runs(res: Results) -> dict[str, dict[str, dict[int, list[dict]]]]:
    """{set: {planner: {agents: episodes}}} from the recorded judge runs."""
    out: dict = {}
    for rel, rows in res.other_rows.items():
        parts = rel.split("/")
        if len(parts) != 3 or parts[0] != "pogema" or parts[2] != "episodes.jsonl":
            continue
        for r in rows:
            if "avg_throughput" in r and r.get("set") in SETS:
                out.setdefault(r["set"], {}).setdefault(r["planner"], {}).setdefault(int(r["num_agents"]), []).append(r)
    return out


def load_published(res: Results) -> Optional[dict]:
    path = Path(res.root).parent / "pogema" / "published.json"
    return json.loads(path.read_text()) if path.exists() else None


def published_same(published: dict, set_name: str, n: int, episodes: list[dict]) -> dict[str, float]:
    """Each method's mean over the (map, seed) episodes we ran (those it has a figure for)."""
    cell = published["sets"].get(set_name)
    if cell is None:
        return {}
    index = {tuple(p): i for i, p in enumerate(cell["episodes"])}
    out = {}
    for m in published["methods"]:
        figures = cell["avg_throughput"][m].get(str(n), [])
        have = [figures[index[(e["map_name"], e["seed"])]] for e in episodes
                if (e["map_name"], e["seed"]) in index and index[(e["map_name"], e["seed"])] < len(figures)]
        have = [f for f in have if f is not None]
        if have:
            out[m] = statistics.fmean(have)
    return out


def _best_against_published(published: dict, set_name: str, n: int, ours: dict, means: dict) -> str:
    """Each planner against the best published figure on ITS OWN episodes (planners ran different numbers of
    episodes); the one furthest ahead, among those run on at least ``MIN_EPISODES`` (one lucky map does not
    make a verdict: map 001 of the random set has a robot in a 2-cell pocket that scores every step)."""
    best = None
    for p, rows in ours.items():
        same = published_same(published, set_name, n, rows)
        if not same or len(rows) < min(MIN_EPISODES, max(len(r) for r in ours.values())):
            continue
        method, figure = max(same.items(), key=lambda kv: kv[1])
        delta = means[p] - figure
        if best is None or delta > best[0]:
            best = (delta, p, len(rows), method, figure)
    if best is None:
        return "-"
    delta, p, k, method, figure = best
    return f"{p}: {delta:+.3f} ({method} {figure:.3f}, {k} episodes)"


def _p95(rows: list[dict]) -> float:
    return max(r["plan_time_p95_s"] for r in rows)


def section_lifelong(res: Results) -> list[str]:
    lines = ["## Lifelong", ""]
    runs, published = pogema_runs(res), load_published(res)
    if not runs or published is None:
        lines += ["No POGEMA results (`.venv-pogema/bin/python bench/pogema/judge.py ... --record` writes "
                  "`pogema/<set>-<planner>/episodes.jsonl`).", ""]
    else:
        lines += ["POGEMA 1.4.0's own lifelong environment (`on_target: restart`, soft collisions), scored by its "
                  "own `avg_throughput` (goals reached per step), each step's actions from `llm-nar policy-server`: "
                  "`make pogema && .venv-pogema/bin/python bench/pogema/judge.py bench/pogema/lifelong/<set>.yaml "
                  "bench/pogema/lifelong/<set>-maps.yaml --planner P --first K --record`. The published figures are "
                  "pogema-benchmark's raw per-episode results (bench/pogema/published.json), averaged over the same "
                  "(map, seed) episodes as ours; \"all\" is their mean over the 128 they ran. Episodes run in file "
                  "order: maps 000, 001, ... (random, mazes; env seed 0) and seeds 0, 1, ... (warehouse). Plan p95: "
                  "the worst episode's 95th percentile of per-step planning time (this busy 2-core machine).", ""]
        for set_name in SETS:
            by_planner = runs.get(set_name)
            if not by_planner:
                continue
            planners = sorted(by_planner)
            counts = sorted({n for p in planners for n in by_planner[p]})
            methods = published["methods"]
            head = ["agents"] + [f"{p} (episodes; plan p95 s)" for p in planners] + \
                [f"{m}, same" for m in methods] + ["best published, all", "our best against the best published on "
                                                   "its episodes", "collisions"]
            body = []
            for n in counts:
                ours = {p: by_planner[p][n] for p in planners if n in by_planner[p]}
                means = {p: statistics.fmean(r["avg_throughput"] for r in rows) for p, rows in ours.items()}
                widest = max(ours.values(), key=len)
                same = published_same(published, set_name, n, widest)
                allm = published["sets"][set_name]["mean"].get(str(n), {})
                body.append([str(n)] + [f"{means[p]:.3f} ({len(ours[p])}; {_p95(ours[p]):.3f})" if p in ours else "-"
                                        for p in planners]
                            + [f"{same[m]:.3f}" if m in same else "-" for m in methods]
                            + ["{1:.3f} ({0})".format(*max(allm.items(), key=lambda kv: kv[1])) if allm else "-",
                               _best_against_published(published, set_name, n, ours, means),
                               str(sum(r["executed_collisions"] for rows in ours.values() for r in rows))])
            lines += [f"**{SET_LABEL[set_name]}** (`avg_throughput`, mean over the episodes run):", ""]
            lines += table(head, body) + [""]
            if "nar" in by_planner:   # learned against learned: the GNN-NAR (shielded) against Follower
                vs = []
                for n in sorted(by_planner["nar"]):
                    rows = by_planner["nar"][n]
                    f = published_same(published, set_name, n, rows).get("Follower")
                    if f is not None:
                        vs.append(f"{n}: {statistics.fmean(r['avg_throughput'] for r in rows) - f:+.3f}")
                lines += [f"GNN-NAR (`nar`, shielded) minus Follower on the same episodes, by agents: {', '.join(vs)}.",
                          ""]
        lines += ["![lifelong throughput](figures/lifelong-throughput.png)", ""]
    lorr = res.other_rows.get("lifelong-lorr.jsonl")
    if lorr:
        lines += ["The LoRR example problems (data/lorr, as published) with `llm-nar lifelong --problem ...` "
                  "(`python bench/lifelong_lorr.py --record`): tasks revealed `numTasksReveal` x `teamSize` at a "
                  "time, each to the nearest idle robot by true distance; holonomic moves, not LoRR's turn-aware "
                  "model, so not comparable move for move with LoRR's figures; the warehouse row is its first "
                  "1,000 robots (LoRR's budget: 1 s a step).", ""]
        cols = ["problem", "robots", "planner", "steps", "tasks_finished", "errands_finished", "throughput_per_step",
                "plan_time_p50_s", "plan_time_p95_s", "plan_time_max_s", "idle_share", "task_latency_p50_steps",
                "executed_collisions"]
        lines += table(cols, [[str(r.get(c)) for c in cols] for r in lorr]) + [""]
    lines += section_lifelong_graph(res)
    return lines


def section_lifelong_graph(res: Results) -> list[str]:
    """The node graph in lifelong mode: against ``llm-nar lifelong`` on the same tasks (lifelong-graph.jsonl) and
    the hour-long soak (lifelong-soak.jsonl)."""
    lines: list[str] = []
    graph = res.other_rows.get("lifelong-graph.jsonl")
    if graph:
        lines += ["### The lifelong graph against `llm-nar lifelong`", "",
                  "The whole node graph (`scripts/bringup.sh --lifelong`: simulator, mocap, grid_state, dispatcher, "
                  "task_manager, lifelong_planner, monitor; sim time at the speedup shown) for the graph seconds "
                  "shown, "
                  "then `llm-nar lifelong` with the same planner on the same tasks (the same LoRR file; the same map, "
                  "seed and per-robot goal generators) for as many steps as the graph made (`python "
                  "bench/lifelong_graph.py --record`). Target: the graph keeps at least 90% of the offline "
                  "throughput.", ""]
        cols = ["case", "robots", "planner", "graph_seconds", "speedup", "wall_s", "steps", "graph_tasks_done",
                "offline_tasks_finished", "ratio", "meets_target", "executed_collisions", "offline_events"]
        lines += table(cols, [[str(r.get(c)) for c in cols] for r in graph]) + [""]
    soak = res.other_rows.get("lifelong-soak.jsonl")
    for r in soak or []:
        t, v, mem = r["tasks"], r["verdict"], r.get("memory_mb", {})
        lines += [f"### The soak: {r['duration_s'] / 60:g} graph minutes at {r['robots']} robots", "",
                  f"`python bench/lifelong_soak.py --record`: {r['robots']} robots, planner `{r['planner']}`, the "
                  f"seeded generator on POGEMA's warehouse map, {r['duration_s']:g} graph seconds at x{r['speedup']:g} "
                  f"({r['wall_s']:.0f} s of wall clock, {r['steps']} steps); bag recorded. Faults on a schedule "
                  "(graph seconds): " + ", ".join(f"{a['action']} {a['graph_s']:g}" for a in r["timeline"]) + ".", "",
                  f"- end: exit {r['exit']}, reason `{r['reason']}`, ok {r['ok']}, executed collisions "
                  f"{r['executed_collisions']}; {r['tasks_done']} tasks done of {t['tasks_added']} added; journal at "
                  f"the end: " + ", ".join(f"{k} {n}" for k, n in t["by_status"].items()) + "; lost "
                  f"{len(t['lost'])}, finished twice {len(t['finished_twice'])}, done without an event "
                  f"{len(t['done_without_event'])};",
                  "- offline: " + "; ".join(f"{rb} ({cause}) at {g:g} s" for rb, cause, g in r["robot_offline"]) +
                  "; back: " + "; ".join(f"{rb} at {g:g} s" for rb, g in r["robot_online"]) + ";",
                  "- verdict: " + ", ".join(f"{k} {'yes' if ok else 'NO'}" for k, ok in v.items()) + ".", ""]
        if mem.get("start") and mem.get("end"):
            names = sorted(set(mem["start"]) | set(mem["end"]))
            lines += table(["node", "RSS at 10% (MiB)", "RSS at 97% (MiB)"],
                           [[n, str(mem["start"].get(n)), str(mem["end"].get(n))] for n in names]) + [""]
    return lines


def plot_lifelong(res: Results, out: Path) -> Optional[Path]:
    runs, published = pogema_runs(res), load_published(res)
    if not runs or published is None:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = [s for s in SETS if s in runs]
    fig, axes = plt.subplots(1, len(sets), figsize=(4 * len(sets), 3.2), squeeze=False)
    for ax, set_name in zip(axes[0], sets):
        for planner, by_n in sorted(runs[set_name].items()):
            ns = sorted(by_n)
            ax.plot(ns, [statistics.fmean(r["avg_throughput"] for r in by_n[n]) for n in ns], "o-", lw=2,
                    label=f"{planner} (ours)")
        widest = {n: max((by_n.get(n, []) for by_n in runs[set_name].values()), key=len)
                  for n in sorted({n for by_n in runs[set_name].values() for n in by_n})}
        for m, style in zip(published["methods"], ("s--", "^--", "v:")):
            pts = [(n, published_same(published, set_name, n, eps).get(m)) for n, eps in widest.items()]
            pts = [(n, v) for n, v in pts if v is not None]
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], style, lw=1.2, label=f"{m} (same episodes)")
        ax.set_title(f"POGEMA lifelong: {SET_LABEL[set_name]}", fontsize=9)
        ax.set_xlabel("agents")
        ax.set_ylabel("avg_throughput")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
