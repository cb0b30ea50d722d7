"""LoRR problem files as LoRR writes them: the four published examples, and bad files rejected naming the file
and the line."""

import json
from pathlib import Path

import pytest

from llm_nar_ros.core.errors import MapError
from llm_nar_ros.core.lorr import cell_location, location_cell, read_lorr_map, read_lorr_problem
from llm_nar_ros.core.tasks import GoalRefused

EXAMPLES = Path(__file__).resolve().parents[2] / "data" / "lorr" / "example_problems"


def test_the_published_examples_read_with_their_sizes():
    maze = read_lorr_problem(EXAMPLES / "maze.domain" / "maze-example_40.json")
    assert (maze.grid.width, maze.grid.height, maze.team_size, len(maze.tasks)) == (32, 32, 40, 160)
    assert maze.reveal_count == 60                 # numTasksReveal 1.5 x teamSize 40
    room = read_lorr_problem(EXAMPLES / "room.domain" / "room-example_150.json")
    assert len(room.starts) == 150                 # teamSize 150 of an agent file of 250
    assert "delayConfig" in room.extra


def test_locations_are_row_major_from_the_top():
    maze = read_lorr_problem(EXAMPLES / "maze.domain" / "maze-example_40.json")
    g = maze.grid
    lines = [ln for ln in (EXAMPLES / "maze.domain" / "agents" / "maze-example_40.agents").read_text().splitlines()
             if not ln.startswith("#")]
    first = int(lines[1])     # after the count
    row, col = divmod(first, g.width)
    assert maze.starts[0] == (col, g.height - 1 - row)
    assert cell_location(g, location_cell(g, 1234)) == 1234
    # the task file's first errand of task 0, read the same way
    task_line = (EXAMPLES / "maze.domain" / "tasks" / "maze-example_40.tasks").read_text().splitlines()[2]
    assert [cell_location(g, c) for c in maze.tasks[0].errands] == [int(v) for v in task_line.split(",")]


def test_lorr_service_and_emitter_cells_are_free(tmp_path):
    p = tmp_path / "m.map"
    p.write_text("type octile\nheight 2\nwidth 3\nmap\n.ES\n@T.\n")
    g = read_lorr_map(p)
    assert [g.is_free(c) for c in ((0, 1), (1, 1), (2, 1), (0, 0), (1, 0), (2, 0))] == \
        [True, True, True, False, False, True]


def _problem(tmp_path, agents="1\n0\n", tasks="1\n2,5\n", rows=".ES\n@T.\n", **spec):
    (tmp_path / "m.map").write_text(f"type octile\nheight 2\nwidth 3\nmap\n{rows}")
    (tmp_path / "a.agents").write_text(agents)
    (tmp_path / "t.tasks").write_text(tasks)
    body = {"mapFile": "m.map", "agentFile": "a.agents", "taskFile": "t.tasks", "teamSize": 1,
            "numTasksReveal": 1.5, **spec}
    (tmp_path / "p.json").write_text(json.dumps(body))
    return tmp_path / "p.json"


def test_a_small_problem_reads(tmp_path):
    prob = read_lorr_problem(_problem(tmp_path))
    assert prob.starts == ((0, 1),)
    assert prob.tasks[0].errands == ((2, 1), (2, 0))


@pytest.mark.parametrize("kwargs, message", [
    (dict(agents="1\n3\n"), "a.agents:2: start 3: (0, 0) is on an obstacle"),
    (dict(agents="1\n99\n"), "a.agents:2: start 99 is outside the 3x2 map"),
    (dict(agents="2\n0\n"), "a.agents:1: says 2 agents, the file has 1"),
    (dict(agents="x\n0\n"), "a.agents:1: the first line must be the number of agents"),
    (dict(tasks="1\n2,four\n"), "t.tasks:2: errand 'four' is not an integer location"),
    (dict(tasks="1\n2,4\n"), "t.tasks:2: errand 4: (1, 0) is on an obstacle"),
    (dict(rows=".EX\n@T.\n"), "m.map:5: column 3: unknown map symbol 'X'"),
    (dict(teamSize=0), "p.json: teamSize must be a positive integer"),
    (dict(numTasksReveal="lots"), "p.json: numTasksReveal must be a positive number"),
])
def test_bad_files_name_the_file_and_line(tmp_path, kwargs, message):
    spec = {k: v for k, v in kwargs.items() if k in ("teamSize", "numTasksReveal")}
    files = {k: v for k, v in kwargs.items() if k not in spec}
    with pytest.raises(MapError) as err:
        read_lorr_problem(_problem(tmp_path, **files, **spec))
    assert message in str(err.value)


def test_refusals_carry_their_reason(tmp_path):
    with pytest.raises(GoalRefused) as err:
        read_lorr_problem(_problem(tmp_path, tasks="1\n4\n"))
    assert err.value.reason == "(1, 0) is on an obstacle"


def test_missing_keys_are_named(tmp_path):
    p = tmp_path / "p.json"
    p.write_text(json.dumps({"mapFile": "m.map"}))
    with pytest.raises(MapError, match="missing agentFile, taskFile, teamSize, numTasksReveal"):
        read_lorr_problem(p)
    p.write_text("{not json")
    with pytest.raises(MapError, match="p.json:1: not JSON"):
        read_lorr_problem(p)
