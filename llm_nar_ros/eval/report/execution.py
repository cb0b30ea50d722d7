"""The report's "Execution" section: lockstep against a temporal plan graph (TPG) under robot delays, offline
(bench/execution.py --record: ``execution.jsonl``), and the node graph's runs where the graph's bench has
recorded them (``execution-graph.jsonl``, rows with the same keys: kind, map, robots, planner, execution,
delays, seed; makespan or throughput_per_tick); a figure of makespan / throughput against the delay rate."""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Optional

from ..formats import table
from .results import Results

OFFLINE = "execution.jsonl"
GRAPH = "execution-graph.jsonl"
FLOOR = "execution-floor.jsonl"     # bench/execution_floor.py: each robot alone along its paths, same delays
GRAPH_COLUMNS = ("case", "robots", "execution", "delays", "reason", "graph_s", "makespan_s", "success_rate",
                 "tasks_done", "tasks_per_minute", "holds", "windows", "moves", "idle_per_move_s",
                 "executed_collisions", "tpg_refusals", "step_timeout_s", "footprint_m", "speedup", "wall_s", "note")
TARGET_LOSS = 0.15        # TPG at p = 0.02 loses at most this against no delays
TARGET_RATIO = 1.5        # TPG at least this x lockstep at p = 0.02 with 128+ robots
STYLE = {"lockstep": ("tab:red", "o-"), "tpg": ("tab:blue", "s-"), "tpg-strict": ("tab:gray", "^--"),
         "tpg-centre": ("tab:green", "d-.")}


def _metric(kind: str) -> str:
    return "makespan" if kind == "one-shot" else "throughput_per_tick"


def loss(value: float, base: float, metric: str) -> float:
    """How much worse ``value`` is than ``base``: makespan up, throughput down (a loss is positive)."""
    return value / base - 1 if metric == "makespan" else 1 - value / base


def _rate(delays: str) -> float:
    return 0.0 if delays in ("", "0") else float(delays.split(",")[0])


def group_rows(rows: list[dict]) -> dict[tuple, list[dict]]:
    """Rows by (kind, map, robots, planner, ticks_run, execution, delays), in the order first seen."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["kind"], r["map"], r["robots"], r["planner"], r.get("ticks_run"), r["execution"],
                           r["delays"]), []).append(r)
    return groups


def summary(rows: list[dict]) -> tuple[list[str], list[list[str]]]:
    """(head, body) of the table: per run, execution and delays the mean over seeds, the loss against the same
    execution without delays, lockstep's loss on the same runs, and TPG against lockstep (throughput ratio;
    one-shot: lockstep's makespan over TPG's)."""
    groups = group_rows(rows)
    mean = lambda rs, m: statistics.fmean(float(r[m]) for r in rs)   # noqa: E731
    head = ["run", "planner", "execution", "delays", "seeds", "makespan (move times)", "tasks per move time",
            "loss vs 0", "lockstep loss", "x lockstep", "collisions", "re-makes", "pinned", "pins kept",
            "rotations",
            "wait ticks"]
    body = []
    for k, rs in groups.items():
        metric = _metric(k[0])
        value = mean(rs, metric)
        base = groups.get(k[:-1] + ("0",))
        lock, lock_base = groups.get(k[:-2] + ("lockstep", k[-1])), groups.get(k[:-2] + ("lockstep", "0"))
        own = f"{100 * loss(value, mean(base, metric), metric):+.0f}%" if base and k[-1] != "0" else "–"
        theirs = "–"
        if lock and lock_base and k[-1] != "0" and k[-2] != "lockstep":
            theirs = f"{100 * loss(mean(lock, metric), mean(lock_base, metric), metric):+.0f}%"
        ratio = "–"
        if lock and k[-2] != "lockstep":
            lv = mean(lock, metric)
            if lv and value:
                ratio = f"{(lv / value if metric == 'makespan' else value / lv):.2f}"
        run = f"{k[1]} {k[2]} robots" + (f" {k[4]} ticks" if k[4] else "")
        body.append([run, k[3], k[5], k[6], str(len(rs)),
                     f"{value:.1f}" if metric == "makespan" else "–",
                     f"{value:.3f}" if metric != "makespan" else "–", own, theirs, ratio,
                     str(sum(int(r.get("executed_collisions", 0)) for r in rs)),
                     *(f"{statistics.fmean(float(r.get(c, 0)) for r in rs):.0f}"
                       for c in ("window_remakes", "pin_remakes", "pins_kept", "rotation_groups_moved",
                                 "dependency_wait_ticks"))])
    return head, body


def markdown_table(rows: list[dict]) -> str:
    head, body = summary(rows)
    return "\n".join(table(head, body, left=4)) + "\n"


def floor_groups(floor: list[dict]) -> dict[tuple, list[dict]]:
    """Floor rows by ((map, robots, planner), delays), in the order first seen."""
    groups: dict[tuple, list[dict]] = {}
    for r in floor:
        groups.setdefault(((r["map"], r["robots"], r["planner"]), r["delays"]), []).append(r)
    return groups


def floor_loss(rs: list[dict]) -> float:
    """The solo floor's loss against TPG without delays, means over the seeds of ``rs`` (one run, one rate)."""
    return statistics.fmean(r["floor_makespan"] for r in rs) / statistics.fmean(r["tpg0_makespan"] for r in rs) - 1


