"""GNN-NAR inputs: channels, cost-to-go values, the encoding round trip and bad states."""

import numpy as np
import pytest

from llm_nar_ros.core.errors import MapError
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.nar.data import decode_fov, encode_fov
from llm_nar_ros.nar.features import FeatureSpec, GoalDistances, state_features


def corridor():
    # y = 0 is the bottom row: a wall with one gap at x = 4 separates the bottom from the top
    return GridMap.from_ascii("""
        .......
        .......
        @@@@.@@
        .......
    """)


def test_shapes_and_cost_to_go_follow_true_distances():
    grid = corridor()
    spec = FeatureSpec(fov=5, cost_to_go=True, comm_radius=2.0)
    positions, goals = [(0, 0), (6, 3)], [(0, 3), (6, 0)]
    fov, adj = state_features(grid, positions, goals, spec)
    assert fov.shape == (2, 4, 5, 5) and fov.dtype == np.float32 and adj.shape == (2, 2)
    ctg = fov[0, 3]
    r = 2
    # Agent 0 at (0, 0) must go round by the gap at x = 4: moving right (toward the gap) is closer,
    # and the cell straight above (a wall) reads blocked.
    assert ctg[r, r + 1] == pytest.approx(-1 / 3)
    assert ctg[r + 1, r] == 1.0                       # (0, 1) is an obstacle
    assert ctg[r, r - 1] == 1.0                       # off the map
    assert ctg[r, r] == 0.0
    assert np.all(ctg >= -1) and np.all(ctg <= 1)
    assert adj.sum() == 0                             # far apart


def test_encoding_round_trip_keeps_every_channel():
    grid = corridor()
    spec = FeatureSpec(fov=9)
    fov, _ = state_features(grid, [(0, 0), (3, 0), (6, 3)], [(0, 3), (6, 0), (4, 1)], spec)
    back = decode_fov(encode_fov(fov, spec)[None], spec)[0]
    np.testing.assert_allclose(back, fov, atol=1e-6)


def test_goal_distances_unreachable_reads_minus_one():
    grid = GridMap.from_ascii("..@.\n..@.")
    d = GoalDistances(grid, [(0, 0)])
    assert d.at(0, (1, 1)) == 2 and d.at(0, (3, 0)) == -1


@pytest.mark.parametrize("cell,word", [((9, 0), "outside"), ((2, 0), "obstacle")])
def test_bad_state_names_the_agent(cell, word):
    grid = GridMap.from_ascii("..@.\n..@.")
    with pytest.raises(MapError, match=f"agent 1: .*{word}") as info:
        state_features(grid, [(0, 0), cell], [(1, 0), (0, 1)], FeatureSpec(fov=3))
    assert info.value.agent == 1
