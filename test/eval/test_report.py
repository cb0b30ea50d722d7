"""``llm-nar report``: docs/RESULTS.md is what the committed raw results render to, and its numbers are theirs."""

import gzip
import json
import re
import statistics
from pathlib import Path

import pytest

from llm_nar_ros.cli import main
from llm_nar_ros.eval.report import build_report

REPO = Path(__file__).resolve().parents[2]
RESULTS = REPO / "bench" / "results"
RESULTS_MD = REPO / "docs" / "RESULTS.md"


def episodes_of(path: Path) -> list[dict]:
    """Plain reading, independent of the report package: every parseable episode line."""
    opener = gzip.open if path.name.endswith(".gz") else open
    out = []
    with opener(path, "rt") as f:
        for line in f:
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if isinstance(rec, dict) and "cell" in rec and "executed_collisions" in rec:
                out.append(rec)
    return out


def section(md: str, heading: str) -> str:
    """The text from a heading to the next heading of the same or a higher level."""
    level = heading.split(" ")[0]
    start = md.index(heading + "\n")
    rest = md[start + len(heading):]
    m = re.search(rf"\n#{{1,{len(level)}}} ", rest)
    return rest[:m.start()] if m else rest


def row(text: str, prefix: str) -> list[str]:
    line = next(ln for ln in text.splitlines() if ln.startswith(prefix))
    return [c.strip() for c in line.strip().strip("|").split("|")]


@pytest.fixture(scope="module")
def committed_md() -> str:
    if not RESULTS_MD.is_file():
        pytest.fail(f"{RESULTS_MD} is missing: run `llm-nar report`")
    return RESULTS_MD.read_text()


# That the committed raw results render to docs/RESULTS.md and its figures byte for byte is checked where a
# user does it: `llm-nar report` in a fresh clone, then `git status` (test/test_readme_commands.py).


def test_results_md_links_only_figures_that_exist(committed_md):
    for ref in re.findall(r"\]\((figures/[^)]+\.png)\)", committed_md):
        assert (RESULTS_MD.parent / ref).is_file(), f"RESULTS.md links a missing figure {ref}"


def test_numbers_in_results_md_match_the_raw_files(committed_md):
    md = committed_md
    # LLM-NAR's mean success over the 30 cells (the mean of the per-cell means).
    fused = episodes_of(RESULTS / "llm_nar.jsonl")
    cells = sorted({r["cell"] for r in fused})
    assert len(cells) == 30
    per_cell = [statistics.mean(r["success_rate"] for r in fused if r["cell"] == c) for c in cells]
    means = section(md, "## Means over the 30 cells")
    assert row(means, "| **LLM-NAR** (ours")[2] == f"{100 * statistics.mean(per_cell):.2f}%"

    # CBS success in Table I, 20x20 10% obstacles with 10 agents and 8x8 10% with 16 (one CBS time-out there).
    expert = episodes_of(RESULTS / "expert.jsonl")
    table_i = section(md, "## Table I: success rate")
    for heading, cell, column in (("#### 20x20 10% obst.", "20x20-10pct-10a", 4),
                                  ("#### 8x8 10% obst.", "8x8-10pct-16a", 5)):
        want = statistics.mean(r["success_rate"] for r in expert if r["cell"] == cell)
        assert row(section(table_i, heading), "| **CBS")[column] == f"{100 * want:.2f}"

    # Executed collisions over every episode of every file.
    files = sorted(p for p in RESULTS.rglob("*") if p.name.endswith((".jsonl", ".jsonl.gz")))
    recs = [r for p in files for r in episodes_of(p)]
    total = sum(r["executed_collisions"] for r in recs)
    assert f"| **total** | **{len(recs)}** | **{total}** |" in section(md, "## Executed collisions")

    # LLM-NAR's sum-of-costs gap to the CBS optimum, on the episodes both solved.
    optimum = {(r["cell"], r["seed"]): r["cbs_soc"] for r in expert if r["cbs_status"] == "solved"}
    gaps = [(r["soc"] - optimum[(r["cell"], r["seed"])]) / optimum[(r["cell"], r["seed"])]
            for r in fused if r["csr"] and (r["cell"], r["seed"]) in optimum]
    soc = row(section(md, "## Sum-of-costs gap to optimal"), "| LLM-NAR |")
    assert soc[2] == str(len(gaps)) and soc[3] == f"{100 * statistics.mean(gaps):.2f}%"


