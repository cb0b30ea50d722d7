"""What the fleet looks like: the markers of a MAPF state as plain data, for RViz2 and Foxglove.

ROS-free: ``fleet_markers`` turns the map, a ``mapf/state`` payload and (when it answers that state) the
``mapf/joint_action`` into ``MarkerSpec`` records; nodes/fleet_view.py copies them into a
visualization_msgs/MarkerArray. Every array is complete (map, robots, goals, next cells), so the last one
alone, latched, draws the whole scene. Positions are metres in the map frame (cell centres:
``origin + (x + 0.5, y + 0.5) * cell_size``, DESIGN.md section 2); each robot keeps one colour everywhere.

Namespaces (ids: the robot's index, 0 for the map's):
- ``floor`` one flat cube under the map; ``grid`` a line list of the cell borders;
  ``obstacles`` a cube list, one cube per obstacle cell (deleted when the map has none);
- ``robots`` a cylinder per robot on its state cell, ``labels`` its name above it;
- ``goals`` a flat, half-transparent square on each robot's goal;
- ``next_cells`` a flat square on the cell the joint action sends the robot to (deleted while there is
  no joint action for this state, or the episode is done);
- ``paths`` a line strip through the cells the planner's whole plan (``mapf/plan``) still puts the robot
  on, from its state cell on (deleted while no plan answers this state, and where the robot has no move
  left: only the CBS expert publishes plans; the GNN-NAR, the LLM and the fusion decide step by step);
- ``bodies`` (only with ``body_frames``) an arrow in each robot's own TF frame ``<robot>/base_link``,
  frame-locked, so the viewer moves it with the live mocap pose.

Under ``execution: tpg`` a state is only a window request, and the robots move on one by one: with the
``mapf/progress`` of the state's episode and step, each robot stands on its cell there (not the state's), its
``next_cells`` square is its target (deleted while it holds), its path runs through the rest of its visits of the
window (``mapf/window`` of that step: ``tpg_scene``), and the label of a robot that waits says for whom.

A lifelong state (``mode: lifelong``, with ``tasks``, ``offline``, ``blocked``) changes three things: a robot's
goal is drawn only while it has a task (deleted otherwise: its goal is then its own cell), labelled with the
task id (``goal_labels``); an offline robot is grey everywhere (body, arrow) and its label says
"<robot> (offline)"; ``blocked`` is a cube list of the cells blocked for the others (deleted when none). An
episode's markers are as they were: no ``goal_labels`` or ``blocked`` namespace at all.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass, field
from typing import Optional, Sequence

from .grid import ACTION_DELTAS, GridMap
from .tpg import path_visits

# Marker types and actions, named as visualization_msgs/Marker has them.
ARROW, CUBE, SPHERE, CYLINDER, LINE_STRIP, LINE_LIST, CUBE_LIST = 0, 1, 2, 3, 4, 5, 6
TEXT_VIEW_FACING = 9
ADD, DELETE = 0, 2

Point = tuple[float, float, float]
Colour = tuple[float, float, float, float]   # r, g, b, a in [0, 1]

# Distinct, colour-blind-friendly first colours (Okabe-Ito, then Tableau); golden-ratio hues beyond them.
PALETTE: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.447, 0.698), (0.835, 0.369, 0.0), (0.0, 0.620, 0.451), (0.800, 0.475, 0.655),
    (0.941, 0.894, 0.259), (0.337, 0.706, 0.914), (0.902, 0.624, 0.0), (0.580, 0.404, 0.741),
    (0.549, 0.337, 0.294), (0.498, 0.498, 0.498),
)
FLOOR_COLOUR: Colour = (0.93, 0.93, 0.93, 1.0)
GRID_COLOUR: Colour = (0.55, 0.55, 0.55, 1.0)
OBSTACLE_COLOUR: Colour = (0.2, 0.2, 0.2, 1.0)
LABEL_COLOUR: Colour = (0.1, 0.1, 0.1, 1.0)
OFFLINE_COLOUR: Colour = (0.6, 0.6, 0.6, 1.0)
BLOCKED_COLOUR: Colour = (0.85, 0.15, 0.15, 0.35)


@dataclass(frozen=True)
class MarkerSpec:
    """One visualization_msgs/Marker, without ROS: ``position`` is the pose's, ``points`` the list types'."""

    ns: str
    id: int
    type: int
    frame_id: str
    action: int = ADD
    position: Point = (0.0, 0.0, 0.0)
    scale: Point = (1.0, 1.0, 1.0)
    colour: Colour = (1.0, 1.0, 1.0, 1.0)
    points: tuple[Point, ...] = field(default_factory=tuple)
    text: str = ""
    frame_locked: bool = False


def robot_colour(index: int, alpha: float = 1.0) -> Colour:
    """The colour of robot ``index``: the palette first, then hues spread by the golden ratio."""
    if index < len(PALETTE):
        r, g, b = PALETTE[index]
    else:
        r, g, b = colorsys.hsv_to_rgb(((index - len(PALETTE)) * 0.618033988749895) % 1.0, 0.75, 0.9)
    return (r, g, b, alpha)


def map_markers(grid: GridMap, frame_id: str) -> list[MarkerSpec]:
    """Floor, cell borders and obstacles of the map."""
    s = grid.cell_size
    x0, y0 = grid.origin
    w, h = grid.width * s, grid.height * s
    floor = MarkerSpec("floor", 0, CUBE, frame_id, position=(x0 + w / 2, y0 + h / 2, -0.005),
                       scale=(w, h, 0.01), colour=FLOOR_COLOUR)
    lines: list[Point] = []
    for i in range(grid.width + 1):
        lines += [(x0 + i * s, y0, 0.001), (x0 + i * s, y0 + h, 0.001)]
    for j in range(grid.height + 1):
        lines += [(x0, y0 + j * s, 0.001), (x0 + w, y0 + j * s, 0.001)]
    borders = MarkerSpec("grid", 0, LINE_LIST, frame_id, scale=(0.01 * s, 0.0, 0.0), colour=GRID_COLOUR,
                         points=tuple(lines))
    cells = tuple((*grid.cell_centre(c), 0.25 * s) for c in grid.obstacles())
    # RViz warns about a list marker without points: no obstacles, no marker.
    obstacles = MarkerSpec("obstacles", 0, CUBE_LIST, frame_id, action=ADD if cells else DELETE,
                           scale=(s, s, 0.5 * s), colour=OBSTACLE_COLOUR, points=cells)
    return [floor, borders, obstacles]


def next_cells(state: dict, joint_action: Optional[dict]) -> Optional[list[tuple[int, int]]]:
    """The cells the joint action sends the robots to, or None when it does not answer this state."""
    if joint_action is None or state["done"]:
        return None
    if (joint_action["episode"], joint_action["step"]) != (state["episode"], state["step"]):
        return None
    return [(x + ACTION_DELTAS[a][0], y + ACTION_DELTAS[a][1])
            for (x, y), a in zip(state["positions"], joint_action["actions"])]


def planned_paths(state: dict, plan: Optional[dict]) -> Optional[list[list[tuple[int, int]]]]:
    """Each robot's remaining planned cells from its state cell on, or None when the plan does not start
    from this state (another step or episode, or cells the robots are not on: a stale plan)."""
    if plan is None or state["done"]:
        return None
    if (plan["episode"], plan["step"]) != (state["episode"], state["step"]):
        return None
    paths = [[(int(c[0]), int(c[1])) for c in p] for p in plan["paths"]]
    if len(paths) != len(state["positions"]) or any(
            p[0] != tuple(cell) for p, cell in zip(paths, state["positions"])):
        return None
    return paths


@dataclass(frozen=True)
class TpgScene:
    """Where the robots are in a TPG window: cell, target (None: it holds), the cells still to visit (from its
    cell on; None: no window of this step) and whom it waits for, per robot."""

    cells: list
    targets: list
    paths: Optional[list]
    waits: list


def tpg_scene(state: dict, progress: Optional[dict], window: Optional[dict] = None) -> Optional[TpgScene]:
    """The scene of an ``execution: tpg`` state from its ``mapf/progress`` (None: not a TPG state, no progress
    of its episode and step, or the episode is done) and, for the paths, the ``mapf/window`` of that step.

    A robot's place in the window is its visit ``progress[i]`` of the graph grid_state built, which is the
    window path's visits, led by the cell it came from where it was still moving when the window came
    (core/tpg_clock.on_window): the path drawn starts from the robot's cell either way."""
    if state.get("execution") != "tpg" or progress is None or state["done"] or progress.get("done"):
        return None
    if (progress["episode"], progress["step"]) != (state["episode"], state["step"]):
        return None
    n = len(state["positions"])
    if any(len(progress.get(k) or ()) != n for k in ("cells", "targets", "progress")):
        return None   # not this fleet's progress (the schema does not tie the lengths together)
    cells = [tuple(c) for c in progress["cells"]]
    targets = [None if t is None else tuple(t) for t in progress["targets"]]
    paths = None
    if window is not None and (window["episode"], window["step"]) == (state["episode"], state["step"]) \
            and len(window["paths"]) == n:
        paths = []
        for i, p in enumerate(window["paths"]):
            visits, k = path_visits(p)[0], int(progress["progress"][i])
            if k < len(visits) and visits[k] == cells[i]:
                rest = visits[k:]
            elif 0 < k <= len(visits) and visits[k - 1] == cells[i]:
                rest = visits[k - 1:]                       # the graph's visits were led by the cell it came from
            else:
                rest = [cells[i]] + (visits if k == 0 else [])
            paths.append(rest)
    waits = progress.get("waiting_for") or []
    return TpgScene(cells, targets, paths, [list(waits[i]) if i < len(waits) else [] for i in range(n)])


