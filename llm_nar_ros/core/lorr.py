"""League of Robot Runners problem files, read as LoRR writes them.

A problem is a JSON file naming, relative to itself, a ``mapFile`` (``type octile`` header; ``@`` and ``T``
obstacles, ``.``, ``E`` emitters and ``S`` service points free), an ``agentFile`` (a count, then one start per
line) and a ``taskFile`` (a count, then one task per line: errand locations separated by commas, in order),
with ``teamSize`` and ``numTasksReveal``. Locations are linearised ``row * width + col`` with row 0 at the TOP
of the map; our cells count y to the north, so ``y = height - 1 - row``. Lines starting with ``#`` (LoRR 2026's
version line) are comments. Every error names the file and the line.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import MapError
from .grid import Cell, GridMap
from .tasks import GoalRefused, Task, goal_refusal

LORR_FREE = frozenset(".ES")
LORR_BLOCKED = frozenset("@T")
REQUIRED_KEYS = ("mapFile", "agentFile", "taskFile", "teamSize", "numTasksReveal")


@dataclass(frozen=True)
class LorrProblem:
    grid: GridMap
    starts: tuple[Cell, ...]
    tasks: tuple[Task, ...]
    team_size: int
    num_tasks_reveal: float
    source: str
    extra: dict = field(default_factory=dict)   # the keys we do not act on (delayConfig, agentCounter, ...)

    @property
    def reveal_count(self) -> int:
        """Tasks kept revealed in the pool: ``numTasksReveal`` x ``teamSize`` (at least one)."""
        return max(1, int(round(self.num_tasks_reveal * self.team_size)))


def read_lorr_map(path: str | Path) -> GridMap:
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"{path}: cannot read map file ({exc})") from exc
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip() != "map":
        line = lines[i].strip()
        i += 1
        if not line:
            continue
        key, _, value = line.partition(" ")
        if key not in ("type", "height", "width"):
            raise MapError(f"{path}:{i}: unexpected header line {line!r} (expected type/height/width/map)")
        header[key] = value.strip()
    if i == len(lines):
        raise MapError(f"{path}: no 'map' line: not a LoRR/MovingAI map file")
    try:
        height, width = int(header["height"]), int(header["width"])
    except KeyError as exc:
        raise MapError(f"{path}: header lacks {exc.args[0]!r}") from None
    except ValueError:
        raise MapError(f"{path}: header height/width are not integers: {header}") from None
    rows = lines[i + 1:i + 1 + height]
    if len(rows) < height:
        raise MapError(f"{path}: header says height {height}, file has {len(rows)} map rows")
    blocked = np.zeros((height, width), dtype=bool)
    for r, row in enumerate(rows):
        line_no = i + 2 + r
        if len(row) != width:
            raise MapError(f"{path}:{line_no}: row has {len(row)} cells, header says width {width}")
        for c, ch in enumerate(row):
            if ch in LORR_BLOCKED:
                blocked[height - 1 - r, c] = True
            elif ch not in LORR_FREE:
                raise MapError(f"{path}:{line_no}: column {c + 1}: unknown map symbol {ch!r} "
                               f"(LoRR: {''.join(sorted(LORR_FREE | LORR_BLOCKED))})")
    return GridMap(blocked, name=path.stem)


def location_cell(grid: GridMap, location: int) -> Cell:
    """A LoRR location (``row * width + col``, row 0 on top) as our cell."""
    row, col = divmod(int(location), grid.width)
    return (col, grid.height - 1 - row)


def cell_location(grid: GridMap, cell: Cell) -> int:
    return (grid.height - 1 - cell[1]) * grid.width + cell[0]


def _numbered_lines(path: Path, what: str) -> list[tuple[int, str]]:
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"{path}: cannot read {what} file ({exc})") from exc
    out = [(n, ln.strip()) for n, ln in enumerate(text.splitlines(), 1)]
    out = [(n, ln) for n, ln in out if ln and not ln.startswith("#")]
    if not out:
        raise MapError(f"{path}: empty {what} file (expected a count on the first line)")
    n, first = out[0]
    try:
        count = int(first)
    except ValueError:
        raise MapError(f"{path}:{n}: the first line must be the number of {what}s, got {first!r}") from None
    body = out[1:]
    if count < 0 or len(body) < count:
        raise MapError(f"{path}:{n}: says {count} {what}s, the file has {len(body)}")
    return body[:count]


def _location(grid: GridMap, path: Path, line: int, text: str, what: str) -> Cell:
    try:
        loc = int(text)
    except ValueError:
        raise MapError(f"{path}:{line}: {what} {text!r} is not an integer location") from None
    if not 0 <= loc < grid.width * grid.height:
        raise GoalRefused(f"{path}:{line}: {what} {loc} is outside the {grid.width}x{grid.height} map "
                          f"(locations 0..{grid.width * grid.height - 1})", "outside the map")
    cell = location_cell(grid, loc)
    reason = goal_refusal(grid, cell)
    if reason is not None:
        raise GoalRefused(f"{path}:{line}: {what} {loc}: {reason}", reason)
    return cell


def read_lorr_problem(path: str | Path, team_size: int | None = None) -> LorrProblem:
    """The problem in ``path``; ``team_size`` takes the first so many robots instead of ``teamSize``."""
    path = Path(path)
    try:
        spec = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"{path}: cannot read LoRR problem ({exc})") from exc
    except json.JSONDecodeError as exc:
        raise MapError(f"{path}:{exc.lineno}: not JSON ({exc.msg})") from None
    if not isinstance(spec, dict):
        raise MapError(f"{path}: a LoRR problem is a JSON object, got {type(spec).__name__}")
    missing = [k for k in REQUIRED_KEYS if k not in spec]
    if missing:
        raise MapError(f"{path}: missing {', '.join(missing)} (a LoRR problem names {', '.join(REQUIRED_KEYS)})")
    for key in ("mapFile", "agentFile", "taskFile"):
        if not isinstance(spec[key], str):
            raise MapError(f"{path}: {key} must be a path string, got {spec[key]!r}")
    size, reveal = spec["teamSize"], spec["numTasksReveal"]
    if isinstance(size, bool) or not isinstance(size, int) or size < 1:
        raise MapError(f"{path}: teamSize must be a positive integer, got {size!r}")
    if isinstance(reveal, bool) or not isinstance(reveal, (int, float)) or not reveal > 0:
        raise MapError(f"{path}: numTasksReveal must be a positive number, got {reveal!r}")
    base = path.parent
    grid = read_lorr_map(base / spec["mapFile"])
    agent_path = base / spec["agentFile"]
    agent_lines = _numbered_lines(agent_path, "agent")
    if team_size is not None:
        if team_size > len(agent_lines):
            raise MapError(f"{agent_path}: asked for {team_size} robots, the file has {len(agent_lines)}")
        size = team_size
    elif size > len(agent_lines):
        raise MapError(f"{path}: teamSize {size} but {agent_path} has {len(agent_lines)} starts")
    starts, seen = [], {}
    for n, text in agent_lines[:size]:
        cell = _location(grid, agent_path, n, text, "start")
        if cell in seen:
            raise MapError(f"{agent_path}:{n}: start {text} is also robot {seen[cell]}'s (line of robot "
                           f"{seen[cell]})")
        seen[cell] = len(starts)
        starts.append(cell)
    task_path = base / spec["taskFile"]
    tasks = []
    for n, text in _numbered_lines(task_path, "task"):
        parts = [p.strip() for p in text.split(",") if p.strip()]
        if not parts:
            raise MapError(f"{task_path}:{n}: a task with no errand")
        tasks.append(Task(len(tasks), tuple(_location(grid, task_path, n, p, "errand") for p in parts)))
    if not tasks:
        raise MapError(f"{task_path}: no task")
    extra = {k: v for k, v in spec.items() if k not in REQUIRED_KEYS}
    return LorrProblem(grid, tuple(starts), tuple(tasks), size, float(reveal), str(path), extra)
