"""``llm-nar evaluate``: results files, resuming, the report against the paper, the CBS reference column."""

import json

import pytest

from llm_nar_ros.cli import main
from llm_nar_ros.eval.evaluate import large_cells, paper_cells, select_cells

CELLS = "8x8-0pct-2a,8x8-10pct-2a"


def evaluate(capsys, out, *extra):
    rc = main(["evaluate", "--episodes", "2", "--cells", CELLS, "--out", str(out), "--no-progress", *extra])
    o, e = capsys.readouterr()
    return rc, o, e


def lines(path):
    return [json.loads(ln) for ln in path.read_text().splitlines()]


def test_cell_sets():
    assert len(paper_cells()) == 30 and len(select_cells("all")) == 32
    assert [c.name for c in large_cells()] == ["random-32-32-10-64a", "random-32-32-10-128a"]
    big = large_cells()[0].instance(0)
    assert big.num_agents == 64 and (big.grid.width, big.grid.height) == (32, 32) and big.t_max == 96
    assert big.starts == large_cells()[0].instance(0).starts  # seeded
    assert [c.name for c in select_cells(CELLS)] == CELLS.split(",")


def test_evaluate_writes_results_and_resumes(capsys, tmp_path, random_checkpoint):
    out = tmp_path / "res"
    nar = ["--planner", "nar", "--checkpoint", str(random_checkpoint), "--acting", "shielded"]
    rc, o, e = evaluate(capsys, out, *nar)
    assert rc == 0, e
    summary = json.loads(o.strip().splitlines()[-1])
    assert summary["ran"] == 4 and summary["executed_collisions"] == 0 and summary["paper_cells"] == 2
    jsonl, md = out / "nar-shielded.jsonl", out / "nar-shielded.md"
    recs = lines(jsonl)
    assert sorted((r["cell"], r["seed"]) for r in recs) == [(c, s) for c in sorted(CELLS.split(",")) for s in (0, 1)]
    assert all(r["executed_collisions"] == 0 and r["config"]["acting"] == "shielded" for r in recs)
    assert all(("positions" in r) == (r["seed"] == 0) for r in recs)
    assert (out / "nar-shielded.png").stat().st_size > 0
    assert (out / "nar-shielded-trajectory.png").stat().st_size > 0
    text = md.read_text()
    assert "llm-nar evaluate --planner nar --checkpoint" in text and "seeds: 0..1" in text
    assert "CPU cores" in text and "| 8x8-0pct-2a | 2 |" in text and "| 100.00% |" in text  # paper's 8x8 2a
    assert "CBS avg step" not in text

    # Second run: nothing new.
    rc, o, e = evaluate(capsys, out, *nar)
    assert rc == 0 and json.loads(o.strip().splitlines()[-1])["ran"] == 0
    assert len(lines(jsonl)) == 4

    # The CBS reference, then the NAR report gains its column.
    rc, o, _ = evaluate(capsys, out, "--planner", "expert", "--time-limit", "5")
    assert rc == 0 and json.loads(o.strip().splitlines()[-1])["ran"] == 4
    ref = lines(out / "expert.jsonl")
    assert all(r["success_rate"] == 1.0 and r["cbs_status"] == "solved" for r in ref)
    assert all(r["average_step"] == pytest.approx(r["cbs_soc"] / (2 * 24)) for r in ref)
    assert "CBS reference" in (out / "expert.md").read_text()
    rc, o, e = evaluate(capsys, out, *nar)          # nothing to measure: nothing written
    assert rc == 0 and json.loads(o.strip().splitlines()[-1])["ran"] == 0 and "nothing to measure" in e
    assert md.read_text() == text
    rc, o, _ = main(["evaluate", "--episodes", "3", "--cells", CELLS, "--out", str(out), "--no-progress", *nar]), \
        *capsys.readouterr()
    assert rc == 0 and json.loads(o.strip().splitlines()[-1])["ran"] == 2
    text = md.read_text()
    assert "CBS avg step" in text and "| 2/2 |" in text and "seeds: 0..2" in text


