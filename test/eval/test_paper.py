"""The paper's Tables I to IV as data (``llm_nar_ros/eval/paper_figures.json``, read by ``eval/paper.py``): spot
checks and the file's citation in every run; every value against the paper's LaTeX source, which the
repository does not hold, in the opt-in ``paper_source`` test (``python -m pytest -m paper_source``)."""

import hashlib
import re
from pathlib import Path

import pytest

from llm_nar_ros.core.instance import PAPER_AGENTS, PAPER_MAPS
from llm_nar_ros.eval.paper import (AVERAGE_STEP, CITATION, FIGURES, METHODS, PAPER_CELLS, RUNNING_TIME_S,
                                    SUCCESS_RATE, TRAINING_STEPS, paper_average_step, paper_success_rate)

REPO = Path(__file__).resolve().parents[2]
# Where the paper's source may lie: beside the checkout (../shared/paper), or in this machine's shared folder.
TEX_PLACES = (REPO.parent / "shared" / "paper" / "llm_nar.tex", Path("/work/shared/paper/llm_nar.tex"))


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
    assert TRAINING_STEPS == {"LLM-NAR": 5_000, "PRIMAL": 300_000, "DHC": 300_000, "SCRIMP": 300_000}
    assert RUNNING_TIME_S["LLM-NAR"][16] == (2.0, 0.6) and RUNNING_TIME_S["CBS"][8] == (9.3, 3.6)


def test_every_method_has_every_cell():
    assert PAPER_CELLS == tuple((s, r, n) for s, r in PAPER_MAPS for n in PAPER_AGENTS)
    for table in (SUCCESS_RATE, AVERAGE_STEP):
        assert tuple(table) == METHODS
        for m in METHODS:
            assert set(table[m]) == set(PAPER_CELLS)
            assert all(0.0 <= v <= 1.0 for v in table[m].values())
    assert sorted(RUNNING_TIME_S) == ["CBS", "LLM-NAR"]
    assert all(sorted(times) == [4, 8, 16] for times in RUNNING_TIME_S.values())


def test_the_figures_name_the_paper_and_where_each_table_is():
    assert CITATION.startswith("Feng et al., \"Neural Algorithmic Reasoners informed Large Language Model")
    assert CITATION.endswith("arXiv:2508.17971")
    assert re.search(r"sha256 [0-9a-f]{64}", FIGURES["paper"]["source"])
    for key, table, label in (("success_rate_percent", "Table I,", "success rate"),
                              ("average_step", "Table II,", "average step"),
                              ("training_steps", "Table III,", "tab:training_steps"),
                              ("running_time_s", "Table IV,", "tab:running_time_20x20")):
        where = FIGURES[key]["where"]
        assert where.startswith(table) and f"\\label{{{label}}}" in where and "Section V-" in where, key


def _rows(tex: str, label: str) -> dict:
    """Tables I and II: method -> its 30 values, as printed (percent signs and bold dropped)."""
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


def _tabular(tex: str, label: str) -> str:
    body = tex[tex.index(r"\label{%s}" % label):]
    return body[:body.index(r"\end{tabular}")]


@pytest.mark.paper_source
def test_the_figures_match_the_paper_source():
    tex_path = next((p for p in TEX_PLACES if p.is_file()), None)
    if tex_path is None:
        pytest.fail("the paper's LaTeX source (llm_nar.tex) is in none of " + ", ".join(map(str, TEX_PLACES))
                    + ": put it there to compare, or leave -m paper_source out (the default)")
    raw = tex_path.read_bytes()
    assert f"sha256 {hashlib.sha256(raw).hexdigest()}" in FIGURES["paper"]["source"], (
        f"{tex_path} is not the source paper_figures.json names: copy its figures again and update the sha256")
    tex = raw.decode()
    # Tables I and II, every cell of every method.
    sr, avg = _rows(tex, "success rate"), _rows(tex, "average step")
    assert tuple(sr) == tuple(avg) == METHODS
    for m in METHODS:
        assert len(sr[m]) == 30 and len(avg[m]) == 30
        for cell, s, a in zip(PAPER_CELLS, sr[m], avg[m]):
            assert SUCCESS_RATE[m][cell] == round(s / 100, 6), (m, cell)
            assert AVERAGE_STEP[m][cell] == a, (m, cell)
    # Table III: the methods in the header, the steps as printed (5 x 10^3 ...).
    body = _tabular(tex, "tab:training_steps")
    heads = re.findall(r"\\textbf\{([^}]*)\}", body)[1:5]
    values = re.findall(r"\$(\d+) \\times 10\^(\d+)\$", body)
    assert heads == list(TRAINING_STEPS)
    assert [int(m) * 10 ** int(e) for m, e in values] == list(TRAINING_STEPS.values())
    # Table IV: agents, then mean +- std of LLM-NAR and of CBS.
    rows = re.findall(r"(\d+)\s*& \$([\d.]+) \\pm ([\d.]+)\$\s*& \$([\d.]+) \\pm ([\d.]+)\$",
                      _tabular(tex, "tab:running_time_20x20"))
    assert [int(n) for n, *_ in rows] == [4, 8, 16]
    for n, a, sa, b, sb in rows:
        assert RUNNING_TIME_S["LLM-NAR"][int(n)] == (float(a), float(sa))
        assert RUNNING_TIME_S["CBS"][int(n)] == (float(b), float(sb))
