"""Reading one results directory for the report: the episode files of ``llm-nar evaluate`` and the other
JSON-lines rows (through ``eval.jsonl``), the training histories, the .md provenance lines (through
``evaluate.provenance``); and the names the report gives each episode file."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from ...core.errors import LlmNarError
from ..evaluate import EvalCell, provenance
from ..jsonl import read_json_lines

DEFAULT_RESULTS = "bench/results"
DEFAULT_OUT = "docs/RESULTS.md"
DEFAULT_FIGURES = "docs/figures"
SCALE_DIR = "scale"

# The paper's Fig. 3 setting: 20x20, 10% obstacles, 10 agents; seed 0 is the episode whose positions are kept.
TRAJECTORY_CELL = EvalCell(20, 0.1, 10)
TRAJECTORY_SEED = 0


class ReportError(LlmNarError):
    """A report that cannot be made as asked (no results directory)."""


@dataclass(frozen=True)
class Source:
    """One episode file of ``llm-nar evaluate`` and the name of its rows in the report."""

    file: str    # relative to the results directory
    label: str


CBS = Source("expert.jsonl", "CBS")
NAR = Source("nar-shielded.jsonl", "GNN-NAR")
PIBT = Source("pibt.jsonl", "PIBT baseline")
LLM = Source("llm.jsonl", "LLM alone (SmolLM2-135M)")
LLM_NAR = Source("llm_nar.jsonl", "LLM-NAR")
NAR_GREEDY = Source("nar-greedy.jsonl", "GNN-NAR, greedy acting")
HIDDEN = Source("ablation/llm_nar-hidden.jsonl", "LLM-NAR, hidden-state Θ")
GATE_CLOSED = Source("ablation/llm_nar-gate-closed.jsonl", "LLM-NAR, gates closed")
DIST = Source("ablation/llm_nar-dist.jsonl", "LLM-NAR, 5-way distribution Θ (scored)")
OURS = (CBS, NAR, PIBT, LLM, LLM_NAR)


@dataclass
class Results:
    """Everything the report reads from one results directory."""

    root: Path
    episodes: dict[str, list[dict]] = field(default_factory=dict)   # episode file (relative) -> records
    other_rows: dict[str, list[dict]] = field(default_factory=dict)  # JSON-lines files without episodes
    unreadable: dict[str, int] = field(default_factory=dict)        # lines that did not parse, per file
    nar_history: list[dict] = field(default_factory=list)
    fusion_history: list[dict] = field(default_factory=list)
    notes: dict[str, dict[str, list[str]]] = field(default_factory=dict)  # episode file -> its .md header lines

    def rows(self, src: Source) -> list[dict]:
        return self.episodes.get(src.file, [])

    def has(self, src: Source) -> bool:
        return src.file in self.episodes

    def file_rows(self, rel: str) -> Optional[list[dict]]:
        """The rows of one JSON-lines file, episodes or not; None where the directory has no such file."""
        return self.episodes.get(rel, self.other_rows.get(rel))

    def scale_files(self) -> list[str]:
        return [f for f in self.episodes if f.startswith(SCALE_DIR + "/")]


@dataclass(frozen=True)
class RecordedCell:
    """A cell known only from its records (the scale suite's maps): what ``evaluate.summarise`` needs."""

    name: str
    map_label: str
    agents: int

    def paper(self) -> tuple[None, None]:
        return None, None


# ---------------------------------------------------------------------------------------------- reading

def _is_episode(rec: dict) -> bool:
    return "cell" in rec and "seed" in rec and "executed_collisions" in rec


def _md_notes(md: Path) -> dict[str, list[str]]:
    """The ``- command:`` and ``- machine:`` lines of an evaluation's rendered .md header (one per run that
    added rows), backticks dropped."""
    return {k: [v.strip().strip("`") for v in vals] for k, vals in provenance(md).items() if vals}


def read_json(path: Path) -> Optional[Any]:
    """A JSON file's content, or None where it is missing or does not parse."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _json_list(path: Path) -> list[dict]:
    data = read_json(path)
    return [r for r in data if isinstance(r, dict)] if isinstance(data, list) else []


def load_results_dir(root: Path) -> Results:
    """Every JSON-lines file under ``root`` (episodes or other rows), the training histories, the .md notes."""
    root = Path(root)
    res = Results(root=root)
    files = sorted(p for p in root.rglob("*")
                   if p.is_file() and (p.name.endswith(".jsonl") or p.name.endswith(".jsonl.gz")))
    for path in files:
        rel = path.relative_to(root).as_posix()
        recs, bad = read_json_lines(path)
        if bad:
            res.unreadable[rel] = bad
        episodes = [r for r in recs if _is_episode(r)]
        if episodes:
            for r in episodes:
                r["seed"] = int(r["seed"])
            res.episodes[rel] = episodes
            if rel.endswith(".jsonl"):
                res.notes[rel] = _md_notes(root / (rel[:-len(".jsonl")] + ".md"))
        else:
            res.other_rows[rel] = recs
    res.nar_history = _json_list(root / "nar-train-history.json")
    res.fusion_history = _json_list(root / "fusion-train-history.json")
    return res


# ---------------------------------------------------------------------------------------------- names

def _cbs_label(res: Results) -> str:
    budgets = sorted({r["config"].get("time_limit_s") for r in res.rows(CBS) if r.get("config")} - {None})
    return CBS.label + (f" ({', '.join(f'{b:g}' for b in budgets)} s budget)" if budgets else "")


def label_of(res: Results, src: Source) -> str:
    """A source's name in the report; CBS's with its time budgets as its rows record them."""
    return _cbs_label(res) if src.file == CBS.file else src.label


def missing_text(src: Source) -> str:
    """What a row of a source without episodes says."""
    return f"not measured: `{src.file}` missing"