def floor_lines(floor: list[dict], rows: list[dict]) -> list[str]:
    """One line per one-shot run and delay rate: the floor's loss, and TPG's measured one where ``rows`` has it."""
    groups = group_rows(rows)
    out = []
    for (run, delays), rs in floor_groups(floor).items():
        line = f"- {run[0]} {run[1]} robots, {run[2]}, delays {delays}: floor {100 * floor_loss(rs):+.0f}% " \
               f"({len(rs)} seeds)"
        got, base = (groups.get(("one-shot", *run, None, "tpg", d)) for d in (delays, "0"))
        if got and base:
            value, base_value = (statistics.fmean(r["makespan"] for r in g) for g in (got, base))
            line += f", TPG {100 * loss(value, base_value, 'makespan'):+.0f}%"
        out.append(line)
    return out


def targets(rows: list[dict], floor: Optional[list[dict]] = None) -> list[str]:
    """One line per run at p = 0.02: TPG's loss against no delays (target at most 15%), lockstep's, and (128+
    robots) TPG / lockstep (target at least 1.5); for one-shot runs the floor's loss where ``floor`` has it."""
    groups = group_rows(rows)
    floors = floor_groups(floor or [])
    mean = lambda rs, m: statistics.fmean(float(r[m]) for r in rs)   # noqa: E731
    out = []
    for k, rs in groups.items():
        if k[-2] != "tpg" or _rate(k[-1]) != 0.02:
            continue
        metric = _metric(k[0])
        base, lock = groups.get(k[:-1] + ("0",)), groups.get(k[:-2] + ("lockstep", k[-1]))
        if not base or not lock:
            continue
        value, lv = mean(rs, metric), mean(lock, metric)
        tpg_loss = loss(value, mean(base, metric), metric)
        ratio = (lv / value if metric == "makespan" else value / lv) if value and lv else float("nan")
        verdict = [f"loss {100 * tpg_loss:+.0f}% ({'meets' if tpg_loss <= TARGET_LOSS else 'misses'} <= 15%)"]
        solo = floors.get((k[1:4], k[-1])) if k[0] == "one-shot" else None
        if solo:
            fl = floor_loss(solo)
            verdict.append(f"floor {100 * fl:+.0f}% ({'under' if fl <= TARGET_LOSS else 'over'} 15%: each robot alone "
                           "along the same paths)")
        if k[2] >= 128:
            verdict.append(f"x{ratio:.2f} lockstep ({'meets' if ratio >= TARGET_RATIO else 'misses'} >= 1.5)")
        lock0 = groups.get(k[:-2] + ("lockstep", "0"))
        if lock0:
            # The loss is against TPG's own run without delays: how good that run is, against lockstep's.
            b, lb = mean(base, metric), mean(lock0, metric)
            verdict.append(f"without delays x{(lb / b if metric == 'makespan' else b / lb):.2f} lockstep")
        out.append(f"- {k[1]} {k[2]} robots, {k[3]}: " + ", ".join(verdict))
    return out


def graph_cell(row: dict, column: str) -> str:
    value = row.get(column)
    if value is None:
        return ""
    if column == "idle_per_move_s":
        return f"{value['mean']} / {value['p95']}"   # mean / 95th percentile, graph s
    return str(value)


