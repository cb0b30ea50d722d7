"""The "Tuned LLM" section's second half: LLM-NAR with the fusion retrained on the tuned LLM's Theta, against the
GNN-NAR alone, the tuned LLM alone and LLM-NAR on the untuned LLM, on the same episodes, and whether the paper's
claim (the fusion above both of its parts) holds here.

Reads ``tuned-llm/llm_nar-*.jsonl`` (``llm-nar evaluate --planner llm_nar --llm-adapter ... --fusion-checkpoint
...``), ``tuned-llm/fusion-<theta>.json`` (``llm-nar train-fusion``'s output line: validation accuracies and the
decisions where the fusion corrects or breaks the NAR), and the main files ``nar-shielded.jsonl`` and
``llm_nar.jsonl``.
"""

from __future__ import annotations

import statistics

from ..evaluate import paper_cells
from ..formats import num, pct, table
from .results import LLM_NAR, NAR, Results, read_json
from .stats import common_pairs, fusion_shares, mean, on_pairs, per_cell

TUNED_DIR = "tuned-llm"
THETAS = ("onehot", "dist", "hidden")
THETA_NAMES = {"onehot": "one-hot Θ", "dist": "5-way distribution Θ", "hidden": "hidden-state Θ"}


def fused_files(res: Results) -> list[str]:
    return sorted(f for f in res.episodes if f.startswith(TUNED_DIR + "/llm_nar-"))


def tuned_llm_files(res: Results) -> list[str]:
    return sorted(f for f in res.episodes if f.startswith(TUNED_DIR + "/llm-"))   # not llm_nar-*: the fusion


def adapter_of(rows: list[dict]) -> str | None:
    """The sha256 of the adapter an evaluation file ran with (its records' config)."""
    return rows[0].get("config", {}).get("adapter_sha256") if rows else None


def p50_ms(rows: list[dict]) -> str:
    """The planner's time per step: the median of the episodes' p50s."""
    vals = [r["planner_ms"]["p50"] for r in rows if r.get("planner_ms")]
    return f"{statistics.median(vals):.0f} ms" if vals else "-"


def fused_label(rows: list[dict]) -> str:
    cfg = rows[0].get("config", {})
    theta = THETA_NAMES.get(cfg.get("theta"), f"{cfg.get('theta')} Θ")
    return f"LLM-NAR on the tuned LLM, {theta}" + (", gates closed" if cfg.get("close_gates") else "")


def beats(a: dict, b: dict) -> bool:
    """Episode summary ``a`` above ``b``: a higher success rate, or the same and a lower average step."""
    return a["success"] > b["success"] or (a["success"] == b["success"] and a["avg_step"] < b["avg_step"])


def _validation_lines(res: Results) -> list[str]:
    rows = []
    for kind in THETAS:
        v = read_json(res.root / TUNED_DIR / f"fusion-{kind}.json")
        if not isinstance(v, dict) or "val_acc" not in v:
            continue
        rows.append([THETA_NAMES[kind], str(v.get("val_agent_samples", "-")), pct(v["val_acc"]),
                     pct(v["val_nar_acc"]), pct(v["val_llm_acc"]), str(v.get("val_nar_wrong_fused_right", "-")),
                     str(v.get("val_nar_right_fused_wrong", "-")), str(v.get("val_llm_right_nar_wrong", "-"))])
    if not rows:
        return [f"No fusion trained on the tuned LLM yet (`{TUNED_DIR}/fusion-<theta>.json`: the output line of "
                "`llm-nar train-fusion --data data/llm-tuned --theta <theta>`).", ""]
    return ["Validation against CBS (the held-out episodes of `data/llm-tuned`, every agent decision; the last three "
            "columns count decisions):", "",
            *table(["fusion", "decisions", "fused = CBS", "NAR alone = CBS", "tuned LLM alone = CBS",
                    "NAR wrong, fused right", "NAR right, fused wrong", "LLM right, NAR wrong"], rows), ""]


