"""The "where we disagree with the paper" section of docs/RESULTS.md: one function per point, each stating
what the files show (None where they do not hold what it needs), reasons marked as likely, not measured."""

from __future__ import annotations

import statistics
from typing import Callable, Optional

from ..evaluate import paper_cells
from ..formats import duration, ms_stats, num, pct, short_ms
from ..paper import AVERAGE_STEP, METHODS, RUNNING_TIME_AGENTS, RUNNING_TIME_S, SUCCESS_RATE
from .results import CBS, LLM, LLM_NAR, NAR, NAR_GREEDY, Results
from .stats import (cell_mean, common_pairs, episode_counts, episodes_label, fusion_shares, mean, on_pairs,
                    paper_names, per_cell, runtime_cells)


def _cbs_is_fast(res: Results) -> Optional[str]:
    """CBS: our search is far faster than the paper's CBS."""
    if not res.has(CBS):
        return None
    bits = []
    for n in RUNNING_TIME_AGENTS:
        ours = [float(r["cbs_runtime_s"]) for r in res.rows(CBS)
                if r["side"] == 20 and r["agents"] == n and r.get("cbs_runtime_s") is not None]
        if ours:
            bits.append(f"{n} agents {duration(ours)} (paper {RUNNING_TIME_S['CBS'][n][0]:.1f} s)")
    plain = _plain_cbs_20x20(res)
    quoted = [v[0] for v in RUNNING_TIME_S["CBS"].values()]
    text = ("- **CBS is fast here.** Our CBS search on the 20×20 maps (both, all seeds): " + "; ".join(bits)
            + f". The paper reports {min(quoted):.1f}–{max(quoted):.1f} s, growing with the fleet, and LLM-NAR "
            "faster than CBS" + _cbs_versus_llm_nar(res) + " (see [running time](#running-time-table-iv)).")
    if plain:
        text += f" Even with every improvement switched off, {plain}."
    text += (" *Likely reason:* the paper's CBS was an unoptimised implementation and/or other hardware "
             "or time accounting (not stated in the paper); our instances may also be easier than theirs "
             "(next points).")
    return text


def _llm_nar_is_slow(res: Results) -> Optional[str]:
    """LLM-NAR's running time: slower than the paper's, growing with the fleet."""
    if not res.has(LLM_NAR):
        return None
    names = {c.name for c in runtime_cells()}
    bits = []
    for n in RUNNING_TIME_AGENTS:
        mine = [float(r["wall_s"]) for r in res.rows(LLM_NAR) if r["cell"] in names and r["agents"] == n]
        if mine:
            bits.append(f"{n} agents {duration(mine)} (paper {RUNNING_TIME_S['LLM-NAR'][n][0]:.1f} s)")
    fused = [ms for r in res.rows(LLM_NAR) if r["cell"] in names for ms in r.get("step_ms", [])]
    alone = [ms for r in res.rows(NAR) if r["cell"] in names for ms in r.get("step_ms", [])]
    if not bits:
        return None
    return ("- **Our LLM-NAR is slower than the paper's, and grows with the fleet.** Per episode on the "
            "20×20 maps: " + "; ".join(bits) + f". Per step LLM-NAR takes {ms_stats(fused)} ms, the "
            f"GNN-NAR alone {ms_stats(alone)} ms (same cells). *Likely reason:* the LLM: SmolLM2 runs "
            "on one CPU thread and answers for every agent each step; the paper states neither its "
            "hardware nor what its time covers.")


def _llm_nar_succeeds_more(res: Results) -> Optional[str]:
    """LLM-NAR's success rate: above the paper's."""
    if not res.has(LLM_NAR):
        return None
    cells = paper_cells()
    mine = per_cell(res.rows(LLM_NAR), cells)
    measured = [c for c in cells if mine[c.name]["episodes"]]
    ok = sum(bool(mine[c.name]["success_ok"]) for c in measured)
    paper_mean = mean([SUCCESS_RATE["LLM-NAR"][(c.side, c.ratio, c.agents)] for c in cells])
    text = (f"- **Our LLM-NAR succeeds more often than the paper's.** Mean success "
            f"{pct(cell_mean(mine, 'success', cells))} over the 30 cells against the paper's "
            f"{pct(paper_mean)}; at least the paper's value in {ok}/{len(measured)} cells.")
    if res.has(NAR_GREEDY):
        greedy = per_cell(res.rows(NAR_GREEDY), cells)
        text += (f" Our GNN-NAR acting greedily, without the shield, reaches "
                 f"{pct(cell_mean(greedy, 'success', cells))}.")
    text += (" *Likely reason:* our acting is shielded (PIBT-style priority inheritance keeps the ranked moves "
             "collision-free and lets agents push each other on, see [ablations](#ablations)); the paper does "
             "not describe how conflicting moves are resolved, nor its instances and episode counts.")
    return text


