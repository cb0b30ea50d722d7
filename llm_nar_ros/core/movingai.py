"""MovingAI benchmark files: ``.map`` grids and ``.scen`` scenarios, read and written.

Both count rows from the TOP (y_file = row); our cells count y to the north, so every coordinate is
converted on the way in and out: ``y = height - 1 - y_file``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from .errors import MapError
from .grid import Cell, GridMap


def _is_version(text: str) -> bool:
    """A header version: a finite, non-negative number such as ``1`` or ``1.0``."""
    try:
        value = float(text)
    except ValueError:
        return False
    return math.isfinite(value) and value >= 0 and "_" not in text


def read_map(path: str | Path, *, cell_size: float = 1.0, origin: tuple[float, float] = (0.0, 0.0)) -> GridMap:
    """Read a MovingAI ``.map`` file (``type``, ``height``, ``width``, ``map`` header, then the rows)."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"{path}: cannot read map file ({exc})") from exc
    header: dict[str, str] = {}
    i = 0
    while i < len(lines):
        line = lines[i].strip()
        i += 1
        if not line:
            continue
        if line == "map":
            break
        key, _, value = line.partition(" ")
        value = value.strip()
        if key not in ("type", "height", "width", "version"):
            raise MapError(f"{path}:{i}: unexpected header line {line!r} (expected type/height/width/map)")
        if key == "type" and value != "octile":
            raise MapError(f"{path}:{i}: unknown map type {value!r} (MovingAI maps are 'type octile')")
        if key == "version" and not _is_version(value):
            raise MapError(f"{path}:{i}: version {value!r} is not a number (MovingAI files say 'version 1')")
        header[key] = value
    else:
        raise MapError(f"{path}: no 'map' line: not a MovingAI map file")
    try:
        height, width = int(header["height"]), int(header["width"])
    except KeyError as exc:
        raise MapError(f"{path}: header lacks {exc.args[0]!r}") from None
    except ValueError:
        raise MapError(f"{path}: header height/width are not integers: {header}") from None
    rows = [ln.rstrip("\r\n") for ln in lines[i:i + height]]
    if len(rows) < height:
        raise MapError(f"{path}: header says height {height}, file has {len(rows)} map rows")
    extra = [ln for ln in lines[i + height:] if ln.strip()]
    if extra:
        raise MapError(f"{path}:{i + height + 1}: {len(extra)} more rows than the header's height {height}")
    grid = GridMap.from_rows(rows, name=path.stem, cell_size=cell_size, origin=origin,
                             source=str(path), first_line=i + 1)
    if grid.width != width:
        raise MapError(f"{path}:{i + 1}: rows have {grid.width} cells, header says width {width}")
    return grid


def write_map(grid: GridMap, path: str | Path) -> None:
    path = Path(path)
    body = "\n".join(grid.to_rows())
    path.write_text(f"type octile\nheight {grid.height}\nwidth {grid.width}\nmap\n{body}\n")


@dataclass(frozen=True)
class ScenarioEntry:
    """One agent of a scenario, in OUR cell convention (y to the north)."""

    bucket: int
    map_name: str
    start: Cell
    goal: Cell
    optimal_length: float
    line: int  # line number in the file, for error messages


def read_scen(path: str | Path, grid: GridMap | None = None) -> list[ScenarioEntry]:
    """Read a MovingAI ``.scen`` file. With ``grid``, every start and goal is checked against the map."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"{path}: cannot read scenario file ({exc})") from exc
    entries: list[ScenarioEntry] = []
    for number, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        if number == 1 and line.split()[0] == "version":
            version = line[len("version"):].strip()
            if not _is_version(version):
                raise MapError(f"{path}:1: version {version!r} is not a number (MovingAI scenarios start "
                               "'version 1')")
            continue
        fields = raw.split("\t") if "\t" in raw else raw.split()
        if len(fields) != 9:
            raise MapError(f"{path}:{number}: expected 9 fields (bucket map width height sx sy gx gy length), "
                           f"got {len(fields)}")
        try:
            bucket, width, height, sx, sy, gx, gy = (int(fields[k]) for k in (0, 2, 3, 4, 5, 6, 7))
            length = float(fields[8])
        except ValueError:
            raise MapError(f"{path}:{number}: non-numeric field in {raw!r}") from None
        agent = len(entries)
        if grid is not None:
            if (width, height) != (grid.width, grid.height):
                raise MapError(f"{path}:{number}: agent {agent}: scenario map size {width}x{height} differs "
                               f"from the map's {grid.width}x{grid.height}")
            for what, fx, fy in (("start", sx, sy), ("goal", gx, gy)):
                if not (0 <= fx < width and 0 <= fy < height):
                    raise MapError(f"{path}:{number}: agent {agent}: {what} ({fx}, {fy}) lies outside the "
                                   f"{width}x{height} map")
                if grid.blocked[height - 1 - fy, fx]:
                    raise MapError(f"{path}:{number}: agent {agent}: {what} ({fx}, {fy}) is on an obstacle")
        elif not (0 <= sx < width and 0 <= sy < height and 0 <= gx < width and 0 <= gy < height):
            raise MapError(f"{path}:{number}: agent {agent}: start or goal outside the {width}x{height} map")
        entries.append(ScenarioEntry(bucket, fields[1], (sx, height - 1 - sy), (gx, height - 1 - gy), length,
                                     number))
    return entries


def write_scen(path: str | Path, grid: GridMap, starts: list[Cell], goals: list[Cell], map_name: str = "",
               lengths: list[float] | None = None) -> None:
    """Write a scenario; ``lengths`` defaults to 4-connected shortest-path lengths."""
    path = Path(path)
    name = map_name or f"{grid.name or 'map'}.map"
    out = ["version 1"]
    for k, (s, g) in enumerate(zip(starts, goals)):
        if lengths is not None:
            length = float(lengths[k])
        else:
            length = float(grid.distances_from(s)[g[1], g[0]])
        fy = lambda y: grid.height - 1 - y  # noqa: E731 - file rows count from the top
        out.append("\t".join(str(v) for v in (0, name, grid.width, grid.height, s[0], fy(s[1]), g[0], fy(g[1])))
                   + f"\t{length:.8f}")
    path.write_text("\n".join(out) + "\n")


def file_cell(grid: GridMap, cell: Cell) -> Cell:
    """Our cell in MovingAI file coordinates (row counted from the top)."""
    return (cell[0], grid.height - 1 - cell[1])
