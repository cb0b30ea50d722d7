"""core.fleet_markers: the scene's markers from a state, checked cell by cell against the map convention."""

from __future__ import annotations

from llm_nar_ros.core.fleet_markers import (ADD, CUBE_LIST, DELETE, LINE_STRIP, OFFLINE_COLOUR, PALETTE, fleet_markers,
                                            next_cells, planned_paths, robot_colour)
from llm_nar_ros.core.grid import GridMap

ROWS = ["..@.", "....", "@..."]  # top row first: obstacles at (2, 2) and (0, 0)
GRID = GridMap.from_rows(ROWS, cell_size=0.5, origin=(1.0, -2.0))
ROBOTS = ("limo1", "limo2")
STATE = {"episode": "e1", "step": 3, "stamp": 1.0, "robots": list(ROBOTS), "positions": [[1, 0], [3, 2]],
         "goals": [[3, 1], [0, 2]], "t_max": 12, "done": False}


def by_ns(specs, ns):
    return sorted((s for s in specs if s.ns == ns), key=lambda s: s.id)


def test_robots_stand_on_their_state_cell_centres_and_goals_on_theirs():
    specs = fleet_markers(GRID, ROBOTS, STATE)
    robots, goals = by_ns(specs, "robots"), by_ns(specs, "goals")
    # origin + (x + 0.5, y + 0.5) * cell_size
    assert [s.position[:2] for s in robots] == [(1.75, -1.75), (2.75, -0.75)]
    assert [s.position[:2] for s in goals] == [(2.75, -1.25), (1.25, -0.75)]
    assert [s.text for s in by_ns(specs, "labels")] == list(ROBOTS)
    assert all(s.frame_id == "map" for s in specs)


def test_obstacles_are_one_cube_per_blocked_cell():
    (obstacles,) = by_ns(fleet_markers(GRID, ROBOTS, STATE), "obstacles")
    assert obstacles.type == CUBE_LIST and obstacles.action == ADD
    assert sorted(p[:2] for p in obstacles.points) == [(1.25, -1.75), (2.25, -0.75)]
    (none,) = by_ns(fleet_markers(GridMap.empty(4, 3), ROBOTS, STATE), "obstacles")
    assert none.action == DELETE and none.points == ()


def test_grid_lines_border_every_cell():
    (grid,) = by_ns(fleet_markers(GRID, ROBOTS, STATE), "grid")
    assert len(grid.points) == 2 * ((4 + 1) + (3 + 1))
    xs = {p[0] for p in grid.points}
    assert min(xs) == 1.0 and max(xs) == 3.0


def test_next_cells_only_for_the_joint_action_of_this_state():
    action = {"episode": "e1", "step": 3, "actions": [4, 2], "planner": "expert"}  # right, down
    assert next_cells(STATE, action) == [(2, 0), (3, 1)]
    nxt = by_ns(fleet_markers(GRID, ROBOTS, STATE, action), "next_cells")
    assert [s.position[:2] for s in nxt] == [(2.25, -1.75), (2.75, -1.25)]
    for stale in ({**action, "step": 2}, {**action, "episode": "e0"}, None):
        assert all(s.action == DELETE for s in by_ns(fleet_markers(GRID, ROBOTS, STATE, stale), "next_cells"))
    done = {**STATE, "done": True}
    assert next_cells(done, action) is None


def test_one_colour_per_robot_everywhere():
    specs = fleet_markers(GRID, ROBOTS, STATE, body_frames=True)
    for i in range(len(ROBOTS)):
        mine = [s for s in specs if s.id == i and s.ns in ("robots", "goals", "bodies")]
        assert len({s.colour[:3] for s in mine}) == 1
    colours = {robot_colour(i)[:3] for i in range(64)}
    assert len(colours) == 64 and robot_colour(0)[:3] == PALETTE[0]


def test_bodies_are_frame_locked_in_each_robots_base_link():
    bodies = by_ns(fleet_markers(GRID, ROBOTS, STATE, body_frames=True), "bodies")
    assert [(s.frame_id, s.frame_locked) for s in bodies] == [("limo1/base_link", True), ("limo2/base_link", True)]
    assert not by_ns(fleet_markers(GRID, ROBOTS, STATE), "bodies")


def test_marker_keys_are_unique_so_each_array_replaces_the_last():
    specs = fleet_markers(GRID, ROBOTS, STATE, body_frames=True)
    keys = [(s.ns, s.id) for s in specs]
    assert len(keys) == len(set(keys))


PLAN = {"episode": "e1", "step": 3, "planner": "expert", "paths": [[[1, 0], [2, 0], [2, 1]], [[3, 2]]]}


