"""dispatch_guard: a robot is driven only one cell from where its own mocap has it, onto a free cell."""

from llm_nar_ros.core.dispatch_guard import guard_step
from llm_nar_ros.core.grid import GridMap

GRID = GridMap.from_rows([".....", ".....", "..@..", "....."])  # obstacle at (2, 1)


def test_agreeing_state_and_mocap_drive_the_plan():
    g = guard_step(GRID, [(0, 0), (4, 3)], [(0, 0), (4, 3)], [4, 2])
    assert g.targets == [(1, 0), (4, 2)] and g.refused == {}


def test_a_state_far_from_the_mocap_is_refused_and_the_robot_holds():
    g = guard_step(GRID, [(0, 0), (4, 3)], [(3, 3), (4, 3)], [4, 0])   # target (4, 3): 7 cells from (0, 0)
    assert g.targets[0] == (0, 0) and "cells from [0, 0], where its mocap has it" in g.refused[0]


def test_off_map_and_obstacle_targets_are_refused():
    g = guard_step(GRID, [(0, 0), (2, 0)], [(0, 0), (2, 0)], [3, 1])   # left off the map; up onto (2, 1)
    assert g.targets == [(0, 0), (2, 0)]
    assert "off the map" in g.refused[0] and "obstacle" in g.refused[1]


def test_a_held_robots_cell_is_never_entered():
    # limo1's state is stale-wrong: it holds on (1, 0); limo2 would move into (1, 0): reverted too.
    g = guard_step(GRID, [(1, 0), (2, 0)], [(0, 3), (2, 0)], [4, 3])
    assert g.targets == [(1, 0), (2, 0)] and set(g.refused) == {0, 1}
    assert "conflict" in g.refused[1]


def test_swaps_and_vertex_conflicts_are_reverted():
    g = guard_step(GRID, [(0, 0), (1, 0)], [(0, 0), (1, 0)], [4, 3])
    assert g.targets == [(0, 0), (1, 0)] and set(g.refused) == {0, 1}


def test_an_action_out_of_range_is_refused():
    g = guard_step(GRID, [(0, 0)], [(0, 0)], [7])
    assert g.targets == [(0, 0)] and "not one of 0..4" in g.refused[0]


def test_approaching_names_moves_that_end_next_to_a_robot_ahead():
    from llm_nar_ros.core.dispatch_guard import approaching

    # a and b head-on into adjacent cells; c follows d (which stays); e moves away from everyone
    cells = [(0, 0), (3, 0), (0, 2), (2, 2), (4, 4)]
    targets = [(1, 0), (2, 0), (1, 2), (2, 2), (4, 3)]
    assert approaching(cells, targets) == {0, 1, 2}


def test_a_tpg_target_is_refused_when_occupied_blocked_off_the_map_or_not_next():
    from llm_nar_ros.core.dispatch_guard import guard_target

    grid = GridMap.from_ascii(".@.\n...\n")   # the obstacle at (1, 1): rows run top down
    ok = dict(pose_cell=(0, 0), committed=(0, 0), occupants={(0, 0): [0]})
    assert guard_target(grid, 0, target=(1, 0), **ok) is None
    assert guard_target(grid, 0, target=(0, 0), **ok) is None   # its own cell
    assert "occupied" in guard_target(grid, 0, (0, 0), (0, 0), (1, 0), {(1, 0): [1]})
    assert "blocked" in guard_target(grid, 0, target=(1, 0), blocked={(1, 0)}, **ok)
    assert "not a free cell" in guard_target(grid, 0, target=(1, 1), **ok)
    assert "not its next cell" in guard_target(grid, 0, target=(2, 0), **ok)
    assert "not its next cell" in guard_target(grid, 0, (0, 1), (0, 0), (1, 0), {})   # mocap elsewhere
