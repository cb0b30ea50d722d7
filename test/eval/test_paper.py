"""The paper's Tables I and II as data: spot checks, and every value against the .tex where it is at hand."""

import re
from pathlib import Path

import pytest

from llm_nar_ros.core.instance import PAPER_AGENTS, PAPER_MAPS
from llm_nar_ros.eval.paper import (AVERAGE_STEP, METHODS, PAPER_CELLS, SUCCESS_RATE, paper_average_step,
                                    paper_success_rate)

TEX = Path(__file__).resolve().parents[3] / "shared" / "paper" / "llm_nar.tex"


def test_spot_checks():
    assert paper_success_rate(20, 0.0, 10) == 0.80
    assert paper_average_step(20, 0.0, 10) == 0.54
    assert paper_success_rate(8, 0.0, 16) == 0.6719
    assert paper_average_step(8, 0.1, 16) == 0.62
    assert paper_success_rate(20, 0.1, 16) == 0.5913 and paper_average_step(20, 0.1, 16) == 0.71
    assert paper_success_rate(28, 0.0, 2, "Qwen2") == 0.375
    assert paper_average_step(16, 0.1, 10, "GPT-3.5-turbo") == 0.78
    assert paper_success_rate(8, 0.1, 2, "Gemma2") == 0.756  # as printed (75.60%)
    assert paper_success_rate(32, 0.1, 64) is None and paper_average_step(8, 0.0, 3) is None


def test_every_method_has_every_cell():
    assert PAPER_CELLS == tuple((s, r, n) for s, r in PAPER_MAPS for n in PAPER_AGENTS)
    for table in (SUCCESS_RATE, AVERAGE_STEP):
        assert tuple(table) == METHODS
        for m in METHODS:
            assert set(table[m]) == set(PAPER_CELLS)
            assert all(0.0 <= v <= 1.0 for v in table[m].values())


def _parse(tex: str, label: str) -> dict:
    i = tex.index(r"\label{%s}" % label)
    body = tex[i:tex.index(r"\end{tabular}", i)]
    rows: dict = {}
    for line in body.splitlines():
        m = re.match(r"\s*(Qwen2|Gemma2|LLaMA3|GPT-3.5-turbo|LLM-NAR)\s*&(.*)", line)
        if not m:
            continue
        vals = []
        for c in m.group(2).split("&"):
            c = re.sub(r"\\hspace\{[^}]*\}|\\textbf|\\midrule|\\bottomrule|\\\\", "", c)
            vals.append(float(c.replace("{", "").replace("}", "").replace("\\%", "").strip()))
        rows.setdefault(m.group(1), []).extend(vals)
    return rows


def test_matches_the_tex_exactly():
    if not TEX.is_file():
        pytest.skip(f"{TEX} is not here")
    tex = TEX.read_text()
    sr, avg = _parse(tex, "success rate"), _parse(tex, "average step")
    for m in METHODS:
        assert len(sr[m]) == 30 and len(avg[m]) == 30
        for cell, s, a in zip(PAPER_CELLS, sr[m], avg[m]):
            assert SUCCESS_RATE[m][cell] == round(s / 100, 6), (m, cell)
            assert AVERAGE_STEP[m][cell] == a, (m, cell)