def test_planned_paths_run_from_each_robots_cell_through_its_plan():
    paths = by_ns(fleet_markers(GRID, ROBOTS, STATE, plan=PLAN), "paths")
    assert paths[0].type == LINE_STRIP and paths[0].action == ADD
    assert [p[:2] for p in paths[0].points] == [(1.75, -1.75), (2.25, -1.75), (2.25, -1.25)]
    # limo2 has no move left in the plan: no line of one point (RViz warns about it).
    assert paths[1].action == DELETE and paths[1].points == ()


def test_a_plan_of_another_step_or_other_cells_draws_no_path():
    assert planned_paths(STATE, PLAN) == [[(1, 0), (2, 0), (2, 1)], [(3, 2)]]
    off_cells = {**PLAN, "paths": [[[0, 1], [1, 1]], [[3, 2]]]}  # limo1 is not on (0, 1)
    for stale in ({**PLAN, "step": 2}, {**PLAN, "episode": "e0"}, off_cells, None):
        assert planned_paths(STATE, stale) is None
        assert all(s.action == DELETE for s in by_ns(fleet_markers(GRID, ROBOTS, STATE, plan=stale), "paths"))
    assert planned_paths({**STATE, "done": True}, PLAN) is None


def test_the_plan_example_of_the_schema_is_a_plan_the_markers_draw():
    import json

    from llm_nar_ros.core.messages import schema_directory, validate

    example = json.loads((schema_directory() / "mapf_plan.schema.json").read_text())["examples"][0]
    validate("plan", example)
    state = {**STATE, "episode": example["episode"], "step": example["step"]}
    cells = [[tuple(c) for c in path] for path in example["paths"]]
    assert planned_paths(state, example) == cells
    # Drawn cell by cell: origin + (x + 0.5, y + 0.5) * cell_size; a robot with no move left has no line.
    drawn = by_ns(fleet_markers(GRID, ROBOTS, state, plan=example), "paths")
    for marker, path in zip(drawn, cells):
        expected = [(1.0 + (x + 0.5) * 0.5, -2.0 + (y + 0.5) * 0.5) for x, y in path] if len(path) > 1 else []
        assert [p[:2] for p in marker.points] == expected
    assert [m.action for m in drawn] == [ADD if len(path) > 1 else DELETE for path in cells]


LIFELONG = {**STATE, "mode": "lifelong", "goals": [[3, 1], [3, 2]], "tasks": ["pick-7", None], "offline": ["limo2"],
            "blocked": [[3, 2], [3, 1]]}


def test_a_lifelong_goal_is_labelled_with_its_task_and_a_robot_without_a_task_has_none():
    specs = fleet_markers(GRID, ROBOTS, LIFELONG)
    goals, labels = by_ns(specs, "goals"), by_ns(specs, "goal_labels")
    assert goals[0].action == ADD and goals[0].position[:2] == (2.75, -1.25)      # limo1's errand (3, 1)
    assert labels[0].action == ADD and labels[0].text == "pick-7" and labels[0].position[:2] == (2.75, -1.25)
    # limo2 has no task: its goal (its own cell) is not drawn, and neither is a label
    assert goals[1].action == DELETE and labels[1].action == DELETE


def test_an_offline_robot_is_grey_and_says_so_and_the_blocked_cells_are_drawn():
    specs = fleet_markers(GRID, ROBOTS, LIFELONG, body_frames=True)
    robots, labels, bodies = by_ns(specs, "robots"), by_ns(specs, "labels"), by_ns(specs, "bodies")
    assert [s.text for s in labels] == ["limo1", "limo2 (offline)"]
    assert robots[1].colour == OFFLINE_COLOUR and bodies[1].colour == OFFLINE_COLOUR
    assert robots[0].colour == robot_colour(0) and robots[0].colour != OFFLINE_COLOUR
    (blocked,) = by_ns(specs, "blocked")
    assert blocked.type == CUBE_LIST and blocked.action == ADD
    assert sorted(p[:2] for p in blocked.points) == [(2.75, -1.25), (2.75, -0.75)]
    (none,) = by_ns(fleet_markers(GRID, ROBOTS, {**LIFELONG, "blocked": [], "offline": []}), "blocked")
    assert none.action == DELETE and none.points == ()
    keys = [(s.ns, s.id) for s in specs]
    assert len(keys) == len(set(keys))


def test_an_episode_draws_what_it_drew_before_lifelong_mode():
    """No lifelong namespace in an episode, even one whose state carries the optional lifelong fields."""
    for state in (STATE, {**STATE, "tasks": [None, None], "offline": ["limo2"], "blocked": [[3, 2]]}):
        specs = fleet_markers(GRID, ROBOTS, state)
        assert {s.ns for s in specs} == {"floor", "grid", "obstacles", "robots", "labels", "goals", "next_cells",
                                         "paths"}
        assert all(s.action == ADD for s in by_ns(specs, "goals"))
        assert [s.text for s in by_ns(specs, "labels")] == list(ROBOTS)