def fleet_markers(grid: GridMap, robots: Sequence[str], state: dict, joint_action: Optional[dict] = None,
                  frame_id: str = "map", body_frames: bool = False, plan: Optional[dict] = None,
                  progress: Optional[dict] = None, window: Optional[dict] = None) -> list[MarkerSpec]:
    """Every marker of the scene: the map, then per robot its body, label, goal, next cell and path (and in a
    lifelong state the goals' task ids, offline robots in grey and the blocked cells; under TPG the robots
    where ``progress`` has them, see ``tpg_scene``)."""
    s = grid.cell_size
    height = 0.3 * s
    scene = tpg_scene(state, progress, window)
    if scene is not None:
        cells, targets, paths = scene.cells, scene.targets, scene.paths
    else:
        cells = [tuple(c) for c in state["positions"]]
        targets, paths = next_cells(state, joint_action), planned_paths(state, plan)
    specs = map_markers(grid, frame_id)
    lifelong = state.get("mode") == "lifelong"
    tasks = state.get("tasks") or [None] * len(robots)
    offline = set(state.get("offline") or ())
    for i, name in enumerate(robots):
        away = lifelong and name in offline
        colour = OFFLINE_COLOUR if away else robot_colour(i)
        label = f"{name} (offline)" if away else name
        if scene is not None and scene.waits[i] and not away:
            label = f"{name} (waits for {', '.join(scene.waits[i])})"
        x, y = grid.cell_centre(cells[i])
        specs += [
            MarkerSpec("robots", i, CYLINDER, frame_id, position=(x, y, height / 2),
                       scale=(0.6 * s, 0.6 * s, height), colour=colour),
            MarkerSpec("labels", i, TEXT_VIEW_FACING, frame_id, position=(x, y, height + 0.15 * s),
                       scale=(0.0, 0.0, 0.25 * s), colour=LABEL_COLOUR, text=label),
        ]
        specs += goal_markers(grid, i, state["goals"][i], tasks[i] if lifelong else "", frame_id)
        if targets is None or targets[i] is None:
            specs.append(MarkerSpec("next_cells", i, CUBE, frame_id, action=DELETE))
        else:
            nx, ny = grid.cell_centre(targets[i])
            specs.append(MarkerSpec("next_cells", i, CUBE, frame_id, position=(nx, ny, 0.01),
                                    scale=(0.4 * s, 0.4 * s, 0.02), colour=robot_colour(i, 0.85)))
        path = paths[i] if paths is not None else []
        # A line strip needs two points (RViz warns about fewer): a robot with no move left draws none.
        if len(path) < 2:
            specs.append(MarkerSpec("paths", i, LINE_STRIP, frame_id, action=DELETE))
        else:
            specs.append(MarkerSpec("paths", i, LINE_STRIP, frame_id, scale=(0.06 * s, 0.0, 0.0),
                                    colour=robot_colour(i, 0.9),
                                    points=tuple((*grid.cell_centre(c), 0.03) for c in path)))
        if body_frames:
            # Length along the body's x axis (its heading); the viewer places it by the robot's live TF.
            specs.append(MarkerSpec("bodies", i, ARROW, f"{name}/base_link", position=(0.0, 0.0, height + 0.02),
                                    scale=(0.5 * s, 0.08 * s, 0.08 * s), colour=colour, frame_locked=True))
    if lifelong:
        cells = tuple((*grid.cell_centre(tuple(c)), 0.004) for c in state.get("blocked") or ())
        specs.append(MarkerSpec("blocked", 0, CUBE_LIST, frame_id, action=ADD if cells else DELETE,
                                scale=(0.95 * s, 0.95 * s, 0.008), colour=BLOCKED_COLOUR, points=cells))
    return specs


def goal_markers(grid: GridMap, i: int, goal, task: Optional[str], frame_id: str) -> list[MarkerSpec]:
    """Robot ``i``'s goal square; ``task``: "" in an episode (no label), a lifelong robot's task id (a label on
    its goal) or None (a lifelong robot without a task: no goal, no label)."""
    s = grid.cell_size
    if task is None:
        return [MarkerSpec("goals", i, CUBE, frame_id, action=DELETE),
                MarkerSpec("goal_labels", i, TEXT_VIEW_FACING, frame_id, action=DELETE)]
    gx, gy = grid.cell_centre(tuple(goal))
    specs = [MarkerSpec("goals", i, CUBE, frame_id, position=(gx, gy, 0.005), scale=(0.8 * s, 0.8 * s, 0.01),
                        colour=robot_colour(i, 0.45))]
    if task:
        specs.append(MarkerSpec("goal_labels", i, TEXT_VIEW_FACING, frame_id, position=(gx, gy, 0.12 * s),
                                scale=(0.0, 0.0, 0.2 * s), colour=LABEL_COLOUR, text=task))
    return specs