def section_tuned_fusion(res: Results, link: str = "..") -> list[str]:
    lines = ["### LLM-NAR on the tuned LLM", "",
             "The fusion retrained on the tuned LLM's Theta (`data/llm-tuned/README.md`: the tuned LLM on the "
             "states and seeds of `data/llm`, local prompts, scored decoding), with the frozen GNN-NAR; acting "
             "shielded as in the main tables.", ""]
    lines += _validation_lines(res)
    if (res.root / TUNED_DIR / "fusion-learning-curve.png").is_file():
        lines += [f"![fusion on the tuned LLM, learning curve]({link}/{TUNED_DIR}/fusion-learning-curve.png)", ""]
    fused = fused_files(res)
    tuned = tuned_llm_files(res)
    if not fused or not tuned or not res.has(NAR):
        return lines + ["No rollouts of LLM-NAR on the tuned LLM yet (`tuned-llm/llm_nar-*.jsonl`, with "
                        "`tuned-llm/llm-*.jsonl` and `nar-shielded.jsonl` beside them): the paper's claim is not "
                        "tested here.", ""]
    cells = paper_cells()
    # the tuned LLM alone that the fusion ran on: the evaluation file with the fused files' adapter
    sha = adapter_of(res.episodes[fused[0]])
    # the same adapter taking its best word, as the fusion does (an --llm-unstick run draws some moves)
    alone = next((f for f in tuned if adapter_of(res.episodes[f]) == sha
                  and not res.episodes[f][0].get("config", {}).get("unstick")), tuned[0])
    parts = [("GNN-NAR alone", res.rows(NAR)), ("tuned LLM alone", res.episodes[alone])]
    if res.has(LLM_NAR):
        parts.append(("LLM-NAR, untuned LLM", res.rows(LLM_NAR)))
    variants = sorted(((fused_label(res.episodes[f]), res.episodes[f]) for f in fused),
                      key=lambda v: "gates closed" in v[0])   # the ablation last
    # Every column on the episodes its parts share; a variant run on fewer cells (an ablation) shows "-" elsewhere.
    ran = set().union(*({(r["cell"], r["seed"]) for r in rows} for _, rows in variants))
    pairs = common_pairs([rows for _, rows in parts]) & ran
    names = [c for c in cells if any(p[0] == c.name for p in pairs)]
    summaries = [(label, per_cell(on_pairs(rows, pairs), names), rows) for label, rows in parts + variants]
    nar_s, llm_s = summaries[0][1], summaries[1][1]
    header = ["cell", "episodes"] + [label for label, _, _ in summaries]
    body, holds = [], {label: [] for label, _ in variants}
    below = {label: 0 for label, _ in variants}
    for c in names:
        row = [c.name, str(nar_s[c.name]["episodes"])]
        for label, s, _ in summaries:
            cell = s.get(c.name)
            if not cell or cell["episodes"] != nar_s[c.name]["episodes"]:
                row.append("-")
                continue
            won = label in holds and beats(cell, nar_s[c.name]) and beats(cell, llm_s[c.name])
            if label in holds:
                holds[label].append(won)
                below[label] += beats(nar_s[c.name], cell)
            text = f"{100 * cell['success']:.2f}% / {num(cell['avg_step'], 3)}"
            row.append(f"**{text}**" if won else text)
        body.append(row)
    seeds = sorted({s for _, s in pairs})
    lines += [f"Rollouts on the {len(pairs)} (cell, seed) episodes of LLM-NAR on the tuned LLM that every "
              f"other file holds too (seeds {seeds[0]}..{seeds[-1]}; a variant run on fewer cells shows - "
              "elsewhere): success / average step (bold: above both the GNN-NAR alone and the tuned LLM alone, "
              "by success or, at equal success, by a lower average step).", ""]
    lines += table(header, body) + [""]
    for label, s, rows in summaries:
        ran = [c for c in names if s.get(c.name) and s[c.name]["episodes"] == nar_s[c.name]["episodes"]]
        sr = mean([s[c.name]["success"] for c in ran])
        av = mean([s[c.name]["avg_step"] for c in ran])
        extra = ""
        if len(ran) != len(names):   # a mean over fewer cells: the GNN-NAR's over the same ones beside it
            nar_sr = mean([nar_s[c.name]["success"] for c in ran])
            nar_av = mean([nar_s[c.name]["avg_step"] for c in ran])
            extra = f" on its {len(ran)} cells (the GNN-NAR alone on them: {pct(nar_sr)}, {num(nar_av, 3)})"
        if p50_ms(on_pairs(rows, pairs)) != "-":
            extra += f"; per step {p50_ms(on_pairs(rows, pairs))} (median of the episodes' p50s)"
        decisions, nar_share, llm_share, _ = fusion_shares(on_pairs(rows, pairs))
        if decisions:
            extra += (f"; fused = NAR in {pct(nar_share)} of {decisions} decisions, = the LLM's answer in "
                      f"{pct(llm_share)}")
        lines.append(f"- {label}: mean success {pct(sr)}, average step {num(av, 3)}{extra}.")
    lines.append("")
    lines += [_claim_sentence(holds, below), ""]
    return lines


def _claim_sentence(holds: dict[str, list[bool]], below: dict[str, int]) -> str:
    """Whether the fusion is above both its parts, for the variant that is so on the most cells."""
    label, won = max(((lab, v) for lab, v in holds.items() if "gates closed" not in lab),
                     key=lambda x: sum(x[1]), default=("", []))
    n, cells = sum(won), len(won)
    if n == 0:
        return (f"**The paper's claim does not hold here:** on none of the {cells} cells is LLM-NAR on the tuned LLM "
                "above both the GNN-NAR alone and the tuned LLM alone.")
    verdict = "holds" if n == cells else "holds only in part"
    return (f"**The paper's claim {verdict} here:** {label} is above both the GNN-NAR alone and the tuned LLM "
            f"alone on {n} of the {cells} cells, and below the GNN-NAR alone on {below.get(label, 0)}.")
