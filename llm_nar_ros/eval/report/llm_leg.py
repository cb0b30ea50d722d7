"""The LLM leg in docs/RESULTS.md: time per step by decoding mode, local prompts at fleet size, and how the
graph's realtime fusion uses the LLM's answers. Reads what ``bench/llm.py``, ``bench/llm_local.py`` and
``bench/realtime.py`` wrote into the results directory; a missing file gives one line saying so."""

from __future__ import annotations

import statistics

from ..formats import num, pct
from .results import Results, read_json


def _p50(rows: list[dict], key: str = "latency_s") -> float:
    return statistics.median(r[key] for r in rows)


def _backend_lines(res: Results) -> list[str]:
    rows = res.file_rows("llm-backend.jsonl")
    if rows is None:
        return ["`llm-backend.jsonl` is missing: run `python bench/llm.py`.", ""]
    lines = ["Per step of an expert-driven episode, the session's wall time (`python bench/llm.py`, "
             "`llm-backend.md`; `scored`: every agent's five move words in one batched pass; `constrained`: the "
             "paper's joint reply, a pass per agent; `= CBS`: agents whose move is the expert's):", "",
             "| scene | decoding / dtype / threads | p50 s | prefilled tokens | decode s | passes | legal | = CBS |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        steps = r["steps"]
        n = len(steps[0]["positions"]) * len(steps)
        threads = f"/t{r['threads']}" if r.get("threads", 1) != 1 else ""
        agree = (f"{100 * sum(s['agree'] for s in steps) / n:.0f}%" if all("agree" in s for s in steps)
                 else "-")
        lines.append(f"| {r['scene']} | {r['decoding']}/{r['dtype']}{threads} | {num(_p50(steps), 2)} "
                     f"| {statistics.fmean(s['prefill_tokens'] for s in steps):.0f} "
                     f"| {statistics.fmean(s['decode_s'] for s in steps):.2f} "
                     f"| {statistics.fmean(s['forward_passes'] for s in steps):.0f} "
                     f"| {100 * sum(s['valid'] for s in steps) / n:.0f}% | {agree} |")
    return lines + [""]


def _local_lines(res: Results) -> list[str]:
    rows = res.file_rows("llm-local.jsonl")
    if rows is None:
        return ["`llm-local.jsonl` is missing: run `python bench/llm_local.py`.", ""]
    lines = ["Local prompts at fleet size (`python bench/llm_local.py`, `llm-local.md`): each robot's 7x7 window, "
             "all robots scored in batched passes, the robots walking a LaCAM* plan:", "",
             "| cell | robots | steps | p50 s | tokens fed | legal | = plan |", "|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        steps = r["steps"]
        name, robots = r["cell"].rsplit(":", 1)
        n = int(robots) * len(steps)
        lines.append(f"| {name} | {robots} | {len(steps)} | {num(_p50(steps), 2)} "
                     f"| {statistics.fmean(s['fed'] for s in steps):.0f} "
                     f"| {100 * sum(s['valid'] for s in steps) / n:.0f}% "
                     f"| {100 * sum(s['agree'] for s in steps) / n:.0f}% |")
    return lines + [""] + _fleet_episode_lines(res)


def _fleet_episode_lines(res: Results) -> list[str]:
    """Whole LLM-NAR episodes on the scale cells (local prompts), from ``scale/llm_nar.jsonl``."""
    rows = res.file_rows("scale/llm_nar.jsonl")
    if rows is None:
        return []
    lines = []
    for r in rows:
        f, llm = r.get("fusion") or {}, r.get("llm") or {}
        share = (lambda k, f=f: f"{100 * f[k] / f['decisions']:.0f}%") if f.get("decisions") else (lambda k: "–")
        lines.append(f"- {r['cell']}, seed {r['seed']}: success {pct(r['success_rate'])}, {r['steps']} steps, "
                     f"sum of costs {r['soc']} (lower bound {r['soc_lower_bound']}), "
                     f"{r['planner_ms']['p50'] / 1000:.1f} s per step p50, {r['wall_s'] / 60:.0f} min in all; "
                     f"{pct(llm.get('invalid_rate', 0), 0)} of the LLM's answers invalid, the fused action the "
                     f"NAR's in {share('agree_nar')} and the LLM's in {share('agree_llm')} of decisions")
    return (["Whole LLM-NAR episodes at fleet size on local prompts (`scale/llm_nar.jsonl`, in the scale table "
             "above):", ""] + lines + [""])


def _realtime_lines(res: Results) -> list[str]:
    data = read_json(res.root / "llm-realtime.json")
    if not isinstance(data, dict):
        return ["`llm-realtime.json` is missing: run `python bench/realtime.py`.", ""]
    lines = [f"The graph (`{data['command']}`, `llm-realtime.md`: the demo's room, 4 robots, embedded SmolLM2): "
             "which LLM answer each step fused (fresh: this step's; stale: an older state's; none: the NAR alone) "
             "and how long the step waited after its state:", "",
             "| fusion timing | episode wall time | steps | executed collisions | LLM fresh / stale / none "
             "| wait p50 / max |", "|---|---:|---:|---:|---:|---:|"]
    for r in data["runs"]:
        st = r["steps"]
        use = [sum(s["llm"] == k for s in st) for k in ("fresh", "stale", "none")]
        waits = [s["waited_ms"] for s in st] or [0.0]
        lines.append(f"| {r['timing']} | {r['wall_s']:.1f} s | {r['episode']['steps']} "
                     f"| {r['episode']['executed_collisions']} | {' / '.join(map(str, use))} "
                     f"| {statistics.median(waits):.0f} / {max(waits):.0f} ms |")
    return lines + [""]


def section_llm_leg(res: Results) -> list[str]:
    note = ["The LLM-only and LLM-NAR rows of Tables I and II were measured with the paper's joint reply "
            "(`constrained` decoding, bfloat16, on the earlier machine with AMX). Scoring every agent in one pass "
            "is not faster on this CPU, where a step's time is the prefill of its new prompt tokens, so those "
            "rows were not re-measured.", ""]
    return (["## The LLM leg: time per step and the fleet that never waits", ""] + _backend_lines(res) + note
            + _local_lines(res) + _realtime_lines(res))
