"""The report's numbers: per-cell summaries over every seed, the episodes shared by several files, means,
sum-of-costs gaps and fusion shares; and the sets of paper cells the tables run over."""

from __future__ import annotations

import statistics
from typing import Iterable, Optional, Sequence

from ...core.instance import PAPER_AGENTS, PAPER_MAPS
from ..evaluate import EvalCell, paper_cells, summarise
from ..paper import RUNNING_TIME_AGENTS

EVERY_SEED = 1 << 30  # summarise() keeps seeds below its bound: this keeps them all


def per_cell(records: Sequence[dict], cells: Sequence) -> dict[str, dict]:
    """``evaluate.summarise`` over every seed, keyed by cell name."""
    return {row["cell"]: row for row in summarise(records, cells, EVERY_SEED)}


def common_pairs(groups: Iterable[Sequence[dict]], cells: Optional[Iterable[str]] = None) -> set[tuple[str, int]]:
    """The (cell, seed) episodes present in every group (restricted to ``cells`` when given)."""
    pairs: Optional[set] = None
    for recs in groups:
        have = {(r["cell"], r["seed"]) for r in recs}
        pairs = have if pairs is None else pairs & have
    pairs = pairs or set()
    if cells is not None:
        keep = set(cells)
        pairs = {p for p in pairs if p[0] in keep}
    return pairs


def on_pairs(records: Sequence[dict], pairs: set) -> list[dict]:
    """The records of the (cell, seed) episodes in ``pairs``."""
    return [r for r in records if (r["cell"], r["seed"]) in pairs]


def mean(values: Sequence[float]) -> Optional[float]:
    """The mean, None of no values."""
    return float(statistics.mean(values)) if values else None


def cell_mean(rows: dict[str, dict], key: str, cells: Sequence) -> Optional[float]:
    """Mean over the cells of the per-cell means (every cell weighs the same, as in the paper's tables)."""
    vals = [rows[c.name][key] for c in cells if c.name in rows and rows[c.name][key] is not None]
    return mean(vals)


def soc_gaps(records: Sequence[dict], cbs: dict[tuple[str, int], dict]) -> dict[tuple[str, int], float]:
    """(soc - optimum) / optimum of every episode that the planner (all agents on goal) and CBS solved."""
    gaps = {}
    for r in records:
        ref = cbs.get((r["cell"], r["seed"]))
        if r.get("csr") and ref is not None and ref.get("cbs_status") == "solved" and ref.get("cbs_soc"):
            gaps[(r["cell"], r["seed"])] = (r["soc"] - ref["cbs_soc"]) / ref["cbs_soc"]
    return gaps


def fusion_shares(records: Sequence[dict]) -> tuple[int, Optional[float], Optional[float], int]:
    """(agent decisions, share where the fused action = the NAR's, = the LLM's valid answer, NAR-only steps)."""
    fus = [r["fusion"] for r in records if r.get("fusion")]
    decisions = sum(f["decisions"] for f in fus)
    if not decisions:
        return 0, None, None, sum(f["nar_only_steps"] for f in fus)
    return (decisions, sum(f["agree_nar"] for f in fus) / decisions, sum(f["agree_llm"] for f in fus) / decisions,
            sum(f["nar_only_steps"] for f in fus))


def episode_counts(rows: dict[str, dict], cells: Sequence) -> list[int]:
    """Episodes per cell of ``per_cell`` rows, 0 for a cell without any."""
    return [rows[c.name]["episodes"] if c.name in rows else 0 for c in cells]


def episodes_label(counts: Sequence[int]) -> str:
    """Episode counts per cell in words: ``5 ep./cell``, ``5–50 ep./cell, 2 cells not run``."""
    have = sorted({n for n in counts if n})
    if not have:
        return "no episodes"
    text = f"{have[0]} ep./cell" if len(have) == 1 else f"{have[0]}–{have[-1]} ep./cell"
    missing = sum(1 for n in counts if not n)
    return text + (f", {missing} cells not run" if missing else "")


# ---------------------------------------------------------------------------------------------- cell sets

def paper_names() -> set[str]:
    """The names of the paper's 30 cells."""
    return {c.name for c in paper_cells()}


def map_groups() -> list[tuple[str, list[tuple[int, float]]]]:
    """The paper's maps as its tables group them: empty maps, then by obstacle share."""
    groups: dict[str, list] = {}
    for side, ratio in PAPER_MAPS:
        groups.setdefault("Empty maps" if ratio == 0 else f"{round(ratio * 100)}% obstacles", []).append((side, ratio))
    return list(groups.items())


def map_label(side: int, ratio: float) -> str:
    """A paper map's name, as its cells print it."""
    return EvalCell(side, ratio, PAPER_AGENTS[0]).map_label


def runtime_cells() -> list[EvalCell]:
    """The cells of the paper's Table IV: both 20x20 maps at its agent counts."""
    return [EvalCell(20, ratio, n) for ratio in (0.0, 0.1) for n in RUNNING_TIME_AGENTS]
