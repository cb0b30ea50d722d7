"""bench/lacam_stuck.py: where LaCAM* got stuck (the configuration nearest the goals), in figures and a picture."""

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))

import lacam_stuck  # noqa: E402  (bench/lacam_stuck.py)


def test_an_unsolved_dense_room_is_summed_up_and_drawn(tmp_path):
    out = tmp_path / "stuck.md"
    assert lacam_stuck.main(["--cell", "room-32-32-4-512a", "--time", "1", "--out", str(out)]) == 0
    s = json.loads(out.with_suffix(".json").read_text())
    assert s["agents"] == 512 and s["free_cells"] - s["agents"] == s["empty_cells"] > 0
    assert 0 < s["away"] == len(s["away_distances"]) <= 512 and min(s["away_distances"]) >= 1
    assert 0 <= s["empty_near_away"] <= s["cells_near_away"] <= s["free_cells"]
    text = out.read_text()
    assert text.startswith("# Where LaCAM* gets stuck: room-32-32-4-512a") and "No plan" in text
    assert out.with_suffix(".png").stat().st_size > 1000


def test_a_solved_cell_has_nothing_stuck(tmp_path):
    out = tmp_path / "stuck.md"
    assert lacam_stuck.main(["--cell", "random-32-32-10-32a", "--time", "5", "--out", str(out)]) == 0
    assert "nothing is stuck" in out.read_text() and not out.with_suffix(".png").exists()
