"""GridMap: text rows (top row first) <-> cells (x east, y north), metres, neighbours, BFS, components."""

import re

import numpy as np
import pytest

from llm_nar_ros.core.errors import MapError
from llm_nar_ros.core.grid import ACTION_DELTAS, ACTIONS, GridMap, action_between

# 4 columns x 3 rows, top row first: '@' at column 2 of the top row and column 0 of the middle row.
ASYM_ROWS = ["..@.",
             "@...",
             "...."]


def asym() -> GridMap:
    return GridMap.from_rows(ASYM_ROWS, name="asym")


def wall_map() -> GridMap:
    # y=2: . @ . .
    # y=1: . @ . .
    # y=0: . . . @
    return GridMap.from_rows([".@..", ".@..", "...@"])


# -- parsing ------------------------------------------------------------------------------------------
def test_rows_are_read_top_row_first():
    g = asym()
    assert (g.width, g.height) == (4, 3)
    # Top text row is y = 2, the middle one y = 1, the bottom one y = 0.
    assert not g.is_free((2, 2))
    assert not g.is_free((0, 1))
    assert g.is_free((2, 0))  # would be blocked if rows were read bottom-up
    assert g.is_free((0, 2)) and g.is_free((0, 0))
    assert g.obstacles() == [(0, 1), (2, 2)]
    expected = np.zeros((3, 4), dtype=bool)
    expected[2, 2] = True  # blocked[y, x]
    expected[1, 0] = True
    np.testing.assert_array_equal(g.blocked, expected)
    assert len(g.free_cells()) == 10
    assert g.free_cells()[:4] == [(0, 0), (1, 0), (2, 0), (3, 0)]  # row-major from the lower-left cell
    assert g.free_cells()[4] == (1, 1)


def test_from_ascii_strips_indentation_and_blank_lines():
    g = GridMap.from_ascii("""
        ..@.
        @...

        ....
    """)
    np.testing.assert_array_equal(g.blocked, asym().blocked)


def test_to_rows_round_trip():
    assert asym().to_rows() == ASYM_ROWS
    assert asym().to_ascii() == "..@.\n@...\n...."
    assert GridMap.from_ascii(asym().to_ascii()).to_rows() == ASYM_ROWS


def test_other_movingai_symbols():
    g = GridMap.from_rows(["GT", "OW", "S."])
    assert g.is_free((0, 2)) and g.is_free((1, 0))
    assert g.obstacles() == [(0, 0), (0, 1), (1, 1), (1, 2)]
    assert g.to_rows() == [".@", "@@", "@."]


def test_blocked_array_is_read_only():
    g = asym()
    with pytest.raises(ValueError):
        g.blocked[0, 0] = True


def test_unknown_symbol_names_line_and_column():
    with pytest.raises(MapError, match=re.escape("m.txt:2: unknown map symbol 'x' at column 2")):
        GridMap.from_rows(["....", "..x.", "...."], source="m.txt")
    with pytest.raises(MapError, match=re.escape("f.map:12: unknown map symbol '#' at column 0")):
        GridMap.from_rows(["..", "#."], source="f.map", first_line=11)
    with pytest.raises(MapError, match=re.escape("<ascii map>:1: unknown map symbol '1' at column 3")):
        GridMap.from_ascii("...1\n....")


def test_ragged_rows():
    with pytest.raises(MapError, match=re.escape("<ascii map>:3: row has 2 cells, expected 3")):
        GridMap.from_ascii("...\n...\n..")
    with pytest.raises(MapError, match=re.escape("row has 4 cells, expected 3")):
        GridMap.from_rows(["...", "...."])


def test_degenerate_maps_rejected():
    with pytest.raises(MapError, match="no rows"):
        GridMap.from_rows([])
    with pytest.raises(MapError, match="empty"):
        GridMap.from_rows([""])
    with pytest.raises(MapError, match="non-empty 2-D"):
        GridMap(np.zeros((0, 3), dtype=bool))
    with pytest.raises(MapError, match="non-empty 2-D"):
        GridMap(np.zeros(4, dtype=bool))
    with pytest.raises(MapError, match="cell_size"):
        GridMap(np.zeros((2, 2), dtype=bool), cell_size=0.0)


def test_empty_and_in_bounds():
    g = GridMap.empty(3, 2)
    assert (g.width, g.height) == (3, 2)
    assert g.in_bounds((2, 1)) and not g.in_bounds((3, 1)) and not g.in_bounds((2, 2))
    assert not g.in_bounds((-1, 0)) and not g.in_bounds((0, -1))
    assert not g.is_free((3, 0))
    assert GridMap.empty(4).height == 4


