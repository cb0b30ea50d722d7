"""The fleet's shared configuration (the ``/**`` block of a per-map params file), validated.

ROS 2 parameters cannot hold nested lists, so cells are flat integer lists ``[x0, y0, x1, y1, ...]`` in the
map frame (x east, y north, (0, 0) the lower-left cell). Every error names the parameter and the file.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from .errors import ConfigError, MapError
from .grid import Cell, GridMap
from .instance import MAPFInstance

# name -> (type, description). Shared by every node; node knobs live in the nodes' own sections.
FLEET_PARAMETERS: dict[str, tuple[type, str]] = {
    "map_rows": (list, "map rows, top row first: '.' free, '@' obstacle"),
    "cell_size": (float, "edge of one grid cell in metres (> 0)"),
    "map_origin": (list, "[x, y] of the map's lower-left corner in the map frame, metres"),
    "robots": (list, "robot names, one per agent; topics are <robot>/cmd_vel and mocap/<robot>/pose"),
    "starts": (list, "start cells as a flat list [x0, y0, x1, y1, ...]"),
    "goals": (list, "goal cells as a flat list [x0, y0, x1, y1, ...]"),
    "t_max": (int, "episode step limit; 0 means the paper's 3 x map side"),
    "fleet_id": (str, "id of this graph's fleet, carried by state, actions, events and heartbeats; messages of "
                      "another fleet are ignored ('' = 'default'; scripts/bringup.sh makes one per run)"),
    "geofence_margin": (float, "a robot farther than this (metres) outside the map is stopped and the episode "
                               "fails (0 = half a cell)"),
    "pose_topics": (str, "how poses travel: 'per_robot' (sim/<robot>/pose, mocap/<robot>/pose, one PoseStamped "
                         "each) or 'fleet' (sim/poses, mocap/poses: one PoseArray per frame in `robots` order, an "
                         "untracked robot's entry NaN), for fleets of many robots"),
    "mode": (str, "'episode' (one episode: the goals above, ends when every robot is on its goal) or 'lifelong' "
                  "(tasks from task_manager while the fleet runs; ends on SIGINT, a step count or a duration)"),
    "execution": (str, "'lockstep' (the paper's protocol: a joint action once every robot has settled on its cell) "
                       "or 'tpg' (a temporal plan graph of the plan's window: a robot waits only for the robots "
                       "whose cells it needs)"),
}
# Keys a params file may leave out (older files), with the value they take then. Each default is safe on any
# fleet: the fleet id only tells graphs apart, the geofence then grows with the cell (half a cell), and a fleet
# whose poses come as PoseArrays sees no per-robot pose, so its episode never starts (it is never misdriven), and
# lockstep is the paper's execution.
OPTIONAL_DEFAULTS: dict[str, Any] = {"fleet_id": "", "geofence_margin": 0.0, "pose_topics": "per_robot",
                                     "mode": "episode", "execution": "lockstep"}
# Every other key has no default: the map, the cell size and the origin place every robot in metres, the robots,
# starts and goals are the fleet, and t_max ends the episode (0, written out, is the paper's 3 x map side).
# A params file without one stops every node at start-up naming the key and the file.
REQUIRED_PARAMETERS = tuple(name for name in FLEET_PARAMETERS if name not in OPTIONAL_DEFAULTS)
POSE_TOPICS = ("per_robot", "fleet")
MODES = ("episode", "lifelong")
EXECUTIONS = ("lockstep", "tpg")
DEFAULT_FLEET_ID = "default"


@dataclass(frozen=True)
class FleetConfig:
    grid: GridMap
    robots: tuple[str, ...]
    starts: tuple[Cell, ...]
    goals: tuple[Cell, ...]
    t_max: int
    source: str = ""
    fleet_id: str = DEFAULT_FLEET_ID
    geofence_margin: float = 0.5  # metres outside the map's edge
    pose_topics: str = "per_robot"  # one of POSE_TOPICS
    mode: str = "episode"           # one of MODES
    execution: str = "lockstep"     # one of EXECUTIONS

    @property
    def lifelong(self) -> bool:
        return self.mode == "lifelong"

    def outside_map(self, x: float, y: float, margin: float = 0.0) -> float:
        """How far (metres) the point is beyond the map grown by ``margin``; 0.0 inside."""
        g = self.grid
        x0, y0 = g.origin
        x1, y1 = x0 + g.width * g.cell_size, y0 + g.height * g.cell_size
        dx = max(x0 - margin - x, 0.0, x - (x1 + margin))
        dy = max(y0 - margin - y, 0.0, y - (y1 + margin))
        return float((dx * dx + dy * dy) ** 0.5)

    def outside_geofence(self, x: float, y: float) -> float:
        """How far (metres) the point is beyond the geofence (the map plus ``geofence_margin``); 0.0 inside."""
        return self.outside_map(x, y, self.geofence_margin)

    @property
    def instance(self) -> MAPFInstance:
        return MAPFInstance(self.grid, self.starts, self.goals, source=self.source)

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any], source: str = "parameters") -> "FleetConfig":
        """Validate raw parameter values; raise ``ConfigError`` naming the parameter and ``source``."""
        def fail(name: str, why: str) -> ConfigError:
            return ConfigError(f"{source}: parameter '{name}': {why}")

        values = {**OPTIONAL_DEFAULTS, **{k: v for k, v in values.items() if v is not None}}
        for name in REQUIRED_PARAMETERS:
            if name not in values or values[name] is None:
                raise fail(name, "is missing (it has no default: set it in the file's '/**' section; "
                                 "`llm-nar make-params` writes every fleet key)")
        rows = list(values["map_rows"])
        if not rows or not all(isinstance(r, str) for r in rows):
            raise fail("map_rows", "must be a non-empty list of strings")
        cell_size = values["cell_size"]
        if not isinstance(cell_size, (int, float)) or not cell_size > 0:
            raise fail("cell_size", f"must be a number > 0, got {cell_size!r}")
        origin = list(values["map_origin"])
        if len(origin) != 2 or not all(isinstance(v, (int, float)) for v in origin):
            raise fail("map_origin", f"must be [x, y] in metres, got {origin!r}")
        try:
            grid = GridMap.from_rows(rows, cell_size=float(cell_size), origin=(float(origin[0]), float(origin[1])),
                                     source=f"{source} (map_rows)")
        except MapError as exc:
            raise fail("map_rows", str(exc)) from None
        robots = tuple(values["robots"])
        if not robots or not all(isinstance(r, str) and r and r.replace("_", "").isalnum() for r in robots):
            raise fail("robots", f"must be a non-empty list of names made of letters, digits and '_', got {robots!r}")
        if len(set(robots)) != len(robots):
            raise fail("robots", f"names must be distinct, got {robots!r}")
        cells = {}
        for name in ("starts", "goals"):
            flat = list(values[name])
            if not all(isinstance(v, int) and not isinstance(v, bool) for v in flat):
                raise fail(name, "must be a flat list of integers [x0, y0, x1, y1, ...]")
            if len(flat) != 2 * len(robots):
                raise fail(name, f"has {len(flat)} numbers, expected {2 * len(robots)} (x, y per robot)")
            cells[name] = tuple((flat[2 * i], flat[2 * i + 1]) for i in range(len(robots)))
        t_max = values["t_max"]
        if not isinstance(t_max, int) or isinstance(t_max, bool) or t_max < 0:
            raise fail("t_max", f"must be an integer >= 0, got {t_max!r}")
        try:
            inst = MAPFInstance(grid, cells["starts"], cells["goals"], source=source)
        except MapError as exc:
            which = "starts or goals"
            raise fail(which, str(exc)) from None
        fleet_id = values["fleet_id"]
        if not isinstance(fleet_id, str) or (fleet_id and not all(c.isalnum() or c in "_-." for c in fleet_id)):
            raise fail("fleet_id", f"must be letters, digits, '_', '-' or '.', got {fleet_id!r}")
        margin = values["geofence_margin"]
        if not isinstance(margin, (int, float)) or isinstance(margin, bool) or not 0 <= margin < 1e6:
            raise fail("geofence_margin", f"must be a number >= 0 (metres), got {margin!r}")
        pose_topics = values["pose_topics"]
        if pose_topics not in POSE_TOPICS:
            raise fail("pose_topics", f"must be one of {', '.join(POSE_TOPICS)}, got {pose_topics!r}")
        mode = values["mode"]
        if mode not in MODES:
            raise fail("mode", f"must be one of {', '.join(MODES)}, got {mode!r}")
        execution = values["execution"]
        if execution not in EXECUTIONS:
            raise fail("execution", f"must be one of {', '.join(EXECUTIONS)}, got {execution!r}")
        return cls(grid, robots, inst.starts, inst.goals, t_max or inst.t_max, source,
                   fleet_id or DEFAULT_FLEET_ID, float(margin) or 0.5 * float(cell_size), pose_topics, mode,
                   execution)


def flatten(cells: Sequence[Cell]) -> list[int]:
    return [int(v) for c in cells for v in c]
