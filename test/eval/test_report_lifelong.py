"""The report's Lifelong section: our POGEMA means beside the published figures of the SAME episodes."""

import json
import shutil
from pathlib import Path

from llm_nar_ros.eval.report.lifelong import plot_lifelong, published_same, section_lifelong
from llm_nar_ros.eval.report.results import load_results_dir

ROOT = Path(__file__).resolve().parents[2]
PUBLISHED = ROOT / "bench" / "pogema" / "published.json"


def _episode(map_name, n, value, seed=0, collisions=0):
    return {"set": "01-random", "planner": "pibt", "num_agents": n, "map_name": map_name, "seed": seed,
            "avg_throughput": value, "plan_time_p95_s": 0.01, "executed_collisions": collisions}


def _results(tmp_path, rows):
    results = tmp_path / "bench" / "results"
    (results / "pogema" / "01-random-pibt").mkdir(parents=True)
    (results / "pogema" / "01-random-pibt" / "episodes.jsonl").write_text(
        "".join(json.dumps(r) + "\n" for r in rows))
    (tmp_path / "bench" / "pogema").mkdir()
    shutil.copy(PUBLISHED, tmp_path / "bench" / "pogema" / "published.json")
    return load_results_dir(results)


def test_published_figures_are_taken_on_the_same_episodes():
    pub = json.loads(PUBLISHED.read_text())
    cell = pub["sets"]["01-random"]
    rhcr = cell["avg_throughput"]["RHCR"]["64"]
    eps = [{"map_name": "validation-random-seed-003", "seed": 0}, {"map_name": "validation-random-seed-005", "seed": 0}]
    i3, i5 = (cell["episodes"].index([e["map_name"], 0]) for e in eps)
    assert published_same(pub, "01-random", 64, eps)["RHCR"] == (rhcr[i3] + rhcr[i5]) / 2
    assert published_same(pub, "01-random", 64, eps)["RHCR"] != cell["mean"]["64"]["RHCR"]


def test_the_section_shows_our_mean_the_same_episode_figures_and_the_gap(tmp_path):
    res = _results(tmp_path, [_episode("validation-random-seed-000", 8, 0.5),
                              _episode("validation-random-seed-001", 8, 1.0, collisions=2)])
    text = "\n".join(section_lifelong(res))
    pub = json.loads(PUBLISHED.read_text())
    same = published_same(pub, "01-random", 8, [{"map_name": f"validation-random-seed-00{i}", "seed": 0}
                                                for i in (0, 1)])
    row = next(ln for ln in text.splitlines() if ln.startswith("| 8 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "0.750 (2; 0.010)"
    assert cells[2] == f"{same['RHCR']:.3f}"
    method, figure = max(same.items(), key=lambda kv: kv[1])
    assert cells[-2] == f"pibt: {0.75 - figure:+.3f} ({method} {figure:.3f}, 2 episodes)"
    assert cells[-1] == "2"                       # the collisions are summed, not hidden
    assert plot_lifelong(res, tmp_path / "f.png").stat().st_size > 1000


def test_without_runs_the_section_says_how_to_make_them(tmp_path):
    (tmp_path / "r").mkdir()
    text = "\n".join(section_lifelong(load_results_dir(tmp_path / "r")))
    assert "No POGEMA results" in text


def test_the_graph_rows_and_the_soak_are_rendered_with_their_verdicts(tmp_path):
    from llm_nar_ros.eval.report.lifelong import section_lifelong_graph

    results = tmp_path / "results"
    results.mkdir()
    graph = {"case": "warehouse", "robots": 32, "planner": "pibt", "graph_seconds": 600.2, "speedup": 2.0,
             "wall_s": 342.1, "steps": 137, "graph_tasks_done": 121, "offline_tasks_finished": 125, "ratio": 0.968,
             "meets_target": True, "executed_collisions": 0, "offline_events": 0}
    soak = {"robots": 64, "planner": "pibt", "duration_s": 3600.0, "speedup": 2.0, "wall_s": 2100.0, "steps": 700,
            "exit": 0, "reason": "duration", "ok": True, "executed_collisions": 0, "tasks_done": 900,
            "tasks": {"tasks_added": 964, "by_status": {"assigned": 64, "done": 900}, "lost": [], "finished_twice": [],
                      "done_without_event": []},
            "timeline": [{"action": "kill_grid_state", "graph_s": 2340.0}],
            "robot_offline": [["limo5", "command", 1080.0]], "robot_online": [["limo5", 1440.0]],
            "verdict": {"none_lost": True, "zero_collisions": False},
            "memory_mb": {"start": {"grid_state": 80.0}, "end": {"grid_state": 81.5}}}
    (results / "lifelong-graph.jsonl").write_text(json.dumps(graph) + "\n")
    (results / "lifelong-soak.jsonl").write_text(json.dumps(soak) + "\n")
    text = "\n".join(section_lifelong_graph(load_results_dir(results)))
    assert "| warehouse | 32 | pibt | 600.2 | 2.0 | 342.1 | 137 | 121 | 125 | 0.968 | True | 0 | 0 |" in text
    assert "### The soak: 60 graph minutes at 64 robots" in text
    assert "kill_grid_state 2340" in text and "limo5 (command) at 1080 s" in text
    assert "none_lost yes, zero_collisions NO" in text        # a failed check is shown as failed
    assert "| grid_state | 80.0 | 81.5 |" in text