def _average_steps(res: Results) -> Optional[str]:
    """Average steps: the paper's LLM-NAR below the CBS optimum of our instances."""
    if not res.has(CBS):
        return None
    cells = paper_cells()
    cbs_rows = per_cell(res.rows(CBS), cells)
    below = [c.name for c in cells if cbs_rows[c.name]["episodes"]
             and cbs_rows[c.name]["cbs_solved"] == cbs_rows[c.name]["episodes"]
             and AVERAGE_STEP["LLM-NAR"][(c.side, c.ratio, c.agents)] < round(cbs_rows[c.name]["avg_step"], 2)]
    optimum = cell_mean(cbs_rows, "avg_step", cells)
    paper_as = mean([AVERAGE_STEP["LLM-NAR"][(c.side, c.ratio, c.agents)] for c in cells])
    ours_as = cell_mean(per_cell(res.rows(LLM_NAR), cells), "avg_step", cells) if res.has(LLM_NAR) else None
    text = ("- **Average steps.** Over the 30 cells the paper's LLM-NAR averages " + num(paper_as, 3)
            + (f", ours {num(ours_as, 3)}" if ours_as is not None else "")
            + f", and the CBS optimum of our instances {num(optimum, 3)}. ")
    if below:
        text += (f"In {len(below)} cells ({', '.join(f'`{c}`' for c in below)}) the paper's value lies below "
                 "our optimum, which no planner can beat on our instances: there the instances must differ. ")
    else:
        text += "The paper's value lies below our optimum in none of the cells CBS solved completely. "
    text += ("*Likely reason:* the paper's instances (unpublished generator) have starts farther from the "
             "goals, its T_max differs from our 3 × side, or its paths are far from the shortest.")
    return text


def _llm_alone_is_below(res: Results) -> Optional[str]:
    """The LLM alone: far below the paper's LLMs."""
    if not res.has(LLM):
        return None
    cells = paper_cells()
    mine = per_cell(res.rows(LLM), cells)
    theirs = ", ".join(f"{m} {pct(mean([SUCCESS_RATE[m][(c.side, c.ratio, c.agents)] for c in cells]))}"
                       for m in METHODS if m != "LLM-NAR")
    kept = [r["positions"] for r in res.rows(LLM) if r.get("positions") and len(r["positions"]) > 1]
    moves = [sum(a != b for a, b in zip(p[t - 1], p[t])) for p in kept for t in range(1, len(p))]
    slots = sum(len(p[0]) * (len(p) - 1) for p in kept)
    still = sum(1 for p in kept if all(p[t] == p[0] for t in range(len(p))))
    motion = (f" In the {len(kept)} episodes whose positions are kept (seed 0), an agent moved in "
              f"{pct(sum(moves) / slots)} of its steps and nobody ever moved in {still} episodes."
              if slots else "")
    return (f"- **Our LLM alone is far below the paper's LLMs.** SmolLM2-135M: mean success "
            f"{pct(cell_mean(mine, 'success', cells))} over the 30 cells "
            f"({episodes_label(episode_counts(mine, cells))}); the paper's: {theirs}.{motion} "
            "*Likely reason:* 135M parameters against the paper's Qwen2, Gemma2 and LLaMA3 (sizes not stated; "
            "their releases have billions of parameters) and GPT-3.5-turbo; and the default constrained "
            "decoding takes, for each agent, the model's most probable of the five move words, which for "
            "this model is nearly always `stay` (free text mostly echoes the prompt instead, "
            "`llm-backend.md`).")


