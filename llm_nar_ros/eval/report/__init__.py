"""``llm-nar report``: docs/RESULTS.md and its figures, rendered from the committed raw results.

Nothing is measured here. Every number of ours in the Markdown is computed from the episode files of
``llm-nar evaluate`` (one JSON line per episode), the training histories and the CBS benchmark rows under the
results directory; the paper's numbers come from ``paper.py`` and are marked as quoted; the few facts the raw
files do not hold (data-generation wall times, batches per epoch) are quoted from the README that records
them, with that README named. The text holds no time stamp and no probe of the machine running the report,
so the same inputs give the same bytes.

Files that are still being written are read as they are: planners are compared side by side only on the
(cell, seed) episodes present in every file of the comparison, and each number says how many episodes it is
over.

The modules: ``results`` reads the directory, ``stats`` computes, ``sections``, ``scale``, ``llm_leg``,
``ablations`` and ``disagreements`` write the Markdown, ``figures`` draws, ``build`` puts it together. The
command line is ``commands/report.py``.
"""

from .ablations import ABLATION_CELLS, fusion_ablation_lines
from .build import Report, build_report, render_markdown
from .results import DEFAULT_FIGURES, DEFAULT_OUT, DEFAULT_RESULTS, ReportError, Results, load_results_dir

__all__ = ["ABLATION_CELLS", "DEFAULT_FIGURES", "DEFAULT_OUT", "DEFAULT_RESULTS", "Report", "ReportError", "Results",
           "build_report", "fusion_ablation_lines", "load_results_dir", "render_markdown"]
