"""The report's figure files: matplotlib without a display, and PNGs whose bytes depend on the data only."""

from __future__ import annotations

from pathlib import Path

FIGURE_DPI = 100


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, out: Path) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    # No Software/date metadata: the same data gives the same bytes.
    fig.savefig(out, dpi=FIGURE_DPI, metadata={"Software": None})
    pyplot().close(fig)
    return out
