"""The paper's prompts for MAPF (its Fig. 4), in this project's coordinates.

Three parts, so that what never changes during an episode comes first (a backend can keep the key/value
cache of that prefix between steps):

- ``system_prompt(grid)``: the LLM's role as the MAPF solver, the rules, the answer format, and the map of
  the episode: the text map ('@' obstacle, '.' free; top row first) with a legend that matches DESIGN.md
  (x to the east, y to the north, (0, 0) the lower-left cell — the paper's own legend, "the lower-right
  cell is (0, 7)", contradicts its map) and the obstacle coordinate list;
- ``step_prompt(positions, goals, step, t_max)``: the per-step scene: every agent's position and goal, the
  map reminder and the agent coordinate list, and the requested answer;
- agents are numbered from 1 in every text, as in the paper; ``Agent i`` is index ``i - 1`` everywhere else.

Text is deterministic for a given state (golden tests pin it).
"""

from __future__ import annotations

from typing import Sequence

from ..core.grid import ACTION_DELTAS, ACTIONS, Cell, GridMap


def _cell(c: Cell) -> str:
    return f"({c[0]}, {c[1]})"


def map_text(grid: GridMap) -> str:
    """The map block: legend, rows (top row first) and the obstacle coordinates."""
    w, h = grid.width, grid.height
    obstacles = " ".join(_cell(c) for c in sorted(grid.obstacles(), key=lambda c: (c[1], c[0]))) or "none"
    return "\n".join([
        f"The map has {w} columns and {h} rows. '@' denotes a cell with an obstacle that an agent cannot "
        "pass, and '.' denotes an empty cell that an agent can pass.",
        f"Cells are (x, y): x is the column, counted from 0 at the left edge to {w - 1} at the right edge; "
        f"y is the row, counted from 0 at the bottom edge to {h - 1} at the top edge. The lower-left cell is "
        f"(0, 0), the lower-right cell is ({w - 1}, 0) and the upper-left cell is (0, {h - 1}). The rows "
        f"below are printed from the top (y = {h - 1}) to the bottom (y = 0):",
        *grid.to_rows(),
        f"The coordinates of the obstacles: {obstacles}.",
    ])


def system_prompt(grid: GridMap) -> str:
    return "\n".join([
        "You are the path planner of a team of robots (agents) on a grid map: a multi-agent path finding "
        "(MAPF) solver. Each step you choose one move for every agent so that every agent reaches its goal "
        "in as few steps as possible.",
        "Moves: up (y + 1), down (y - 1), left (x - 1), right (x + 1), stay.",
        "Rules: an agent cannot leave the map or enter an obstacle; two agents cannot enter the same cell, "
        "and two agents cannot swap cells. A move that breaks a rule becomes stay. An agent on its goal "
        "should stay unless it must make way.",
        "Answer with exactly one line per agent, in order, and nothing else, for example:",
        "Agent 1: up",
        "Agent 2: stay",
        "",
        map_text(grid),
    ])


def step_prompt(positions: Sequence[Cell], goals: Sequence[Cell], step: int, t_max: int) -> str:
    lines = [f"Step {step} of at most {t_max}."]
    for i, (p, g) in enumerate(zip(positions, goals), start=1):
        if tuple(p) == tuple(g):
            lines.append(f"Agent {i} is at {_cell(p)}, which is its goal.")
        else:
            lines.append(f"Agent {i} is at {_cell(p)}, wants to go to {_cell(g)}.")
    lines += [
        "The map is the one given above.",
        "The coordinates of the agents: " + " ".join(_cell(p) for p in positions) + ".",
        f"Give the next move of each of the {len(positions)} agents, one line each: "
        "Agent i: up, down, left, right or stay.",
    ]
    return "\n".join(lines)



# ------------------------------------------------------------------------------------ local prompts (fleets)
LOCAL_RADIUS = 3   # the window is (2r + 1) x (2r + 1) cells around the agent