def _episode(cell: str, side: int, ratio: float, agents: int, seed: int, planner: str, success: float = 1.0,
             soc: int = 12, **extra) -> dict:
    rec = {"cell": cell, "map": "synthetic", "side": side, "ratio": ratio, "agents": agents, "seed": seed,
           "config": {"planner": planner}, "success_rate": success, "average_step": 0.25, "csr": success == 1.0,
           "soc": soc, "makespan": 6, "steps": 6, "t_max": 3 * side, "planner_invalid": 0, "planner_reverted": 0,
           "executed_collisions": 0, "collision_details": [], "planner_ms": {}, "time_source": "act",
           "reset_ms": 0.2, "wall_s": 0.01 + seed / 100, "step_ms": [0.1, 0.3]}
    rec.update(extra)
    return rec


def test_a_small_results_dir_renders_and_names_what_is_missing(tmp_path, capsys):
    res = tmp_path / "results"
    (res / "scale").mkdir(parents=True)
    cells = (("8x8-0pct-2a", 8, 0.0, 2), ("20x20-10pct-10a", 20, 0.1, 10))
    expert = [_episode(c, s, r, n, seed, "expert", cbs_status="solved", cbs_soc=10, cbs_runtime_s=0.001, soc=10)
              for c, s, r, n in cells for seed in (0, 1)]
    nar = [_episode(c, s, r, n, seed, "nar") for c, s, r, n in cells for seed in (0, 1, 2)]
    (res / "expert.jsonl").write_text("".join(json.dumps(e) + "\n" for e in expert))
    torn = "".join(json.dumps(e) + "\n" for e in nar) + '{"cell": "8x8-0pct-2a", "se'
    (res / "nar-shielded.jsonl").write_text(torn)
    (res / "scale" / "pibt.jsonl").write_text(json.dumps(_episode("maze-32-32-2-64a", 32, 0.3, 64, 0, "pibt",
                                                                  success=0.5, map="maze-32-32-2")) + "\n")
    out = tmp_path / "docs" / "RESULTS.md"
    rep = build_report(res, out, tmp_path / "docs" / "figures", label="results")
    md = out.read_text()
    assert rep.markdown == md
    assert (res / "nar-shielded.jsonl").read_text() == torn  # read only, even with a torn last line
    assert "Unreadable lines skipped (a write in progress?): `nar-shielded.jsonl` 1." in md
    for name in ("llm.jsonl", "llm_nar.jsonl", "pibt.jsonl", "nar-greedy.jsonl"):
        assert name in rep.missing and f"not measured: `{name}` missing" in md
    assert "| **GNN-NAR** (ours, 3 ep./cell, 4 cells not run) |" in md  # 8x8 empty: 1 of 5 cells measured
    assert "| maze-32-32-2 | 64 | `pibt` | 1 | 50.00% |" in md
    # Gaps only where CBS ran too: seeds 0 and 1 of the two cells.
    assert row(section(md, "## Sum-of-costs gap to optimal"), "| GNN-NAR |")[2] == "4"
    assert "| **total** | **11** | **0** |" in md
    assert {p.name for p in rep.figures} == {"success-vs-agents.png", "average-step-vs-agents.png",
                                              "trajectories-20x20-10pct-10a.png", "learning-curves.png",
                                              "scale-success.png"}
    assert all(p.stat().st_size > 0 for p in rep.figures)

    # The command: the same Markdown again (deterministic), and a missing directory is a usage error.
    again = tmp_path / "again.md"
    assert main(["report", "--results", str(res), "--out", str(again), "--no-figures"]) == 0
    assert json.loads(capsys.readouterr().out)["missing"] == rep.missing
    assert again.read_text().replace(str(res), "results") == md
    assert main(["report", "--results", str(tmp_path / "nowhere"), "--out", str(again)]) == 2
