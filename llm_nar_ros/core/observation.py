"""Observations for learning (numpy): each agent's field of view and the agent graph.

Field of view of agent i: a ``(channels, fov, fov)`` float32 array centred on the agent, indexed
``[channel, row, column]`` with row = dy + r and column = dx + r (r = fov // 2), so row 0 is the SOUTH edge
(y grows with the row index, as in the map frame). Channels:

- 0 obstacles: 1 on an obstacle or off the map (off-map reads as blocked);
- 1 other agents: 1 where another agent stands;
- 2 own goal: 1 on the agent's goal if it lies in view, else on the border cell where the straight line
  from the agent to its goal leaves the view (a far goal is projected onto the border).

Agent graph: ``adjacency[i, j] = 1`` when agents i != j are within the communication radius (Euclidean,
in cells), the graph the GNN's filter layers run on.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .errors import ConfigError
from .grid import Cell, GridMap

CHANNEL_OBSTACLES, CHANNEL_AGENTS, CHANNEL_GOAL = 0, 1, 2
NUM_CHANNELS = 3


def project_goal(offset: tuple[int, int], radius: int) -> tuple[int, int]:
    """Offset (dx, dy) clamped into the view: unchanged inside, else scaled onto the border square."""
    dx, dy = offset
    m = max(abs(dx), abs(dy))
    if m <= radius:
        return dx, dy
    scale = radius / m
    # Round halves away from zero (Python's round() sends them to even, which is direction-dependent).
    px, py = (int(math.copysign(math.floor(abs(v * scale) + 0.5), v)) for v in (dx, dy))
    return max(-radius, min(radius, px)), max(-radius, min(radius, py))


def field_of_view(grid: GridMap, positions: Sequence[Cell], goals: Sequence[Cell], fov: int = 9) -> np.ndarray:
    """Field of view of every agent: ``(agents, 3, fov, fov)`` float32 (see the module docstring)."""
    if fov < 1 or fov % 2 == 0:
        raise ConfigError(f"fov must be a positive odd number, got {fov}")
    r = fov // 2
    n = len(positions)
    out = np.zeros((n, NUM_CHANNELS, fov, fov), dtype=np.float32)
    # Pad the obstacle map with blocked cells so that every window slice is in range.
    padded = np.ones((grid.height + 2 * r, grid.width + 2 * r), dtype=np.float32)
    padded[r:r + grid.height, r:r + grid.width] = grid.blocked
    occupied = np.zeros_like(padded)
    for x, y in positions:
        occupied[y + r, x + r] = 1.0
    for i, ((x, y), (gx, gy)) in enumerate(zip(positions, goals)):
        out[i, CHANNEL_OBSTACLES] = padded[y:y + fov, x:x + fov]
        out[i, CHANNEL_AGENTS] = occupied[y:y + fov, x:x + fov]
        out[i, CHANNEL_AGENTS, r, r] = 0.0  # the agent itself is not an "other agent"
        px, py = project_goal((gx - x, gy - y), r)
        out[i, CHANNEL_GOAL, py + r, px + r] = 1.0
    return out


def agent_graph(positions: Sequence[Cell], comm_radius: float) -> np.ndarray:
    """``(agents, agents)`` float32 adjacency: 1 where two distinct agents are within ``comm_radius``."""
    pos = np.asarray(positions, dtype=np.float32).reshape(-1, 2)
    d2 = ((pos[:, None, :] - pos[None, :, :]) ** 2).sum(-1)
    adj = (d2 <= comm_radius ** 2).astype(np.float32)
    np.fill_diagonal(adj, 0.0)
    return adj
