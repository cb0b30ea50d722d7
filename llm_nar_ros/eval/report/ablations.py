"""The ablations section of docs/RESULTS.md: LLM-NAR's parts switched off one at a time on the same
episodes (also bench/fusion_ablation.py's tables), greedy against shielded acting, the rendered ablations."""

from __future__ import annotations

from typing import Optional, Sequence

from ..formats import num, pct, seed_ranges, table
from .results import DIST, GATE_CLOSED, HIDDEN, LLM, LLM_NAR, NAR, NAR_GREEDY, Results, Source, missing_text
from .stats import common_pairs, fusion_shares, mean, on_pairs, paper_names

# The fusion ablation's cells (bench/results/ablation): both map kinds, small and large fleets.
ABLATION_CELLS = ("8x8-10pct-8a", "8x8-10pct-16a", "16x16-10pct-10a", "20x20-10pct-10a", "20x20-0pct-16a",
                  "28x28-0pct-8a")
FUSION_ABLATION = (Source(NAR.file, "NAR alone (GNN-NAR)"), LLM, Source(LLM_NAR.file, "LLM-NAR, one-hot Θ (paper's)"),
                   HIDDEN, DIST, GATE_CLOSED)
RENDERED_TABLES = (("fusion-ablation.md", "fusion ablation in rollouts (bench/fusion_ablation.py)"),
                   ("fusion-variants.md", "fusion variants (validation accuracy against CBS)"),
                   ("nar-ablation.md", "GNN-NAR with and without the cost-to-go channel"),
                   ("nar-variants.md", "GNN-NAR acting modes, shield rules, data aggregation"),
                   ("cbs-ablation.md", "CBS improvements switched off one at a time"),
                   ("llm-backend.md", "embedded LLM backend: decoding, dtype, cache"),
                   ("llm-local.md", "the LLM with local prompts at 64 and 128 robots"),
                   ("llm-realtime.md", "the LLM-NAR graph with realtime and sync fusion timing"),
                   ("ablation/llm_nar-hidden.md", "LLM-NAR with hidden-state Θ, per cell"),
                   ("ablation/llm_nar-dist.md", "LLM-NAR with the 5-way distribution as Θ, per cell"),
                   ("ablation/llm_nar-gate-closed.md", "LLM-NAR with the gates closed, per cell"))


def _ablation_rows(res: Results, sources: Sequence[Source], pairs: set) -> list[list[str]]:
    rows = []
    for src in sources:
        if not res.has(src):
            rows.append([f"{src.label}: {missing_text(src)}"] + ["–"] * 6)
            continue
        recs = on_pairs(res.rows(src), pairs)
        decisions, nar_share, llm_share, _ = fusion_shares(recs)
        cells = sorted({r["cell"] for r in recs})

        def cell_weighted(key: str, recs=recs, cells=cells) -> Optional[float]:
            return mean([mean([r[key] for r in recs if r["cell"] == c]) for c in cells])

        rows.append([src.label, str(len(recs)), pct(cell_weighted("success_rate")),
                     num(cell_weighted("average_step"), 3), pct(mean([bool(r["csr"]) for r in recs])),
                     pct(nar_share), pct(llm_share)])
    return rows


def fusion_ablation_lines(res: Results) -> list[str]:
    """The fusion ablation tables (LLM-NAR's parts on ABLATION_CELLS, common seeds); also bench/fusion_ablation.py's."""
    lines = []
    present = [s for s in FUSION_ABLATION if res.has(s)]
    pairs = common_pairs([res.rows(s) for s in present], ABLATION_CELLS)
    seeds = sorted({s for _, s in pairs})
    lines += [f"On the cells {', '.join(f'`{c}`' for c in ABLATION_CELLS)} and only the {len(pairs)} (cell, seed) "
              f"episodes present in every file (seeds {seed_ranges(seeds)}): the planners differ "
              "only in what they fuse. *Hidden-state Θ* feeds the fusion the LLM's pooled hidden states instead "
              "of the one-hot answer; *5-way distribution Θ* the LLM's probabilities of the five move words "
              "(scored decoding, `fusion-dist.pt`); *gates closed* shuts the cross-attention gates so the fusion "
              "sees the LLM "
              "tokens alone (acting stays shielded). *success* and *average step* are means of the per-cell "
              "means, *CSR* the share of episodes; *fused = NAR* / *fused = LLM*: share of agent decisions "
              "where the fused best action equals the NAR's / the LLM's valid answer.", ""]
    lines += table(["variant", "episodes", "success", "average step", "CSR", "fused = NAR", "fused = LLM"],
                   _ablation_rows(res, FUSION_ABLATION, pairs)) + [""]
    per_cell_rows = []
    for src in FUSION_ABLATION:
        if not res.has(src):
            continue
        recs = on_pairs(res.rows(src), pairs)
        vals = []
        for c in ABLATION_CELLS:
            mine = [r for r in recs if r["cell"] == c]
            vals.append("–" if not mine else f"{pct(mean([r['success_rate'] for r in mine]))} / "
                        f"{num(mean([r['average_step'] for r in mine]), 3)}")
        per_cell_rows.append([src.label] + vals)
    counts = [str(sum(1 for p in pairs if p[0] == c)) for c in ABLATION_CELLS]
    lines += ["Per cell, success / average step on the same episodes:", ""]
    lines += table(["variant"] + list(ABLATION_CELLS), [["episodes"] + counts] + per_cell_rows) + [""]

    return lines


def section_ablations(res: Results, link: str) -> list[str]:
    lines = ["## Ablations", "", "### Fusion (LLM-NAR's parts)", ""] + fusion_ablation_lines(res)
    lines += ["### Acting (GNN-NAR)", ""]
    acting = (NAR, NAR_GREEDY)
    if all(res.has(s) for s in acting):
        pairs = common_pairs([res.rows(s) for s in acting], paper_names())
        rows = []
        for src in acting:
            recs = on_pairs(res.rows(src), pairs)
            rows.append([src.label if src is NAR_GREEDY else "GNN-NAR, shielded acting (default)", str(len(recs)),
                         pct(mean([r["success_rate"] for r in recs])), num(mean([r["average_step"] for r in recs]), 3),
                         pct(mean([bool(r["csr"]) for r in recs]))])
        lines += ["The same network acting greedily (every agent takes its most likely action; conflicting movers "
                  "stay) against the default shielded acting (PIBT-style priority inheritance over the network's "
                  "ranked moves, so the joint action is collision-free; `nar/acting.py`), on the 30 paper cells "
                  f"and the {len(pairs)} episodes in both files.", ""]
        lines += table(["acting", "episodes", "success", "average step", "CSR"], rows) + [""]
    else:
        lines += [f"Not compared: {', '.join(f'`{s.file}`' for s in acting if not res.has(s))} missing.", ""]

    rendered = [(f, what) for f, what in RENDERED_TABLES if (res.root / f).is_file()]
    if rendered:
        lines += ["### Other ablations (rendered tables, not repeated here)", ""]
        lines += [f"- [{what}]({link}/{f})" for f, what in rendered] + [""]
    return lines