# -- metres ---------------------------------------------------------------------------------------------
def test_cell_centre_and_cell_at_with_origin_and_cell_size():
    g = GridMap.empty(4, 3, origin=(-1.0, 2.0), cell_size=0.5)
    assert g.cell_centre((0, 0)) == (-0.75, 2.25)
    assert g.cell_centre((3, 1)) == (0.75, 2.75)
    assert g.cell_at((0.75, 2.75)) == (3, 1)
    assert g.cell_at((-0.9, 3.4)) == (0, 2)
    # Boundaries: a cell owns its lower and left edges.
    assert g.cell_at((-1.0, 2.0)) == (0, 0)        # the origin itself
    assert g.cell_at((0.0, 2.5)) == (2, 1)         # lower-left corner of cell (2, 1)
    assert g.cell_at((-0.5, 2.0)) == (1, 0)        # edge between cells (0, 0) and (1, 0)
    assert g.cell_at((1.0, 3.5)) == (4, 3)         # the map's upper-right corner is off the map
    assert not g.in_bounds(g.cell_at((1.0, 3.5)))
    assert g.cell_at((-1.0001, 1.9999)) == (-1, -1)  # just below and left of the origin


def test_cell_at_inverts_cell_centre_for_fine_resolution():
    g = GridMap.empty(40, 30, origin=(-3.2, 1.7), cell_size=0.05)
    for x in range(40):
        for y in range(30):
            assert g.cell_at(g.cell_centre((x, y))) == (x, y)


# -- neighbours -----------------------------------------------------------------------------------------
def test_actions_convention():
    assert ACTIONS == ("stay", "up", "down", "left", "right")
    assert ACTION_DELTAS == ((0, 0), (0, 1), (0, -1), (-1, 0), (1, 0))
    assert action_between((2, 2), (2, 3)) == 1
    assert action_between((2, 2), (2, 1)) == 2
    assert action_between((2, 2), (1, 2)) == 3
    assert action_between((2, 2), (3, 2)) == 4
    assert action_between((2, 2), (2, 2)) == 0
    with pytest.raises(MapError, match="not neighbours"):
        action_between((2, 2), (3, 3))


def test_neighbours_in_action_order():
    g = GridMap.empty(3, 3)
    assert g.neighbours((1, 1)) == [(1, 2), (1, 0), (0, 1), (2, 1)]  # up, down, left, right
    assert g.neighbours((0, 0)) == [(0, 1), (1, 0)]
    assert g.neighbours((2, 2)) == [(2, 1), (1, 2)]
    a = asym()
    assert a.neighbours((1, 1)) == [(1, 2), (1, 0), (2, 1)]   # (0, 1) is blocked
    assert a.neighbours((2, 1)) == [(2, 0), (1, 1), (3, 1)]   # (2, 2) is blocked


def test_index_and_cell():
    g = asym()
    assert g.index((3, 2)) == 11 and g.index((1, 0)) == 1 and g.index((0, 1)) == 4
    assert all(g.cell(g.index((x, y))) == (x, y) for x in range(4) for y in range(3))


def test_adjacency():
    adj = asym().adjacency()
    assert len(adj) == 12
    assert adj[4] == ()                   # (0, 1) is an obstacle
    assert adj[10] == ()                  # (2, 2) is an obstacle
    assert adj[0] == (1,)                 # (0, 0): up (0, 1) blocked, right (1, 0)
    assert adj[5] == (9, 1, 6)            # (1, 1): up, down, right; left (0, 1) blocked
    assert adj[6] == (2, 5, 7)            # (2, 1): up blocked
    assert adj[11] == (7,)                # (3, 2): down only ((2, 2) blocked)
    assert adj[8] == (9,)                 # (0, 2): right only
    assert asym().adjacency() == adj      # deterministic
    g = asym()
    assert g.adjacency() is g.adjacency()  # cached


def test_distances_around_a_wall():
    g = wall_map()
    d = g.distances_from((0, 2))
    assert d.shape == (3, 4) and d.dtype == np.int32
    np.testing.assert_array_equal(d, np.array([[2, 3, 4, -1],     # y = 0
                                               [1, -1, 5, 6],     # y = 1
                                               [0, -1, 6, 7]]))   # y = 2
    lst = g.distance_list((0, 2))
    assert lst == [2, 3, 4, -1, 1, -1, 5, 6, 0, -1, 6, 7]
    assert g.distance_list((3, 2))[g.index((0, 2))] == 7  # symmetric


def test_distances_from_an_obstacle_or_off_map_source():
    g = wall_map()
    assert g.distance_list((1, 1)) == [-1] * 12
    assert g.distance_list((7, 7)) == [-1] * 12


def test_components():
    # y=2: . . @ .
    # y=1: . . @ .
    # y=0: @ . @ .
    g = GridMap.from_rows(["..@.", "..@.", "@.@."])
    np.testing.assert_array_equal(g.components(), np.array([[-1, 0, -1, 1],
                                                            [0, 0, -1, 1],
                                                            [0, 0, -1, 1]]))
    # An isolated cell is a component of its own; labels follow the cell-id order of first discovery.
    h = GridMap.from_rows([".@.", "@@.", ".@."])
    np.testing.assert_array_equal(h.components(), np.array([[0, -1, 1],
                                                            [-1, -1, 1],
                                                            [2, -1, 1]]))
    assert (GridMap.from_rows(["@@"]).components() == -1).all()
