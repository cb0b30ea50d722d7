"""Golden prompts: the exact text for a fixed scene, and a legend that agrees with the map frame."""

from pathlib import Path

from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.llm.prompts import map_text, step_prompt, system_prompt

DATA = Path(__file__).resolve().parents[1] / "data" / "llm"
GRID = GridMap.from_ascii("""
....@
.@...
.....
""")


def test_system_prompt_is_golden():
    assert system_prompt(GRID) + "\n" == (DATA / "golden_system_5x3.txt").read_text()


def test_step_prompt_is_golden():
    text = step_prompt([(0, 0), (4, 1)], [(3, 0), (4, 1)], 3, 15)
    assert text + "\n" == (DATA / "golden_step_5x3.txt").read_text()


def test_legend_and_obstacle_list_match_the_map_frame():
    text = map_text(GRID)
    # (4, 2) is the '@' in the top row's last column, (1, 1) the one in the middle row: x east, y north.
    assert "The coordinates of the obstacles: (1, 1) (4, 2)." in text
    assert "The lower-left cell is (0, 0), the lower-right cell is (4, 0)" in text
    rows = [line for line in text.splitlines() if set(line) <= {".", "@"} and line]
    assert rows == GRID.to_rows()
    for x, y in GRID.obstacles():
        assert rows[GRID.height - 1 - y][x] == "@"


def test_same_state_same_text_and_goal_wording():
    a = step_prompt([(1, 2)], [(1, 2)], 0, 9)
    assert a == step_prompt([(1, 2)], [(1, 2)], 0, 9)
    assert "Agent 1 is at (1, 2), which is its goal." in a
    assert "Agent 1 is at (0, 0), wants to go to (1, 2)." in step_prompt([(0, 0)], [(1, 2)], 0, 9)