def _llm_nar_is_the_nar(res: Results) -> Optional[str]:
    """LLM-NAR: on the same episodes, the GNN-NAR alone."""
    if not (res.has(LLM_NAR) and res.has(NAR)):
        return None
    pairs = common_pairs([res.rows(NAR), res.rows(LLM_NAR)], paper_names())
    fused, nar = on_pairs(res.rows(LLM_NAR), pairs), on_pairs(res.rows(NAR), pairs)
    by_pair = {(r["cell"], r["seed"]): r for r in nar}
    same = sum(1 for r in fused if r["soc"] == by_pair[(r["cell"], r["seed"])]["soc"]
               and r["success_rate"] == by_pair[(r["cell"], r["seed"])]["success_rate"])
    decisions, nar_share, llm_share, nar_only = fusion_shares(fused)
    return (f"- **LLM-NAR ≈ the GNN-NAR alone.** On the {len(pairs)} episodes in both files: mean success "
            f"{pct(mean([r['success_rate'] for r in fused]))} (LLM-NAR) against "
            f"{pct(mean([r['success_rate'] for r in nar]))} (NAR alone); {same} of {len(pairs)} episodes "
            f"end with the same success and sum of costs. Over {decisions:,} agent decisions the fused "
            f"action equals the NAR's in {pct(nar_share)} and the LLM's valid answer in {pct(llm_share)} "
            f"(steps where the LLM failed and the NAR acted alone: {nar_only}). "
            + _llm_accuracy_phrase(res)
            + "the fusion learned to pass the NAR's choice through; here LLM-NAR's lead over the LLM alone "
            "comes from the NAR.")


def _training_steps(res: Results) -> Optional[str]:
    """Training steps: the paper's count leaves out the GNN-NAR's training."""
    if not res.fusion_history:
        return None
    return (f"- **Training steps.** The fusion trained {int(res.fusion_history[-1]['step']):,} steps as the "
            "paper's Table III says (5×10^3), but LLM-NAR also needs the trained GNN-NAR, whose training "
            "the paper's count leaves out (see [training](#training-cost-table-iii)).")


# In the section's order: running time first, then success, average step, the LLM, the fusion, training.
POINTS: tuple[Callable[[Results], Optional[str]], ...] = (
    _cbs_is_fast, _llm_nar_is_slow, _llm_nar_succeeds_more, _average_steps, _llm_alone_is_below,
    _llm_nar_is_the_nar, _training_steps)


def section_disagreements(res: Results) -> list[str]:
    """Where our numbers and the paper's differ: facts computed from the files, reasons marked as such."""
    out = ["## Where we disagree with the paper", "",
           "Each point states what the files show; *likely reason* marks an interpretation, not a measurement.", ""]
    for point in POINTS:
        text = point(res)
        if text:
            out.append(text)
    return out + [""]


def _cbs_versus_llm_nar(res: Results) -> str:
    """Whether our CBS episodes are faster than our LLM-NAR episodes at every Table IV agent count."""
    names = {c.name for c in runtime_cells()}
    faster = []
    for n in RUNNING_TIME_AGENTS:
        cbs = mean([float(r["wall_s"]) for r in res.rows(CBS) if r["cell"] in names and r["agents"] == n])
        fused = mean([float(r["wall_s"]) for r in res.rows(LLM_NAR) if r["cell"] in names and r["agents"] == n])
        if cbs is None or fused is None:
            return ""
        faster.append(cbs < fused)
    if all(faster):
        return "; here the order is reversed, a CBS episode is faster than an LLM-NAR episode at every count"
    if not any(faster):
        return "; so is ours at every count"
    return f"; here a CBS episode is faster at {sum(faster)} of {len(faster)} counts"


def _llm_accuracy_phrase(res: Results) -> str:
    best = min(res.fusion_history, key=lambda h: h.get("val_loss", float("inf"))) if res.fusion_history else {}
    if best.get("val_llm_acc") is None:
        return "*Likely reason:* with a 135M LLM, "
    return (f"*Likely reason:* on the fusion's validation agents the 135M LLM agrees with CBS for "
            f"{pct(best['val_llm_acc'])}, the frozen NAR for {pct(best.get('val_nar_acc'))} "
            "(`fusion-train-history.json`), so ")


def _plain_cbs_20x20(res: Results) -> str:
    """The 'plain' CBS variant of ``cbs-ablation.jsonl`` on the 20x20 16-agent instances, as a phrase."""
    rows = res.other_rows.get("cbs-ablation.jsonl")
    if not rows:
        return ""
    variant, runs = None, []
    for r in rows:
        if set(r) == {"variant"}:
            variant = r["variant"]
        elif variant == "plain" and str(r.get("map", "")).startswith("20x20") and r.get("agents") == 16:
            runs.append(r)
    if not runs:
        return ""
    solved = [float(r["runtime_s"]) for r in runs if r.get("status") == "solved"]
    if not solved:
        return f"plain CBS (`cbs-ablation.jsonl`) solved none of {len(runs)} 20×20 16-agent instances"
    return (f"plain CBS (`cbs-ablation.jsonl`, variant `plain`) solved {len(solved)} of {len(runs)} 20×20 16-agent "
            f"instances within its budget, median {short_ms(statistics.median(solved) * 1e3)} ms")

