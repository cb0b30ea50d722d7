"""MAPF instances (a map, one start and one goal per agent): validation and seeded generation."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ConfigError, MapError
from .grid import Cell, GridMap
from .movingai import read_map, read_scen

# The paper's six map settings: (side, obstacle ratio), and its agent counts.
PAPER_MAPS: tuple[tuple[int, float], ...] = ((8, 0.0), (20, 0.0), (28, 0.0), (8, 0.1), (16, 0.1), (20, 0.1))
PAPER_AGENTS: tuple[int, ...] = (2, 4, 8, 10, 16)


# The instance horizon: this many times the longest shortest path (at least the paper's 3 x side). Room for
# a complete planner's unrefined plan in dense fleets: LaCAM*'s first plan for 1,000 robots on den312d runs
# to 3.4 x the longest shortest path (455 steps, seed 0).
INSTANCE_HORIZON_FACTOR = 4


@dataclass(frozen=True)
class MAPFInstance:
    grid: GridMap
    starts: tuple[Cell, ...]
    goals: tuple[Cell, ...]
    source: str = ""  # where it came from, for error messages and reports

    def __post_init__(self) -> None:
        object.__setattr__(self, "starts", tuple(tuple(map(int, s)) for s in self.starts))
        object.__setattr__(self, "goals", tuple(tuple(map(int, g)) for g in self.goals))
        self.validate()

    @property
    def num_agents(self) -> int:
        return len(self.starts)

    @property
    def t_max(self) -> int:
        """The paper's episode limit: three times the map side (the longer side for a rectangle)."""
        return 3 * max(self.grid.width, self.grid.height)

    def shortest_path_lengths(self) -> list[int]:
        """Each agent's shortest start-goal distance on the map (-1: unreachable)."""
        return [self.grid.distance_list(g)[self.grid.index(s)] for s, g in zip(self.starts, self.goals)]

    def horizon(self, factor: int = INSTANCE_HORIZON_FACTOR) -> int:
        """A limit tied to the instance: ``factor`` x its longest shortest path, at least the paper's 3 x side.
        On maze-32-32-2 some agent's shortest path is up to 139 steps, longer than 3 x 32 = 96: there no
        plan can reach every goal within the paper's limit."""
        return max(self.t_max, factor * max(self.shortest_path_lengths()))

    def validate(self) -> None:
        """Raise ``MapError`` naming the agent for any start/goal that makes the instance ill-posed."""
        where = self.source or self.grid.name or "instance"
        grid = self.grid
        if len(self.starts) != len(self.goals):
            raise MapError(f"{where}: {len(self.starts)} starts but {len(self.goals)} goals")
        if len(self.starts) == 0:
            raise MapError(f"{where}: no agents")
        free = int((~grid.blocked).sum())
        if len(self.starts) > free:
            raise MapError(f"{where}: {len(self.starts)} agents but only {free} free cells")
        for what, cells in (("start", self.starts), ("goal", self.goals)):
            seen: dict[Cell, int] = {}
            for agent, cell in enumerate(cells):
                if not grid.in_bounds(cell):
                    raise MapError(f"{where}: agent {agent}: {what} {cell} is outside the "
                                   f"{grid.width}x{grid.height} map", agent)
                if not grid.is_free(cell):
                    raise MapError(f"{where}: agent {agent}: {what} {cell} is on an obstacle", agent)
                if cell in seen:
                    raise MapError(f"{where}: agents {seen[cell]} and {agent} share the {what} {cell}", agent)
                seen[cell] = agent
        label = grid.components()
        for agent, (s, g) in enumerate(zip(self.starts, self.goals)):
            if label[s[1], s[0]] != label[g[1], g[0]]:
                raise MapError(f"{where}: agent {agent}: goal {g} is unreachable from start {s}", agent)


def cell_name(side: int, obstacle_ratio: float, num_agents: int) -> str:
    """The name of a generated-map cell: ``(8, 0.1, 4)`` -> ``8x8-10pct-4a``."""
    return f"{side}x{side}-{round(obstacle_ratio * 100)}pct-{num_agents}a"


def parse_cell_name(name: str) -> tuple[int, float, int]:
    """``8x8-10pct-4a`` -> ``(8, 0.1, 4)``; anything else is a ``ConfigError`` (a ``ValueError``) that quotes it."""
    m = re.fullmatch(r"(\d+)x\1-(\d+)pct-(\d+)a", name.strip())
    if not m:
        raise ConfigError(f"{name!r} is not a cell name like 8x8-0pct-4a")
    return int(m.group(1)), int(m.group(2)) / 100, int(m.group(3))


def random_grid(side: int, obstacle_ratio: float, rng: np.random.Generator, name: str = "") -> GridMap:
    """A ``side`` x ``side`` map with ``round(ratio * side^2)`` obstacles on distinct random cells."""
    if side < 1:
        raise MapError(f"map side must be >= 1, got {side}")
    if not 0.0 <= obstacle_ratio < 1.0:
        raise MapError(f"obstacle ratio must be in [0, 1), got {obstacle_ratio}")
    count = int(round(obstacle_ratio * side * side))
    blocked = np.zeros(side * side, dtype=bool)
    blocked[rng.choice(side * side, size=count, replace=False)] = True
    return GridMap(blocked.reshape(side, side), name=name)


def random_instance(grid: GridMap, num_agents: int, rng: np.random.Generator, source: str = "") -> MAPFInstance:
    """Distinct free starts and distinct free goals, all in the map's largest connected component."""
    label = grid.components()
    if label.max() < 0:
        raise MapError(f"{source or grid.name}: the map has no free cell")
    sizes = np.bincount(label[label >= 0])
    biggest = int(np.argmax(sizes))
    cells = [c for c in grid.free_cells() if label[c[1], c[0]] == biggest]
    if num_agents > len(cells):
        raise MapError(f"{source or grid.name}: {num_agents} agents but the largest connected component has "
                       f"{len(cells)} free cells")
    starts = rng.choice(len(cells), size=num_agents, replace=False)
    goals = rng.choice(len(cells), size=num_agents, replace=False)
    return MAPFInstance(grid, tuple(cells[i] for i in starts), tuple(cells[i] for i in goals), source=source)


def generate_instance(side: int, obstacle_ratio: float, num_agents: int, seed: int) -> MAPFInstance:
    """The paper's setting: a seeded random square map and seeded starts and goals on it."""
    rng = np.random.default_rng(seed)
    name = f"random-{side}-{side}-{int(round(obstacle_ratio * 100))}-seed{seed}"
    grid = random_grid(side, obstacle_ratio, rng, name=name)
    return random_instance(grid, num_agents, rng, source=name)


def load_instance(map_path: str | Path, scen_path: str | Path, num_agents: int | None = None) -> MAPFInstance:
    """The first ``num_agents`` agents of a MovingAI scenario (all of them when None)."""
    grid = read_map(map_path)
    entries = read_scen(scen_path, grid)
    if num_agents is not None:
        if num_agents < 1:
            raise MapError(f"{scen_path}: agent count must be >= 1, got {num_agents}")
        if num_agents > len(entries):
            raise MapError(f"{scen_path}: asked for {num_agents} agents, the scenario has {len(entries)}")
        entries = entries[:num_agents]
    try:
        return MAPFInstance(grid, tuple(e.start for e in entries), tuple(e.goal for e in entries),
                            source=str(scen_path))
    except MapError as exc:
        if exc.agent is None:
            raise
        # Point at the scenario line of the agent at fault.
        raise MapError(f"{exc} (line {entries[exc.agent].line})", exc.agent) from None
