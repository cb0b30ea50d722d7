"""The whole report: docs/RESULTS.md assembled from its sections in order, written with its figures."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from .ablations import section_ablations
from .disagreements import section_disagreements
from .execution import section_execution
from .figures import make_figures
from .lifelong import section_lifelong
from .llm_leg import section_llm_leg
from .results import GATE_CLOSED, HIDDEN, NAR_GREEDY, OURS, ReportError, Results, load_results_dir
from .scale import section_scale
from .tuned_llm import section_tuned_llm
from .sections import (section_collisions, section_csr, section_faults, section_header, section_means,
                       section_runtime, section_soc_gap, section_tables_i_ii, section_training,
                       section_trajectories)


@dataclass
class Report:
    """What ``build_report`` wrote."""

    markdown: str
    out_md: Path
    figures: list[Path]
    missing: list[str]   # planner files the report has rows for but found no episodes in


def render_markdown(res: Results, label: str, link: str) -> str:
    """The whole RESULTS.md. ``label``: the results directory as named in the text; ``link``: it relative to
    the Markdown file (for links to the rendered tables)."""
    lines = section_header(res, label)
    lines += section_tables_i_ii(res)
    lines += section_means(res)
    lines += section_runtime(res)
    lines += section_training(res)
    lines += section_csr(res)
    lines += section_soc_gap(res)
    lines += section_scale(res, label, link)
    lines += section_llm_leg(res)
    lines += section_tuned_llm(res, link)
    lines += section_ablations(res, link)
    lines += section_collisions(res)
    lines += section_faults(res)
    lines += section_lifelong(res)
    lines += section_execution(res)
    lines += section_trajectories()
    lines += section_disagreements(res)
    return "\n".join(lines).rstrip("\n") + "\n"


def build_report(results_dir: str | Path, out_md: str | Path, figures_dir: str | Path, figures: bool = True,
                 label: Optional[str] = None, link: Optional[str] = None) -> Report:
    """Read ``results_dir``, write ``out_md`` and (unless ``figures`` is False) the PNGs into ``figures_dir``.

    ``label`` names the results directory in the text (default: as given); ``link`` is the results directory
    relative to ``out_md``'s folder (default: computed). Figures are referenced as ``figures/<name>.png``, so
    ``figures_dir`` is expected to be the ``figures`` folder beside ``out_md``."""
    results_dir, out_md = Path(results_dir), Path(out_md)
    if not results_dir.is_dir():
        raise ReportError(f"--results: no directory {results_dir}")
    res = load_results_dir(results_dir)
    label = label if label is not None else results_dir.as_posix().rstrip("/")
    if link is None:
        link = Path(os.path.relpath(results_dir.resolve(), out_md.parent.resolve())).as_posix()
    text = render_markdown(res, label, link)
    out_md.parent.mkdir(parents=True, exist_ok=True)
    out_md.write_text(text)
    made = make_figures(res, Path(figures_dir)) if figures else []
    missing = [s.file for s in OURS + (NAR_GREEDY, HIDDEN, GATE_CLOSED) if not res.has(s)]
    return Report(markdown=text, out_md=out_md, figures=made, missing=missing)

