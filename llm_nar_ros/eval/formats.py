"""How the evaluation's Markdown writes numbers and tables: one format per kind of number, shared by
``llm-nar evaluate``'s per-planner reports and docs/RESULTS.md, so the same value reads the same in both."""

from __future__ import annotations

import statistics
from typing import Optional, Sequence

MISSING = "–"  # what every format prints for a value that was not measured


def pct(v: Optional[float], digits: int = 2) -> str:
    """A fraction as a percentage: ``0.5`` -> ``50.00%``."""
    return MISSING if v is None else f"{100 * v:.{digits}f}%"


def num(v: Optional[float], digits: int = 3) -> str:
    """A number at a fixed precision."""
    return MISSING if v is None else f"{v:.{digits}f}"


def mark(ok: Optional[bool]) -> str:
    """A comparison with the paper: pass, miss, or not compared."""
    return MISSING if ok is None else ("pass" if ok else "miss")


def paper_pct(v: Optional[float]) -> str:
    """A fraction as the paper prints percentages (2 decimals, no sign)."""
    return MISSING if v is None else f"{100 * v:.2f}"


def short_ms(v: float) -> str:
    """A time in ms at three significant digits or so: ``1.23``, ``12.3``, ``123``."""
    return f"{v:.2f}" if abs(v) < 10 else f"{v:.1f}" if abs(v) < 100 else f"{v:.0f}"


def _mean_std(values: Sequence[float]) -> tuple[Optional[float], Optional[float]]:
    """Mean and sample standard deviation; None where there are too few values for either."""
    m = float(statistics.mean(values)) if values else None
    return m, float(statistics.stdev(values)) if len(values) > 1 else None


def duration(values_s: Sequence[float]) -> str:
    """mean ± sample std of durations in seconds, in ms below one second."""
    m, s = _mean_std(values_s)
    if m is None:
        return MISSING
    if m < 1.0:
        return f"{short_ms(m * 1e3)} ± {short_ms(s * 1e3)} ms" if s is not None else f"{short_ms(m * 1e3)} ms"
    return f"{m:.2f} ± {s:.2f} s" if s is not None else f"{m:.2f} s"


def ms_stats(values_ms: Sequence[float]) -> str:
    """mean ± sample std of times already in ms, without the unit."""
    m, s = _mean_std(values_ms)
    if m is None:
        return MISSING
    return f"{short_ms(m)} ± {short_ms(s)}" if s is not None else short_ms(m)


def hms(seconds: float) -> str:
    """A total duration: ``42 s``, ``7 min 3 s``, ``1 h 55 min``."""
    t = int(round(seconds))
    if t < 60:
        return f"{t} s"
    if t < 3600:
        return f"{t // 60} min {t % 60} s"
    return f"{t // 3600} h {t % 3600 // 60} min"


def sci(v: int) -> str:
    """An integer as the paper writes step counts: ``5000`` -> ``5 × 10^3``."""
    exp = len(str(v)) - 1
    mant = v / 10 ** exp
    return f"{mant:g} × 10^{exp}"


def seed_ranges(seeds: Sequence[int]) -> str:
    """Sorted seeds as ranges: ``[0, 1, 2, 4]`` -> ``0..2, 4``."""
    parts, start = [], None
    for i, s in enumerate(seeds):
        if start is None:
            start = s
        if i + 1 == len(seeds) or seeds[i + 1] != s + 1:
            parts.append(str(start) if start == s else f"{start}..{s}")
            start = None
    return ", ".join(parts) or "none"


def table(head: Sequence[str], rows: Sequence[Sequence[str]], left: int = 1, align: str = "") -> list[str]:
    """A Markdown table; the first ``left`` columns align left, the rest right, unless ``align`` spells each
    column out (``l`` or ``r``)."""
    align = align or "l" * left + "r" * (len(head) - left)
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" if a == "l" else "---:" for a in align) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines
