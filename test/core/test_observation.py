"""Field of view ([channel, row, col], row = dy + r so row 0 is the south edge) and the agent graph."""

import math

import numpy as np
import pytest

from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.observation import (CHANNEL_AGENTS, CHANNEL_GOAL, CHANNEL_OBSTACLES, NUM_CHANNELS,
                                          agent_graph, field_of_view, project_goal)


def scene() -> GridMap:
    # Top row first (y = 4 .. 0); obstacles at (2, 4), (3, 2) and (0, 1).
    return GridMap.from_rows(["..@..",
                              ".....",
                              "...@.",
                              "@....",
                              "....."])


def only(shape, *cells) -> np.ndarray:
    a = np.zeros(shape, dtype=np.float32)
    for rc in cells:
        a[rc] = 1.0
    return a


def test_shape_dtype_and_channels():
    obs = field_of_view(scene(), [(2, 2), (4, 4)], [(0, 0), (4, 0)], fov=5)
    assert obs.shape == (2, NUM_CHANNELS, 5, 5) and obs.dtype == np.float32
    assert (CHANNEL_OBSTACLES, CHANNEL_AGENTS, CHANNEL_GOAL) == (0, 1, 2)
    assert field_of_view(scene(), [(2, 2)], [(2, 2)]).shape == (1, 3, 9, 9)  # default fov 9


def test_off_map_reads_as_blocked_in_a_corner():
    obs = field_of_view(GridMap.empty(3), [(0, 0)], [(0, 0)], fov=3)
    np.testing.assert_array_equal(obs[0, CHANNEL_OBSTACLES], [[1, 1, 1],    # row 0: dy = -1, off the map
                                                              [1, 0, 0],    # row 1: dy = 0
                                                              [1, 0, 0]])   # row 2: dy = +1
    obs = field_of_view(GridMap.empty(3), [(2, 2)], [(2, 2)], fov=3)
    np.testing.assert_array_equal(obs[0, CHANNEL_OBSTACLES], [[0, 0, 1],
                                                              [0, 0, 1],
                                                              [1, 1, 1]])   # row 2: dy = +1, off the map


def test_obstacles_at_row_dy_col_dx():
    obs = field_of_view(scene(), [(2, 2)], [(2, 2)], fov=5)
    # (3, 2): dx 1, dy 0 -> [2, 3]; (2, 4): dx 0, dy 2 -> [4, 2]; (0, 1): dx -2, dy -1 -> [1, 0].
    np.testing.assert_array_equal(obs[0, CHANNEL_OBSTACLES], only((5, 5), (2, 3), (4, 2), (1, 0)))


def test_obstacles_and_border_from_the_upper_right():
    obs = field_of_view(scene(), [(3, 3)], [(3, 3)], fov=5)
    expected = only((5, 5), (3, 1), (1, 2))   # (2, 4): dx -1, dy 1; (3, 2): dx 0, dy -1
    expected[:, 4] = 1.0                        # x = 5: off the map
    expected[4, :] = 1.0                        # y = 5: off the map
    np.testing.assert_array_equal(obs[0, CHANNEL_OBSTACLES], expected)


def test_other_agents_channel_excludes_self():
    positions = [(2, 2), (3, 3), (0, 0)]
    obs = field_of_view(scene(), positions, [(2, 2), (3, 3), (0, 0)], fov=5)
    np.testing.assert_array_equal(obs[0, CHANNEL_AGENTS], only((5, 5), (3, 3), (0, 0)))
    np.testing.assert_array_equal(obs[1, CHANNEL_AGENTS], only((5, 5), (1, 1)))  # (0, 0) is 3 cells away
    np.testing.assert_array_equal(obs[2, CHANNEL_AGENTS], only((5, 5), (4, 4)))  # sees agent 0 only


def test_goal_inside_the_view():
    obs = field_of_view(scene(), [(2, 2), (0, 0)], [(1, 3), (0, 0)], fov=5)
    np.testing.assert_array_equal(obs[0, CHANNEL_GOAL], only((5, 5), (3, 1)))   # dx -1, dy 1
    np.testing.assert_array_equal(obs[1, CHANNEL_GOAL], only((5, 5), (2, 2)))   # on its goal: the centre


@pytest.mark.parametrize("goal,rc", [
    ((25, 10), (4, 8)),   # straight east: (15, 0) -> (4, 0)
    ((10, 0), (0, 4)),    # straight south: (0, -10) -> (0, -4)
    ((0, 10), (4, 0)),    # straight west
    ((20, 20), (8, 8)),   # diagonal north-east
    ((0, 0), (0, 0)),     # diagonal south-west
    ((13, 26), (8, 5)),   # steep: (3, 16) -> (0.75, 4) -> (1, 4)
    ((0, 5), (2, 0)),     # (-10, -5) -> (-4, -2)
    ((29, 3), (3, 8)),    # (19, -7) -> (4, -1.47) -> (4, -1)
    ((15, 10), (4, 8)),   # just outside the view: (5, 0) -> (4, 0)
])
def test_far_goal_projected_onto_the_border(goal, rc):
    obs = field_of_view(GridMap.empty(30), [(10, 10)], [goal], fov=9)
    np.testing.assert_array_equal(obs[0, CHANNEL_GOAL], only((9, 9), rc))