def graph_targets(graph: list[dict]) -> list[str]:
    """One line per graph case at p = 0.02: TPG's loss against its run without delays, lockstep's, TPG / lockstep.
    A one-shot run that did not bring every robot home has no makespan: named with its reason instead."""
    # The default release rule only (footprint_m 0.2: a cell is free once its robot's body has left it).
    by = {(r["case"], r["execution"], r["delays"]): r for r in graph
          if "case" in r and r.get("footprint_m") in (None, 0.2)}
    out = []
    for case in sorted({k[0] for k in by}):
        metric = "tasks_per_minute" if case.startswith("lifelong") else "makespan_s"
        cells = {}
        for execution in ("tpg", "lockstep"):
            for delays in ("0", "0.02,2,10"):
                r = by.get((case, execution, delays))
                value = None if r is None else r.get(metric)
                if r is not None and metric == "makespan_s":
                    # Lockstep has no makespan_s: an episode that brought every robot home lasted its graph_s.
                    home = r.get("ok") and r.get("reason") == "all_at_goal"
                    value = (value if value is not None else r.get("graph_s")) if home else None
                cells[execution, delays] = (r, None if value is None else float(value))
        parts = []
        for execution in ("tpg", "lockstep"):
            v0, (r2, v2) = cells[execution, "0"][1], cells[execution, "0.02,2,10"]
            if v0 and v2:
                lost = loss(v2, v0, "makespan" if metric == "makespan_s" else "throughput")
                parts.append(f"{execution} loses {100 * lost:+.0f}% against no delays")
            elif r2 is not None and v2 is None:
                parts.append(f"{execution} at p = 0.02 ended by {r2.get('reason')} after {r2.get('graph_s')} graph s")
        t, lk = cells["tpg", "0.02,2,10"][1], cells["lockstep", "0.02,2,10"][1]
        if t and lk:
            parts.append(f"tpg x{(lk / t if metric == 'makespan_s' else t / lk):.2f} lockstep at p = 0.02")
        if parts:
            out.append(f"- {case}: " + ", ".join(parts))
    return out


def section_execution(res: Results) -> list[str]:
    rows = res.other_rows.get(OFFLINE)
    graph = res.other_rows.get(GRAPH)
    if not rows and not graph:
        return []
    lines = ["## Execution: lockstep against a temporal plan graph, under robot delays", ""]
    if rows:
        lines += [
            "Offline (`nice -n 10 python bench/execution.py --record`; `llm-nar evaluate` / `llm-nar lifelong` "
            "take the same `--execution` and `--delays`). Time in move times: a robot crosses a cell in one when "
            "not held. Each robot may be held with probability p per move time for 2-10 move times (LoRR's "
            "delayConfig); the same seeds (instance, planner, delay timeline) for every execution of a run. "
            "`lockstep`: the paper's protocol, one joint action at a time, a held mover holds the fleet. `tpg`: "
            "the planner's window as a temporal plan graph, each robot waiting only on the robots whose cells it "
            "needs; a robot releases its cell once its body has left it (5/6 through the move: (0.3 + 0.2) / 0.6 "
            "for 0.6 m cells and a 0.2 m robot radius), a robot held past a move time while others wait on it is "
            "pinned and the others re-planned round it (a one-shot search's whole plan: only when that pays, its "
            "critical path ending sooner than the current plan's with the hold guessed to last as long again as "
            "it has; else the fleet waits, \"pins kept\", and the pin is weighed again a move time later). "
            "`tpg-strict`: the first "
            "executor (release on arrival, no "
            "pins), the before. `tpg-centre`: `tpg` with a cell free once its robot's centre has left it (half "
            "a move: robots small against their cells; grid_state's `footprint_m` 0). One-shot: makespan, a robot "
            "not home by the instance's limit counts as the "
            "limit. Lifelong: tasks per move time. \"loss vs 0\": against the same execution without delays; "
            "\"x lockstep\": TPG's throughput over lockstep's (one-shot: lockstep's makespan over TPG's). "
            "Collisions: every tick re-checked, and every sub-tick no cell held by two robots.", ""]
        lines += table(*summary(rows), left=4) + [""]
        floor = res.other_rows.get(FLOOR)
        if floor:
            lines += ["The floor (`nice -n 10 python bench/execution_floor.py --record`): each robot alone makes the "
                      "moves of its TPG run without delays, held by the same delay timeline, nobody to wait for; the "
                      "slowest one's finish is under the makespan of any execution along those paths (pins re-route, "
                      "so they may beat it). Its loss against TPG without delays is what the delays alone cost.", ""]
        lines += ["Targets at p = 0.02:", ""] + targets(rows, floor) + [""]
        lines += ["![execution](figures/execution.png)", ""]
    lines += ["### The node graph", ""]
    if graph:
        lines += ["The whole node graph over real DDS (`python bench/execution_graph.py --record`: "
                  "scripts/bringup.sh with `--execution` and kinematic_sim's `--delays`, per robot per graph second, "
                  "holds of 2-10 graph s; the same seeded hold timeline for both executions). One-shot: graph "
                  "seconds until every robot is home (lockstep: its step limit may end it first); lifelong: tasks "
                  "per graph minute. Collisions are grid_state's executed collisions; TPG refusals are targets the "
                  "dispatcher refused (the goal: none).", ""]
        cols = [c for c in GRAPH_COLUMNS if any(c in r for r in graph)]
        lines += table(cols, [[graph_cell(r, c) for c in cols] for r in graph]) + [""]
        lines += ["`idle_per_move_s`: per robot move, graph seconds (mean / 95th percentile) a robot with somewhere "
                  "to go stood without a target while no other robot held it (waiting for a window, for a tick).", ""]
        lines += graph_targets(graph) + [""]
    else:
        lines += ["No graph runs recorded yet (`bench/results/execution-graph.jsonl`).", ""]
    return lines