def local_system_prompt() -> str:
    """The rules and answer format without a map: the same text for every agent and step (cached)."""
    return "\n".join([
        "You are the path planner of one robot (agent) in a team on a grid map. Each step you choose the next "
        "move of your agent so that it reaches its goal in as few steps as possible.",
        "Moves: up (y + 1), down (y - 1), left (x - 1), right (x + 1), stay.",
        "Rules: an agent cannot leave the map or enter an obstacle; two agents cannot enter the same cell, "
        "and two agents cannot swap cells. A move that breaks a rule becomes stay. An agent on its goal "
        "should stay unless it must make way.",
        "You see the map around your agent, top row first: '@' an obstacle, '#' outside the map, '.' a free "
        "cell, 'A' your agent, 'a' another agent. Answer with one line: Agent i: up, down, left, right or stay.",
    ])


def _offset(d: int, pos: str, neg: str) -> str:
    return f"{abs(d)} {pos if d > 0 else neg}" if d else ""


def next_cells_line(grid: GridMap, positions: Sequence[Cell], goals: Sequence[Cell], agent: int) -> str:
    """What each move of ``agent`` runs into, in words: the window's four cells around 'A' spelled out (a small
    model reads "up Agent 6 (on its goal)" where it misses an 'a' one text row above)."""
    x, y = map(int, positions[agent])
    occupied = {tuple(map(int, p)): j for j, p in enumerate(positions)}
    parts = []
    for word, (dx, dy) in zip(ACTIONS[1:], ACTION_DELTAS[1:]):   # up, down, left, right: not stay
        c = (x + dx, y + dy)
        if not grid.in_bounds(c):
            what = "outside the map"
        elif not grid.is_free(c):
            what = "an obstacle"
        elif c in occupied:
            j = occupied[c]
            home = tuple(map(int, goals[j])) == c
            what = f"Agent {j + 1}" + (" (on its goal)" if home else "")
        else:
            what = "free"
        parts.append(f"{word} {what}")
    return "Next to it: " + ", ".join(parts) + "."


def local_step_prompt(grid: GridMap, positions: Sequence[Cell], goals: Sequence[Cell], agent: int, step: int,
                      t_max: int, radius: int = LOCAL_RADIUS, next_cells: bool = False) -> str:
    """Agent ``agent`` (an index)'s view, kept short (every agent's is prefilled every step): its position and
    goal, the window of the map around it (top row first) and the agents in it; with ``next_cells`` (the
    ``local-next`` prompt) also ``next_cells_line``."""
    x, y = map(int, positions[agent])
    g = tuple(map(int, goals[agent]))
    occupied = {tuple(map(int, p)): j for j, p in enumerate(positions)}
    rows, near = [], []
    for yy in range(y + radius, y - radius - 1, -1):
        row = []
        for xx in range(x - radius, x + radius + 1):
            c = (xx, yy)
            if not grid.in_bounds(c):
                row.append("#")
            elif c == (x, y):
                row.append("A")
            elif c in occupied:
                row.append("a")
                near.append(occupied[c])
            else:
                row.append("." if grid.is_free(c) else "@")
        rows.append("".join(row))
    where = ", ".join(w for w in (_offset(g[0] - x, "right", "left"), _offset(g[1] - y, "up", "down")) if w)
    goal = "on its goal" if (x, y) == g else f"goal {_cell(g)}: {where}"
    lines = [f"Step {step}/{t_max}. Agent {agent + 1} at {_cell((x, y))}, {goal}.",
             f"Around it (x {x - radius} to {x + radius}, y {y + radius} down to {y - radius}):", *rows]
    if near:
        lines.append("Near: " + ", ".join(f"Agent {j + 1} at {_cell(positions[j])}" for j in sorted(near)) + ".")
    if next_cells:
        lines.append(next_cells_line(grid, positions, goals, agent))
    return "\n".join(lines)