def test_the_lifelong_example_of_the_state_schema_draws():
    import json

    from llm_nar_ros.core.messages import schema_directory

    example = json.loads((schema_directory() / "mapf_state.schema.json").read_text())["examples"][-1]
    assert example["mode"] == "lifelong"
    grid = GridMap.empty(5, 4)
    specs = fleet_markers(grid, example["robots"], example)
    assert [(s.action, s.text) for s in by_ns(specs, "goal_labels")] == [(ADD, "pick-17"), (DELETE, "")]
    assert [s.text for s in by_ns(specs, "labels")] == ["limo1", "limo2 (offline)"]
    assert len(by_ns(specs, "blocked")[0].points) == len(example["blocked"])


TPG_STATE = {**STATE, "execution": "tpg", "window": 16}
WINDOW = {"episode": "e1", "step": 3, "planner": "lacam", "paths": [[[1, 0], [2, 0], [2, 0], [2, 1]],
                                                                  [[3, 2], [3, 1], [3, 0]]]}
PROGRESS = {"episode": "e1", "step": 3, "seq": 5, "stamp": 2.0, "robots": list(ROBOTS), "cells": [[2, 0], [3, 2]],
            "targets": [[2, 1], None], "progress": [1, 0], "arrived": [1.5, 0.0], "waiting_for": [[], ["limo1"]],
            "done": False}


def test_under_tpg_the_robots_stand_where_their_progress_has_them_and_draw_the_rest_of_their_window():
    from llm_nar_ros.core.messages import validate

    validate("progress", PROGRESS)
    validate("plan", WINDOW)
    validate("state", TPG_STATE)
    specs = fleet_markers(GRID, ROBOTS, TPG_STATE, progress=PROGRESS, window=WINDOW)
    # limo1 on (2, 0), not the request's (1, 0); limo2 on (3, 2)
    assert [s.position[:2] for s in by_ns(specs, "robots")] == [(2.25, -1.75), (2.75, -0.75)]
    nxt = by_ns(specs, "next_cells")
    assert nxt[0].action == ADD and nxt[0].position[:2] == (2.25, -1.25) and nxt[1].action == DELETE
    paths = by_ns(specs, "paths")
    assert [p[:2] for p in paths[0].points] == [(2.25, -1.75), (2.25, -1.25)]              # (2, 0) -> (2, 1)
    assert [p[:2] for p in paths[1].points] == [(2.75, -0.75), (2.75, -1.25), (2.75, -1.75)]
    assert [s.text for s in by_ns(specs, "labels")] == ["limo1", "limo2 (waits for limo1)"]


def test_a_window_that_came_while_a_robot_moved_is_drawn_from_the_robot_cell():
    from llm_nar_ros.core.fleet_markers import tpg_scene

    window = {**WINDOW, "paths": [[[2, 0], [2, 1]], [[3, 2]]]}    # limo1 was still driving (1, 0) -> (2, 0)
    moving = {**PROGRESS, "cells": [[1, 0], [3, 2]], "targets": [[2, 0], None], "progress": [0, 0]}
    assert tpg_scene(TPG_STATE, moving, window).paths == [[(1, 0), (2, 0), (2, 1)], [(3, 2)]]
    arrived = {**PROGRESS, "targets": [[2, 1], None], "progress": [1, 0]}
    assert tpg_scene(TPG_STATE, arrived, window).paths[0] == [(2, 0), (2, 1)]


def test_progress_of_another_step_or_a_lockstep_state_draws_the_state():
    from llm_nar_ros.core.fleet_markers import tpg_scene

    for state, progress in ((TPG_STATE, {**PROGRESS, "step": 2}), (TPG_STATE, {**PROGRESS, "episode": "e0"}),
                            (STATE, PROGRESS), ({**TPG_STATE, "done": True}, PROGRESS), (TPG_STATE, None)):
        assert tpg_scene(state, progress, WINDOW) is None
        specs = fleet_markers(GRID, ROBOTS, state, progress=progress, window=WINDOW)
        assert [s.position[:2] for s in by_ns(specs, "robots")] == [(1.75, -1.75), (2.75, -0.75)]
    for short in ("cells", "targets", "progress"):         # another fleet's lengths: not this scene
        assert tpg_scene(TPG_STATE, {**PROGRESS, short: PROGRESS[short][:1]}, WINDOW) is None
    assert tpg_scene(TPG_STATE, {**PROGRESS, "waiting_for": [[]]}, WINDOW).waits == [[], []]
    # a window of another step: the robots where progress has them, no paths
    specs = fleet_markers(GRID, ROBOTS, TPG_STATE, progress=PROGRESS, window={**WINDOW, "step": 2})
    assert all(s.action == DELETE for s in by_ns(specs, "paths"))
