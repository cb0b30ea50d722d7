"""The scale section of docs/RESULTS.md: the scale suite's MovingAI cells per planner file, beside LaCAM3
where its numbers are known, the rendered scale benchmarks, and which cells the LLM's prompt fits."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Sequence

from ..formats import duration, hms, num, pct, table
from ..reference import LACAM3, LACAM3_BUDGET_S, LACAM3_SOURCE
from .results import NAR, SCALE_DIR, RecordedCell, Results, read_json
from .stats import mean, paper_names, per_cell

def recorded_cells(records: Sequence[dict]) -> list[RecordedCell]:
    """The cells of scale records, known only from them, in map then fleet order."""
    seen: dict[str, RecordedCell] = {}
    for r in records:
        seen.setdefault(r["cell"], RecordedCell(r["cell"], str(r.get("map", r["cell"])), int(r["agents"])))
    return sorted(seen.values(), key=lambda c: (c.map_label, c.agents))


def _scale_rows(res: Results, rel: str, cells: Sequence[RecordedCell]) -> list[list[str]]:
    recs = res.episodes[rel]
    summary = per_cell(recs, cells)
    name = Path(rel).name[:-len(".jsonl")] if rel.endswith(".jsonl") else Path(rel).name
    rows = []
    for c in cells:
        row = summary[c.name]
        if not row["episodes"]:
            continue
        mine = [r for r in recs if r["cell"] == c.name]
        status = Counter(r["cbs_status"] for r in mine if r.get("cbs_status"))
        cbs = ", ".join(f"{k} {v}" for k, v in sorted(status.items())) if status else "–"
        horizons = sorted({int(r["t_max"]) for r in mine})
        rows.append([c.map_label, str(c.agents), f"`{name}`", str(row["episodes"]), pct(row["success"]),
                     pct(row["csr"]), num(row["avg_step"], 3), num(row["soc_vs_lower_bound"], 3), cbs,
                     num(row.get("first_solution_s_max"), 2), num(row["step_ms_p50"], 2),
                     "-".join(str(h) for h in (horizons[0], horizons[-1]) if h) if len(horizons) > 1
                     else str(horizons[0]), duration([float(r["wall_s"]) for r in mine]), str(row["collisions"])])
    return rows


SCALE_HEAD = ["map", "agents", "planner", "episodes", "success", "CSR", "average step", "SoC / lower bound",
              "CBS status", "first plan s (max)", "step ms p50", "horizon", "episode wall time", "collisions"]


def _lacam3_lines(res: Results, files: Sequence[str], cells: Sequence[RecordedCell]) -> list[str]:
    """The search planners' sum of costs beside LaCAM3's (C++) on the same instances."""
    search = [f for f in files if any("search_status" in r for r in res.episodes[f])]
    known = [c for c in cells if c.name in LACAM3]
    if not search or not known:
        return []
    names = [Path(f).name[:-len(".jsonl")] for f in search]
    budgets = [res.episodes[f][0].get("config", {}).get("time_limit_s") for f in search]
    head = ["cell", f"LaCAM3 {LACAM3_BUDGET_S:g} s: SoC, first plan"] + [
        f"`{n}` {b:g} s: SoC (CSR episodes), first plan max" if b else f"`{n}`" for n, b in zip(names, budgets)] + [
        f"`{n}` / LaCAM3" for n in names]
    rows, wins = [], {n: 0 for n in names}
    for c in known:
        ref_soc, ref_first = LACAM3[c.name]
        cells_out, ratios = [], []
        for f, n in zip(search, names):
            mine = [r for r in res.episodes[f] if r["cell"] == c.name]
            ok = [r for r in mine if r.get("csr")]
            firsts = [r["first_solution_s"] for r in mine if r.get("first_solution_s") is not None]
            soc = mean([float(r["soc"]) for r in ok])
            cells_out.append("–" if soc is None else f"{soc:.0f} ({len(ok)}/{len(mine)}), "
                             f"{max(firsts):.2f} s" if firsts else f"{soc:.0f} ({len(ok)}/{len(mine)})")
            ratio = None if soc is None or len(ok) < len(mine) else soc / ref_soc
            ratios.append(num(ratio, 3))
            wins[n] += ratio is not None and round(ratio, 3) <= 1.0   # at the precision shown
        rows.append([c.name, f"{ref_soc}, {ref_first:.2f} s"] + cells_out + ratios)
    return ([f"Beside LaCAM3 ({LACAM3_SOURCE}: C++, default settings, mean over the same 5 instances; its times "
             "were taken under load). The ratio is over cells where every episode got every robot home; at most "
             "1.000 (as good as LaCAM3 or better) in: " + "; ".join(f"`{n}` {wins[n]} of {len(known)} cells"
                                                                   for n in names) + ".", ""]
            + table(head, rows) + [""])


SCALE_TABLES = (("scale-lacam.md", "LaCAM* with a 30 s budget per instance beside LaCAM3 re-measured at 10 s in the "
                  "same run, every plan replayed (bench/scale.py --budget 30 --lacam3)"),
                ("scale-lacam_nar.md", "lacam_nar the same way: first plan unguided, the guided search for its "
                 "share, the best-of-10 PIBT searches, the cheapest refined (bench/scale.py --planner lacam_nar "
                 "--budget 30 --lacam3)"),
                ("heldout-lacam.md", "LaCAM* beside LaCAM3 on held-out MovingAI maps no test or tuning uses: "
                 "room-64-64-8, warehouse-20-40-10-2-1, Paris_1_256 (bench/scale.py --cells heldout)"),
                ("lns-native.md", "the compiled LNS core against its Python fallback: seconds per round, identical "
                 "plans (bench/lns_native.py)"),
                ("lns-ablation.md", "the refinement part by part: without the second searches, with one PIBT run "
                 "per step, spread-out paths first, LaCAM*'s own anytime search, each neighbourhood alone, the "
                 "Python core (bench/lns_ablation.py)"),
                ("fleet-lacam.md", "LaCAM* on the fleet cells: 512 and 1,000 robots, beside LaCAM3 (bench/scale.py "
                 "--cells fleet --budget 30 --lacam3)"),
                ("graph-fleet.md", "the node graph with 32, 64 and 128 robots (bench/graph.py --robots)"))


def section_scale(res: Results, label: str, link: str = ".") -> list[str]:
    lines = ["## Scale", ""]
    files = res.scale_files()
    if not files:
        lines += [f"Scale suite: not measured (`{label}/{SCALE_DIR}/` holds no episode file; "
                  "`llm-nar evaluate --suite scale` writes it).", ""]
    else:
        recs = [r for f in files for r in res.episodes[f]]
        cells = recorded_cells(recs)
        rows = [row for f in files for row in _scale_rows(res, f, cells)]
        rows.sort(key=lambda r: (r[0], int(r[1]), r[2]))
        lines += [f"Scale suite (`{label}/{SCALE_DIR}/`): MovingAI maps with large fleets, the paper has no such "
                  "table. *CBS status* counts the CBS searches by outcome (an unsolved episode is executed as "
                  "everyone staying); *SoC / lower bound* is the mean sum of costs over the sum of shortest "
                  "paths on the episodes that got every robot home; *first plan s* the search planners' time to "
                  "their first complete plan (then refined until the budget ends); *step ms p50* the planner's "
                  "median time per step; *horizon* the episode limit (T_max; the instance horizon, 4 x the "
                  "longest shortest path and at least 3 x side, unless the file says otherwise).", ""]
        lines += table(SCALE_HEAD, rows, left=3) + [""] + _scale_summary(res, files) + _lacam3_lines(
            res, files, cells) + ["![scale: success, CSR and time to the first plan against the fleet size]"
                                  "(figures/scale-success.png)", ""]
    rendered = [(f, what) for f, what in SCALE_TABLES if (res.root / f).is_file()]
    if rendered:
        lines += ["Scale benchmarks outside the suite (rendered tables):", ""]
        lines += [f"- [{what}]({link}/{f})" for f, what in rendered] + [""]
    lines += _prompt_fit_lines(res)
    names = paper_names()
    large = [r for r in res.rows(NAR) if r["cell"] not in names]
    if large:
        cells = recorded_cells(large)
        lines += [f"Large cells in `{NAR.file}` (the GNN-NAR alone, MovingAI map, 50 seeds):", ""]
        lines += table(SCALE_HEAD, _scale_rows(res, NAR.file, cells), left=3) + [""]
    return lines


def _scale_summary(res: Results, files: Sequence[str]) -> list[str]:
    """One line per planner file over all its scale episodes; CBS's solved count against its budget."""
    bits = []
    for rel in files:
        recs = res.episodes[rel]
        name = Path(rel).name[:-len(".jsonl")]
        text = (f"`{name}` {len(recs)} episodes, mean success {pct(mean([r['success_rate'] for r in recs]))}, "
                f"CSR {pct(mean([bool(r['csr']) for r in recs]))}")
        solved = [r for r in recs if r.get("cbs_status")]
        if solved:
            budget = recs[0].get("config", {}).get("time_limit_s")
            text += (f", CBS solved {sum(r['cbs_status'] == 'solved' for r in solved)} of {len(solved)} within "
                     f"{budget:g} s" if budget is not None else "")
        bits.append(text)
    unbudgeted = [float(r["wall_s"]) for rel in files for r in res.episodes[rel] if not r.get("cbs_status")]
    tail = (f" The other planners run without a time budget; their longest episode took {hms(max(unbudgeted))}."
            if unbudgeted else "")
    return (["Over all scale episodes: " + "; ".join(bits) + "." + tail, ""]) if bits else []


def _prompt_fit_lines(res: Results) -> list[str]:
    """Which scale cells the embedded LLM can hold (bench/prompt_tokens.py's measurement)."""
    data = read_json(res.root / "prompt-tokens.json")
    if not isinstance(data, dict):
        return []
    rows = [[r["cell"], str(r["agents"]), f"{r['system_tokens']:,}", f"{r['step_tokens']:,}",
             f"{r['session_tokens']:,}", "yes" if r["fits"] else "no"] for r in data.get("cells", [])]
    if not rows:
        return []
    context = data["cells"][0]["context"]
    return ([f"Which scale cells hold the paper's prompt: the prompt sizes of seed 0 in the embedded model's tokens "
             f"(`prompt-tokens.json`, `python bench/prompt_tokens.py`): the system prompt (rules and map), one "
             f"step prompt, and the whole conversation just before the session's reset ({data.get('rounds', 5)} "
             f"rounds), against its context of {context:,} tokens. Where it does not fit, `--llm-prompt auto` "
             "(the default) asks each robot about its own neighbourhood instead (local prompts, in the LLM leg "
             "section below).", ""]
            + table(["cell", "agents", "system prompt", "step prompt", "conversation", "fits"], rows) + [""])
