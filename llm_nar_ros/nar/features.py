"""The GNN-NAR's inputs for one MAPF state (numpy, torch-free).

Per agent, a ``(channels, fov, fov)`` float32 window (rows to the north, as ``core.observation``):

- 0 obstacles (off the map reads as blocked), 1 other agents, 2 own goal projected onto the border when far
  (the three channels of ``core.observation.field_of_view``, the paper's / Li et al.'s input);
- 3 cost-to-go (optional, ``cost_to_go=True``): for each cell in view, how much closer to the agent's goal
  that cell is than the agent's own cell (true shortest-path distances on the map, not Manhattan), as
  (d(cell) - d(agent)) / (r + 1) clipped to [-1, 1]; obstacles and cells that cannot reach the goal read 1.
  It is the channel that tells a CNN which way round an obstacle is shorter; its effect is measured in
  ``bench/results/nar-ablation.md``.

Plus the agent graph: ``adjacency[i, j] = 1`` for distinct agents within ``comm_radius`` cells.
States are validated first: an agent off the map or on an obstacle raises ``MapError`` naming the agent.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..core.errors import MapError
from ..core.grid import Cell, GridMap
from ..core.observation import agent_graph, field_of_view


@dataclass(frozen=True)
class FeatureSpec:
    """What the network sees; stored in the model configuration so inputs always match the weights."""

    fov: int = 9
    cost_to_go: bool = True
    comm_radius: float = 5.0

    @property
    def channels(self) -> int:
        return 4 if self.cost_to_go else 3


class GoalDistances:
    """Shortest-path distance maps to each goal of an instance, computed once per episode."""

    def __init__(self, grid: GridMap, goals: Sequence[Cell]):
        check_positions(grid, goals, "goal")
        self.grid = grid
        self.goals = [tuple(g) for g in goals]
        # (agents, H, W) int32; -1 where a cell cannot reach the goal (or is blocked)
        self.maps = np.stack([grid.distances_from(g) for g in self.goals]) if self.goals else \
            np.zeros((0, grid.height, grid.width), np.int32)
        self._padded: dict[int, np.ndarray] = {}

    def padded(self, r: int) -> np.ndarray:
        """The maps with an ``r``-wide border of -1 (cached): every window is one slice."""
        if r not in self._padded:
            n, h, w = self.maps.shape
            out = np.full((n, h + 2 * r, w + 2 * r), -1, dtype=np.int32)
            out[:, r:r + h, r:r + w] = self.maps
            self._padded[r] = out
        return self._padded[r]

    def at(self, agent: int, cell: Cell) -> int:
        return int(self.maps[agent, cell[1], cell[0]])


def check_positions(grid: GridMap, positions: Sequence[Cell], what: str = "position") -> None:
    """Raise ``MapError`` naming the first agent whose cell is off the map or on an obstacle."""
    for agent, cell in enumerate(positions):
        if not grid.in_bounds(cell):
            raise MapError(f"agent {agent}: {what} {tuple(cell)} is outside the {grid.width}x{grid.height} map",
                           agent)
        if not grid.is_free(cell):
            raise MapError(f"agent {agent}: {what} {tuple(cell)} is on an obstacle", agent)


def cost_to_go_windows(dist: GoalDistances, positions: Sequence[Cell], fov: int) -> np.ndarray:
    """``(agents, fov, fov)`` float32: (d(cell) - d(agent)) / (r + 1) clipped to [-1, 1]; 1 where blocked.

    Negative is closer to the goal: a neighbour one step closer reads -1 / (r + 1).
    """
    r = fov // 2
    padded = dist.padded(r)
    win = np.stack([padded[i, y:y + fov, x:x + fov] for i, (x, y) in enumerate(positions)])
    own = np.array([dist.maps[i, y, x] for i, (x, y) in enumerate(positions)], dtype=np.int32)
    rel = (win - own[:, None, None]).astype(np.float32) / (r + 1)
    np.clip(rel, -1.0, 1.0, out=rel)
    rel[win < 0] = 1.0
    return rel


def state_features(grid: GridMap, positions: Sequence[Cell], goals: Sequence[Cell], spec: FeatureSpec,
                   dist: GoalDistances | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The network's inputs for one state: ``fov (agents, C, F, F)`` and ``adjacency (agents, agents)``."""
    positions = [tuple(map(int, p)) for p in positions]
    check_positions(grid, positions)
    if len(goals) != len(positions):
        raise MapError(f"{len(positions)} positions but {len(goals)} goals")
    if dist is None:  # with a GoalDistances the goals were checked once, when it was built
        check_positions(grid, goals, "goal")
    obs = field_of_view(grid, positions, goals, spec.fov)
    if spec.cost_to_go:
        if dist is None:
            dist = GoalDistances(grid, goals)
        obs = np.concatenate([obs, cost_to_go_windows(dist, positions, spec.fov)[:, None]], axis=1)
    return obs, agent_graph(positions, spec.comm_radius)