def test_project_goal_unit():
    assert project_goal((2, -3), 4) == (2, -3)     # inside: unchanged
    assert project_goal((4, -4), 4) == (4, -4)     # on the border: unchanged
    assert project_goal((10, 0), 4) == (4, 0)
    assert project_goal((0, -7), 4) == (0, -4)
    assert project_goal((6, 6), 4) == (4, 4)
    assert project_goal((-6, 6), 4) == (-4, 4)
    assert project_goal((2, 8), 4) == (1, 4)
    assert project_goal((3, 10), 4) == (1, 4)      # 1.2 -> 1
    assert project_goal((10, 7), 4) == (4, 3)      # 2.8 -> 3
    assert project_goal((9, -3), 4) == (4, -1)     # -1.33 -> -1
    assert project_goal((-7, 1), 1) == (-1, 0)
    assert project_goal((5, 5), 0) == (0, 0)


def test_project_goal_lands_on_the_border_near_the_line():
    r = 4
    for dx in range(-30, 31):
        for dy in range(-30, 31):
            px, py = project_goal((dx, dy), r)
            m = max(abs(dx), abs(dy))
            if m <= r:
                assert (px, py) == (dx, dy)
                continue
            assert max(abs(px), abs(py)) == r
            assert abs(px - dx * r / m) <= 0.5 + 1e-9 and abs(py - dy * r / m) <= 0.5 + 1e-9
            assert px * dx >= 0 and py * dy >= 0  # same quadrant


def test_goal_channel_always_has_one_cell():
    g = GridMap.empty(12)
    positions = [(x, y) for x in range(0, 12, 3) for y in range(0, 12, 4)]
    goals = list(reversed(positions))
    obs = field_of_view(g, positions, goals, fov=5)
    assert (obs[:, CHANNEL_GOAL].sum(axis=(1, 2)) == 1).all()


@pytest.mark.parametrize("fov", [0, 2, 4, 8, -1, -3])
def test_bad_fov_rejected(fov):
    with pytest.raises(ValueError, match="positive odd"):
        field_of_view(scene(), [(2, 2)], [(2, 2)], fov=fov)


def test_fov_one_is_the_agent_cell():
    obs = field_of_view(scene(), [(2, 2), (3, 3)], [(4, 4), (0, 0)], fov=1)
    assert obs.shape == (2, 3, 1, 1)
    assert obs[:, CHANNEL_OBSTACLES].sum() == 0 and obs[:, CHANNEL_AGENTS].sum() == 0
    assert (obs[:, CHANNEL_GOAL] == 1).all()


# -- agent graph -------------------------------------------------------------------------------------------
def test_agent_graph_by_hand():
    positions = [(0, 0), (3, 4), (6, 8), (0, 1)]
    adj = agent_graph(positions, 5.0)
    assert adj.dtype == np.float32 and adj.shape == (4, 4)
    # d01 = 5 (= radius), d02 = 10, d03 = 1, d12 = 5, d13 = 4.24, d23 = 9.22
    np.testing.assert_array_equal(adj, [[0, 1, 0, 1],
                                        [1, 0, 1, 1],
                                        [0, 1, 0, 0],
                                        [1, 1, 0, 0]])
    np.testing.assert_array_equal(agent_graph(positions, 4.999), [[0, 0, 0, 1],
                                                                  [0, 0, 0, 1],
                                                                  [0, 0, 0, 0],
                                                                  [1, 1, 0, 0]])


def test_agent_graph_radius_boundary_is_inclusive():
    for dx in range(0, 25):
        for dy in range(0, 25):
            if dx == dy == 0:
                continue
            r = math.sqrt(dx * dx + dy * dy)
            assert agent_graph([(0, 0), (dx, dy)], r)[0, 1] == 1, (dx, dy)
            assert agent_graph([(dx, dy), (0, 0)], r * (1 - 1e-6))[0, 1] == 0, (dx, dy)


def test_agent_graph_symmetric_zero_diagonal():
    rng = np.random.default_rng(3)
    positions = [tuple(int(v) for v in rng.integers(0, 20, size=2)) for _ in range(15)]
    adj = agent_graph(positions, 6.0)
    np.testing.assert_array_equal(adj, adj.T)
    assert (np.diag(adj) == 0).all()
    for i, a in enumerate(positions):
        for j, b in enumerate(positions):
            if i != j:
                assert adj[i, j] == (math.dist(a, b) <= 6.0)
    assert agent_graph([(1, 1)], 3.0).tolist() == [[0.0]]
    assert agent_graph([], 3.0).shape == (0, 0)
