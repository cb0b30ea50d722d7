"""GNN-NAR network: shapes, and X_L depends on neighbours within the communication radius only."""

import numpy as np
import torch

from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.nar.features import FeatureSpec, state_features
from llm_nar_ros.nar.model import GnnNar, NarConfig


def test_shapes():
    torch.manual_seed(0)
    cfg = NarConfig(features=FeatureSpec(fov=9), feature_dim=64)
    model = GnnNar(cfg)
    fov = torch.rand(3, 5, 4, 9, 9)
    adj = (torch.rand(3, 5, 5) > 0.5).float()
    logits, x_l = model(fov, adj)
    assert logits.shape == (3, 5, 5) and x_l.shape == (3, 5, 64)


def test_x_l_sees_neighbours_within_radius_only():
    torch.manual_seed(1)
    grid = GridMap.empty(30)
    spec = FeatureSpec(fov=5, comm_radius=4.0)
    model = GnnNar(NarConfig(features=spec, hops=2)).eval()
    goals = [(29, 29), (13, 13), (29, 0)]  # agent 1's goal in view: its own window changes as it moves

    def x_l(positions):
        fov, adj = state_features(grid, positions, goals, spec)
        with torch.no_grad():
            return model.features(torch.from_numpy(fov)[None], torch.from_numpy(adj)[None])[0].numpy()

    base = x_l([(10, 10), (13, 10), (25, 25)])
    # Agent 1 moves but stays within radius 4 of agent 0 and outside agent 0's field of view (5x5: +-2):
    # only the graph can carry the change.
    near = x_l([(10, 10), (13, 12), (25, 25)])
    assert np.abs(base[0] - near[0]).max() > 0
    # Agent 2 moves far away, never within radius of agent 0 (nor of agent 1): agent 0's X_L is unchanged.
    far = x_l([(10, 10), (13, 10), (26, 25)])
    np.testing.assert_array_equal(base[0], far[0])