def plot_execution(res: Results, out: Path) -> Optional[Path]:
    """Makespan (one-shot) or throughput (lifelong) against the delay rate, one panel per map, fleet and planner,
    a line per execution; the graph's runs as crosses where recorded."""
    rows = res.other_rows.get(OFFLINE)
    if not rows:
        return None
    from .figure_files import pyplot as _pyplot, save as _save

    plt = _pyplot()
    # Graph rows in the offline rows' keys only (bench/execution_graph.py's rows are cases of their own: the table)
    graph = group_rows([r for r in res.other_rows.get(GRAPH) or [] if "kind" in r])
    groups = group_rows(rows)
    panels = list(dict.fromkeys(k[:5] for k in groups))
    cols = min(4, len(panels))
    nrows = -(-len(panels) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(3.6 * cols, 2.9 * nrows), squeeze=False)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    floor_rows = res.other_rows.get(FLOOR) or []
    for ax, panel in zip(axes.flat, panels):
        metric = _metric(panel[0])
        for source, marker_of in ((groups, None), (graph, "x")):
            for execution in dict.fromkeys(k[5] for k in source if k[:5] == panel):
                pts = sorted((_rate(k[6]), statistics.fmean(float(r[metric]) for r in rs))
                             for k, rs in source.items() if k[:5] == panel and k[5] == execution)
                colour, style = STYLE.get(execution, ("tab:green", "d-"))
                ax.plot([p[0] for p in pts], [p[1] for p in pts], marker_of or style[0], ls=style[1:] if not
                        marker_of else ":", color=colour, lw=1.5, ms=5,
                        label=execution + (" (graph)" if marker_of else ""))
        solo = [r for r in floor_rows if panel[0] == "one-shot" and (r["map"], r["robots"], r["planner"]) == panel[1:4]]
        if solo:
            by_rate: dict[float, list[float]] = {0.0: [float(r["max_moves"]) for r in solo]}
            for r in solo:
                by_rate.setdefault(_rate(r["delays"]), []).append(float(r["floor_makespan"]))
            pts = sorted((rate, statistics.fmean(v)) for rate, v in by_rate.items())
            ax.plot([q[0] for q in pts], [q[1] for q in pts], "k:", lw=1.2, label="floor (each robot alone)")
        ax.set_xticks(sorted({_rate(k[6]) for k in groups if k[:5] == panel}))
        ax.set_title(f"{panel[1]} {panel[2]} robots, {panel[3]}", fontsize=8)
        ax.set_xlabel("delay rate p (per robot per move time)", fontsize=7)
        ax.set_ylabel("makespan (move times)" if metric == "makespan" else "tasks per move time", fontsize=7)
        ax.tick_params(labelsize=7)
        ax.grid(True, color="#dddddd", lw=0.5)
        ax.legend(fontsize=6)
    fig.tight_layout()
    return _save(fig, out)