def test_measuring_nothing_changes_nothing(capsys, tmp_path):
    out = tmp_path / "res"
    assert evaluate(capsys, out, "--planner", "expert")[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    rc, o, e = evaluate(capsys, out, "--planner", "expert")
    assert rc == 0 and "nothing to measure: all 4 episode(s) are already in" in e and "nothing written" in e
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_file_renders_all_its_rows_with_every_command_that_made_them(capsys, tmp_path):
    out = tmp_path / "res"
    one, two = CELLS.split(",")
    assert main(["evaluate", "--planner", "expert", "--episodes", "2", "--cells", one, "--out", str(out),
                 "--no-progress", "--no-plots"]) == 0
    assert main(["evaluate", "--planner", "expert", "--episodes", "1", "--cells", two, "--out", str(out),
                 "--no-progress", "--no-plots", "--note", "second machine"]) == 0
    capsys.readouterr()
    text = (out / "expert.md").read_text()
    assert f"| {one} | 2 |" in text and f"| {two} | 1 |" in text      # the first run's cell is kept
    commands = [ln for ln in text.splitlines() if ln.startswith("- command: ")]
    assert len(commands) == 2 and f"--cells {one}" in commands[0] and f"--cells {two}" in commands[1]
    machines = [ln for ln in text.splitlines() if ln.startswith("- machine: ")]
    assert len(machines) == 2 and machines[1].endswith("; second machine")
    assert "incomplete" in text                                          # 2 seeds of one cell, 1 of the other


def test_the_record_is_written_only_with_record(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)                  # bench/results and out/ of this test's own directory
    (tmp_path / "bench" / "results").mkdir(parents=True)
    base = ["evaluate", "--planner", "expert", "--episodes", "1", "--cells", "8x8-0pct-2a", "--no-progress",
            "--no-plots"]
    assert main(base + ["--out", "bench/results/ablation"]) == 2
    assert "add --record" in capsys.readouterr().err
    assert main(base) == 0 and main(base) == 0   # the default: a fresh directory per run, under out/
    runs = sorted((tmp_path / "out" / "evaluate").iterdir())
    assert len(runs) == 2 and all((r / "expert.jsonl").is_file() for r in runs)
    assert not any((tmp_path / "bench" / "results").iterdir())
    assert main(base + ["--record"]) == 0
    assert "results: bench/results/" in capsys.readouterr().err
    text = (tmp_path / "bench" / "results" / "expert.md").read_text()
    assert "--out bench/results --record" in text


def test_torn_line_is_dropped_and_rerun(capsys, tmp_path):
    out = tmp_path / "res"
    assert evaluate(capsys, out, "--planner", "expert", "--no-plots")[0] == 0
    path = out / "expert.jsonl"
    good = path.read_text().splitlines()
    path.write_text("\n".join(good[:-1]) + "\n" + good[-1][:40])  # interrupted in the middle of a line
    rc, o, e = evaluate(capsys, out, "--planner", "expert", "--no-plots")
    assert rc == 0 and "dropping 1 unreadable line" in e
    assert json.loads(o.strip().splitlines()[-1])["ran"] == 1 and len(lines(path)) == 4


def test_other_configuration_is_refused(capsys, tmp_path, random_checkpoint):
    import torch

    from llm_nar_ros.nar.checkpoint import save_checkpoint
    from llm_nar_ros.nar.model import GnnNar, NarConfig

    out = tmp_path / "res"
    assert evaluate(capsys, out, "--checkpoint", str(random_checkpoint), "--no-plots")[0] == 0
    torch.manual_seed(1)
    other = save_checkpoint(tmp_path / "other.pt", GnnNar(NarConfig()))
    rc, o, e = evaluate(capsys, out, "--checkpoint", str(other), "--no-plots")
    assert rc == 2 and o == "" and "error:" in e and "nar-shielded.jsonl" in e and "another configuration" in e


def test_bad_input_exits_2(capsys, tmp_path):
    rc, _, e = evaluate(capsys, tmp_path, "--checkpoint", str(tmp_path / "missing.pt"))
    assert rc == 2 and f"{tmp_path / 'missing.pt'}" in e and "no such checkpoint" in e
    rc = main(["evaluate", "--cells", "9x9-0pct-2a", "--out", str(tmp_path), "--planner", "expert"])
    assert rc == 2 and "unknown cell" in capsys.readouterr().err


def test_evaluate_llm_over_http_reports_invalid_answers_and_resets(tmp_path, chat_server, capsys):
    from llm_nar_ros.cli import main

    for _ in range(200):
        chat_server.push_completion("Agent 1: up\nAgent 2: sideways")
    rc = main(["evaluate", "--planner", "llm", "--backend", "http", "--base-url", chat_server.url, "--model", "m",
               "--cells", "8x8-0pct-2a", "--episodes", "2", "--out", str(tmp_path), "--no-progress", "--no-plots"])
    assert rc == 0
    md = (tmp_path / "llm.md").read_text()
    assert "invalid answers" in md and "resets / episode" in md and "the LLM alone (http backend: m)" in md
    rows = [json.loads(x) for x in (tmp_path / "llm.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and rows[0]["llm"]["answers"] > 0 and rows[0]["config"]["backend"] == "http"


def test_workers_share_one_llm_server_over_http(tmp_path, chat_server, capsys):
    """--workers 2 with the HTTP backend: each worker process asks the one server (real HTTP on loopback)."""
    from llm_nar_ros.cli import main

    for _ in range(400):
        chat_server.push_completion("Agent 1: up\nAgent 2: right")
    rc = main(["evaluate", "--planner", "llm", "--backend", "http", "--base-url", chat_server.url, "--model", "m",
               "--cells", "8x8-0pct-2a,8x8-10pct-2a", "--episodes", "2", "--out", str(tmp_path), "--no-progress",
               "--no-plots", "--workers", "2"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "a local cluster of 2 worker processes" in err
    rows = [json.loads(x) for x in (tmp_path / "llm.jsonl").read_text().splitlines()]
    assert len(rows) == 4 and all(r["llm"]["answers"] > 0 and r["config"]["backend"] == "http" for r in rows)
    # every request came from these episodes: one answer per agent, two agents per request
    assert 2 * len(chat_server.requests) == sum(r["llm"]["answers"] for r in rows)


def test_evaluate_llm_nar_over_http_with_a_gate_closed_ablation(tmp_path, chat_server, capsys):
    import torch

    from llm_nar_ros.cli import main
    from llm_nar_ros.fusion.checkpoint import save_fusion
    from llm_nar_ros.fusion.model import FusionConfig, FusionNet

    torch.manual_seed(0)
    fusion = save_fusion(tmp_path / "fusion.pt", FusionNet(FusionConfig(theta_dim=6, nar_dim=128, d_model=32)))
    for _ in range(400):
        chat_server.push_completion("Agent 1: up\nAgent 2: left")
    base = ["evaluate", "--planner", "llm_nar", "--fusion-checkpoint", str(fusion), "--backend", "http",
            "--base-url", chat_server.url, "--model", "m", "--cells", "8x8-0pct-2a", "--episodes", "2",
            "--out", str(tmp_path), "--no-progress", "--no-plots"]
    assert main(base) == 0
    assert main(base + ["--close-gates", "--tag", "gate-closed"]) == 0
    md = (tmp_path / "llm_nar.md").read_text()
    assert "LLM-NAR (fusion" in md and "NAR-only steps" in md and "--planner llm_nar" in md
    rows = [json.loads(x) for x in (tmp_path / "llm_nar.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and rows[0]["fusion"]["decisions"] > 0 and rows[0]["executed_collisions"] == 0
    closed = [json.loads(x) for x in (tmp_path / "llm_nar-gate-closed.jsonl").read_text().splitlines()]
    assert closed[0]["config"]["close_gates"] is True and rows[0]["config"]["close_gates"] is False


def test_scale_cells_come_from_the_packaged_movingai_maps():
    from llm_nar_ros.eval.evaluate import SCALE_AGENTS, SCALE_MAPS, scale_cells

    cells = scale_cells()
    assert len(cells) == len(SCALE_MAPS) * len(SCALE_AGENTS) == 12
    by_name = {c.name: c for c in cells}
    wh = by_name["warehouse-10-20-10-2-1-256a"]
    inst = wh.instance(3)
    assert (inst.grid.width, inst.grid.height, inst.num_agents, inst.t_max) == (161, 63, 256, 483)
    assert inst.starts == wh.instance(3).starts and inst.starts != wh.instance(4).starts   # seeded
    assert 0.3 < by_name["maze-32-32-2-32a"].ratio < 0.4 and by_name["random-32-32-10-64a"].ratio == 0.1
    assert [c.name for c in select_cells("maze-32-32-2-128a,8x8-0pct-2a")] == ["maze-32-32-2-128a", "8x8-0pct-2a"]


def test_suite_runs_every_planner_resumably(tmp_path, chat_server, capsys, monkeypatch):
    from llm_nar_ros.commands import evaluate as commands

    # The paper suite shrunk to two cells; the LLM planner talks to the test's chat server (a test double
    # for an OpenAI-compatible server).
    monkeypatch.setitem(commands.SUITES, "paper", {**commands.SUITES["paper"], "planners": ("cbs", "pibt"),
                                                   "llm_planners": ("llm",), "cells": CELLS, "llm_cells": CELLS,
                                                   "episodes": 2})
    for _ in range(400):
        chat_server.push_completion("Agent 1: up\nAgent 2: left")
    argv = ["evaluate", "--suite", "paper", "--llm-episodes", "2", "--backend", "http", "--base-url",
            chat_server.url, "--model", "m", "--out", str(tmp_path), "--no-progress", "--no-plots"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["suite"] == "paper" and [p["name"] for p in summary["planners"]] == ["expert", "pibt", "llm"]
    for name in ("expert", "pibt", "llm"):
        recs = lines(tmp_path / f"{name}.jsonl")
        assert sorted((r["cell"], r["seed"]) for r in recs) == sorted((c, s) for c in CELLS.split(",") for s in (0, 1))
    assert lines(tmp_path / "expert.jsonl")[0]["config"]["time_limit_s"] == 10.0
    assert main(argv) == 0   # resumed: nothing left to run
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert all(p["ran"] == 0 for p in summary["planners"])
    assert main(["evaluate", "--suite", "paper", "--planner", "nar", "--out", str(tmp_path)]) == 2
    assert "drop --planner" in capsys.readouterr().err


def test_lacam_and_lacam_nar_plan_once_and_record_their_search(capsys, tmp_path, random_checkpoint):
    out = tmp_path / "res"
    rc, o, e = evaluate(capsys, out, "--planner", "lacam", "--time-limit", "0.5")
    assert rc == 0, e
    recs = lines(out / "lacam.jsonl")
    assert len(recs) == 4 and all(r["search_status"] == "solved" and r["csr"] for r in recs)
    assert all(0 < r["first_solution_s"] <= r["search_runtime_s"] and r["horizon"] == "paper" for r in recs)
    assert recs[0]["config"] == {"planner": "lacam", "time_limit_s": 0.5}     # the paper's horizon: not stamped
    md = (out / "lacam.md").read_text()
    assert "LaCAM* (0.5 s budget" in md and "| 8x8-0pct-2a | 2 |" in md and "first solution s p50" in md
    assert "--time-limit 0.5" in md
    rc, o, e = evaluate(capsys, out, "--planner", "lacam_nar", "--time-limit", "0.5", "--checkpoint",
                        str(random_checkpoint))
    assert rc == 0, e
    recs = lines(out / "lacam_nar.jsonl")
    assert all(r["search_status"] == "solved" and r["csr"] for r in recs)   # complete whatever the guide
    assert recs[0]["config"]["checkpoint_sha256"] and recs[0]["config"]["planner"] == "lacam_nar"
    assert recs[0]["config"]["guide_share"] == 0.2                          # the default share, stamped
    # Another share is another configuration: refused in the same file, fine under its own tag.
    rc, o, e = evaluate(capsys, out, "--planner", "lacam_nar", "--time-limit", "0.5", "--checkpoint",
                        str(random_checkpoint), "--guide-share", "1")
    assert rc == 2 and "another configuration" in e
    rc, o, e = evaluate(capsys, out, "--planner", "lacam_nar", "--time-limit", "0.5", "--checkpoint",
                        str(random_checkpoint), "--guide-share", "1", "--tag", "full-guide")
    assert rc == 0, e
    assert lines(out / "lacam_nar-full-guide.jsonl")[0]["config"]["guide_share"] == 1.0
    assert "--guide-share 1" in (out / "lacam_nar-full-guide.md").read_text()


def test_the_instance_horizon_is_recorded_and_stamped(capsys, tmp_path):
    out = tmp_path / "res"
    rc, o, e = evaluate(capsys, out, "--planner", "pibt", "--horizon", "instance")
    assert rc == 0, e
    recs = lines(out / "pibt.jsonl")
    cells = {c.name: c for c in select_cells(CELLS)}
    for r in recs:
        inst = cells[r["cell"]].instance(r["seed"])
        assert r["horizon"] == "instance" and r["t_max"] == max(24, 4 * max(inst.shortest_path_lengths()))
    assert recs[0]["config"]["horizon"] == "instance"
    # resuming the same file under the paper's horizon would mix two limits: refused
    rc, o, e = evaluate(capsys, out, "--planner", "pibt")
    assert rc == 2 and "another configuration" in e
    rc, o, e = evaluate(capsys, tmp_path / "fixed", "--planner", "pibt", "--horizon", "40")
    assert rc == 0 and all(r["t_max"] == 40 and r["horizon"] == "40" for r in lines(tmp_path / "fixed" / "pibt.jsonl"))
    rc, o, e = evaluate(capsys, tmp_path / "bad", "--planner", "pibt", "--horizon", "soon")
    assert rc == 2 and "--horizon" in e


def test_maze_needs_more_than_the_papers_horizon():
    from llm_nar_ros.eval.evaluate import horizon_rule

    maze = select_cells("maze-32-32-2-32a")[0]
    inst = maze.instance(0)
    assert horizon_rule(maze, "auto") == "instance" and horizon_rule(select_cells("8x8-0pct-2a")[0], "auto") == "paper"
    assert max(inst.shortest_path_lengths()) > inst.t_max == 96          # no plan reaches every goal by step 96
    assert inst.horizon() == 4 * max(inst.shortest_path_lengths())


def test_workers_give_the_same_episodes_and_resume(capsys, tmp_path):
    rc, o, e = evaluate(capsys, tmp_path / "one", "--planner", "pibt")
    assert rc == 0, e
    rc, o, e = evaluate(capsys, tmp_path / "two", "--planner", "pibt", "--workers", "2")
    assert rc == 0, e
    key = lambda r: (r["cell"], r["seed"])                                            # noqa: E731
    one = sorted(lines(tmp_path / "one" / "pibt.jsonl"), key=key)
    two = sorted(lines(tmp_path / "two" / "pibt.jsonl"), key=key)
    assert [(key(r), r["soc"], r["positions"] if "positions" in r else None) for r in one] == \
        [(key(r), r["soc"], r["positions"] if "positions" in r else None) for r in two]
    assert "--workers 2" in (tmp_path / "two" / "pibt.md").read_text()
    rc, o, e = evaluate(capsys, tmp_path / "two", "--planner", "pibt", "--workers", "2")
    assert rc == 0 and json.loads(o.strip().splitlines()[-1])["ran"] == 0


@pytest.mark.slow
def test_the_llm_planner_runs_on_workers_each_with_its_own_model(capsys, tmp_path):
    """--workers 2 with the embedded LLM: each worker builds the planner from the options once; the episodes are
    the serial run's."""
    def run(out, *extra):
        rc = main(["evaluate", "--planner", "llm", "--episodes", "2", "--cells", "8x8-0pct-2a", "--out", str(out),
                   "--no-progress", "--no-plots", *extra])
        o, e = capsys.readouterr()
        assert rc == 0, e
        return sorted(lines(out / "llm.jsonl"), key=lambda r: r["seed"]), e

    serial, _ = run(tmp_path / "one")
    spread, err = run(tmp_path / "two", "--workers", "2")
    assert "a local cluster of 2 worker processes" in err
    decided = lambda rs: [(r["seed"], r["soc"], r["steps"], r.get("positions"), r["config"]) for r in rs]  # noqa: E731
    assert decided(serial) == decided(spread)


def test_fleet_cells_put_512_and_1000_robots_on_the_larger_maps():
    from llm_nar_ros.eval.evaluate import fleet_cells

    names = [c.name for c in fleet_cells()]
    assert names == ["random-64-64-10-512a", "random-64-64-10-1000a", "den312d-512a", "den312d-1000a",
                     "room-32-32-4-512a"]
    big = select_cells("den312d-1000a")[0].instance(0)
    assert big.num_agents == 1000 and (big.grid.width, big.grid.height) == (65, 81)
    assert len(set(big.starts)) == len(set(big.goals)) == 1000


def test_the_report_shows_every_command_that_made_a_file(capsys, tmp_path):
    from llm_nar_ros.eval.report import load_results_dir

    out = tmp_path / "res"
    one, two = CELLS.split(",")
    for cell in (one, two):
        assert main(["evaluate", "--planner", "expert", "--episodes", "1", "--cells", cell, "--out", str(out),
                     "--no-progress", "--no-plots"]) == 0
    capsys.readouterr()
    commands = load_results_dir(out).notes["expert.jsonl"]["command"]
    assert len(commands) == 2 and f"--cells {one}" in commands[0] and f"--cells {two}" in commands[1]


def test_evaluate_with_tpg_and_delays_keeps_its_own_results_and_resumes(capsys, tmp_path):
    cells = "16x16-10pct-8a"
    base = ["evaluate", "--planner", "expert", "--episodes", "2", "--cells", cells, "--out", str(tmp_path),
            "--no-progress", "--no-plots"]
    assert main(base) == 0
    today = lines(tmp_path / "expert.jsonl")
    assert all(r["execution"] == "lockstep" and r["delays"] == "0" and "ticks" not in r for r in today)
    assert main(base + ["--execution", "lockstep"]) == 0   # the defaults spelt out: the same file, nothing to run
    assert "nothing to measure" in capsys.readouterr().err
    assert main(base + ["--execution", "tpg", "--delays", "0.05,2,6"]) == 0
    err = capsys.readouterr().err
    assert "seed 0..1, execution tpg, delays 0.05,2,6" in err
    rows = lines(tmp_path / "expert-tpg-delays-0.05-2-6.jsonl")
    assert [r["seed"] for r in rows] == [0, 1]
    for r in rows:
        assert (r["execution"], r["delays"], r["config"]["execution"], r["config"]["window"]) == \
            ("tpg", "0.05,2,6", "tpg", 16)
        assert r["executed_collisions"] == 0 and r["csr"] and r["ticks"] == r["steps"] and r["holds"] >= 0
    assert main(base + ["--execution", "tpg", "--delays", "0.05,2,6"]) == 0
    assert "nothing to measure" in capsys.readouterr().err
