"""Grid maps in the ROS map-frame convention.

Cells are ``(x, y)``: x is the column to the east, y the row to the north, ``(0, 0)`` the lower-left cell
(REP-103, like nav_msgs/OccupancyGrid). Text rows, in ASCII maps and MovingAI files alike, are written
top row first, so row ``r`` of the text holds ``y = height - 1 - r``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from .errors import MapError

Cell = tuple[int, int]

FREE_SYMBOLS = frozenset(".G")
BLOCKED_SYMBOLS = frozenset("@OTWS")

# Actions, in this order everywhere: stay, up (+y), down (-y), left (-x), right (+x).
ACTIONS = ("stay", "up", "down", "left", "right")
ACTION_DELTAS: tuple[Cell, ...] = ((0, 0), (0, 1), (0, -1), (-1, 0), (1, 0))
ACTION_INDEX = {name: i for i, name in enumerate(ACTIONS)}


def action_between(a: Cell, b: Cell) -> int:
    """Index of the action that moves from cell ``a`` to the 4-neighbour (or same) cell ``b``."""
    delta = (b[0] - a[0], b[1] - a[1])
    try:
        return ACTION_DELTAS.index(delta)
    except ValueError:
        raise MapError(f"cells {a} and {b} are not neighbours") from None


@dataclass(frozen=True)
class GridMap:
    """A 4-connected grid. ``blocked[y, x]`` is True for an obstacle; y grows to the north."""

    blocked: np.ndarray
    cell_size: float = 1.0
    origin: tuple[float, float] = (0.0, 0.0)
    name: str = ""

    def __post_init__(self) -> None:
        blocked = np.asarray(self.blocked, dtype=bool)
        if blocked.ndim != 2 or blocked.shape[0] < 1 or blocked.shape[1] < 1:
            raise MapError(f"map {self.name or '<unnamed>'}: blocked must be a non-empty 2-D array")
        if not self.cell_size > 0:
            raise MapError(f"map {self.name or '<unnamed>'}: cell_size must be > 0, got {self.cell_size}")
        blocked.setflags(write=False)
        object.__setattr__(self, "blocked", blocked)

    # -- construction -------------------------------------------------------------------------------
    @classmethod
    def from_rows(cls, rows: Sequence[str], *, name: str = "", cell_size: float = 1.0,
                  origin: tuple[float, float] = (0.0, 0.0), source: str = "", first_line: int = 1) -> "GridMap":
        """Build from text rows, top row first. ``source``/``first_line`` only feed error messages."""
        where = source or name or "<ascii map>"
        rows = [r.rstrip("\r\n") for r in rows]
        if not rows:
            raise MapError(f"{where}: the map has no rows")
        width = len(rows[0])
        if width == 0:
            raise MapError(f"{where}:{first_line}: the first map row is empty")
        height = len(rows)
        blocked = np.zeros((height, width), dtype=bool)
        for r, row in enumerate(rows):
            line = first_line + r
            if len(row) != width:
                raise MapError(f"{where}:{line}: row has {len(row)} cells, expected {width}")
            for c, ch in enumerate(row):
                if ch in BLOCKED_SYMBOLS:
                    blocked[height - 1 - r, c] = True
                elif ch not in FREE_SYMBOLS:
                    raise MapError(f"{where}:{line}: unknown map symbol {ch!r} at column {c}")
        return cls(blocked, cell_size=cell_size, origin=origin, name=name)

    @classmethod
    def from_ascii(cls, text: str, **kwargs) -> "GridMap":
        """Build from a multi-line string of '.' (free) and '@' (obstacle), top row first."""
        rows = [line.strip() for line in text.strip().splitlines() if line.strip()]
        return cls.from_rows(rows, **kwargs)

    @classmethod
    def empty(cls, width: int, height: int | None = None, **kwargs) -> "GridMap":
        return cls(np.zeros((height or width, width), dtype=bool), **kwargs)

    def to_rows(self) -> list[str]:
        """Text rows, top row first, '@' for obstacles and '.' for free cells."""
        return ["".join("@" if b else "." for b in self.blocked[y]) for y in range(self.height - 1, -1, -1)]

    def to_ascii(self) -> str:
        return "\n".join(self.to_rows())

    # -- queries ------------------------------------------------------------------------------------
    @property
    def width(self) -> int:
        return int(self.blocked.shape[1])

    @property
    def height(self) -> int:
        return int(self.blocked.shape[0])

    def in_bounds(self, cell: Cell) -> bool:
        x, y = cell
        return 0 <= x < self.width and 0 <= y < self.height

    def is_free(self, cell: Cell) -> bool:
        return self.in_bounds(cell) and not self.blocked[cell[1], cell[0]]

    def free_cells(self) -> list[Cell]:
        """Free cells in row-major order from the lower-left cell."""
        ys, xs = np.nonzero(~self.blocked)
        return [(int(x), int(y)) for y, x in zip(ys, xs)]

    def obstacles(self) -> list[Cell]:
        ys, xs = np.nonzero(self.blocked)
        return [(int(x), int(y)) for y, x in zip(ys, xs)]

    @functools.cached_property
    def neighbour_table(self) -> dict[Cell, tuple[Cell, ...]]:
        """Every free cell's free 4-neighbours in action order, computed once (searches that run many times a step
        read it instead of calling ``is_free``: the map never changes)."""
        return {c: tuple(self.neighbours(c)) for c in self.free_cells()}

    def neighbours(self, cell: Cell) -> list[Cell]:
        """Free 4-neighbours in action order (up, down, left, right)."""
        x, y = cell
        return [(x + dx, y + dy) for dx, dy in ACTION_DELTAS[1:] if self.is_free((x + dx, y + dy))]

    def index(self, cell: Cell) -> int:
        """Integer id ``y * width + x`` of a cell (used by the solvers)."""
        return cell[1] * self.width + cell[0]

    def cell(self, index: int) -> Cell:
        return (index % self.width, index // self.width)

    def adjacency(self) -> tuple[tuple[int, ...], ...]:
        """Free 4-neighbours of every cell id (``y * width + x``) in action order; () for obstacles.

        Computed once per map and cached: every search (BFS, A*, CBS) runs on these integer lists.
        """
        cached = self.__dict__.get("_adjacency")
        if cached is None:
            W, H = self.width, self.height
            free = (~self.blocked).ravel().tolist()
            rows = []
            for idx in range(W * H):
                if not free[idx]:
                    rows.append(())
                    continue
                x, y = idx % W, idx // W
                nbrs = []
                if y + 1 < H and free[idx + W]:
                    nbrs.append(idx + W)
                if y > 0 and free[idx - W]:
                    nbrs.append(idx - W)
                if x > 0 and free[idx - 1]:
                    nbrs.append(idx - 1)
                if x + 1 < W and free[idx + 1]:
                    nbrs.append(idx + 1)
                rows.append(tuple(nbrs))
            cached = tuple(rows)
            object.__setattr__(self, "_adjacency", cached)
        return cached

    def distance_list(self, source: Cell) -> list[int]:
        """Breadth-first shortest-path lengths from ``source`` per cell id; -1 where unreachable."""
        adj = self.adjacency()
        dist = [-1] * (self.width * self.height)
        if not self.is_free(source):
            return dist
        s = self.index(source)
        dist[s] = 0
        frontier = [s]
        d = 0
        while frontier:
            d += 1
            nxt = []
            for u in frontier:
                for w in adj[u]:
                    if dist[w] < 0:
                        dist[w] = d
                        nxt.append(w)
            frontier = nxt
        return dist

    def distance_lists(self, sources: Sequence[Cell], unreachable: int = -1) -> list[list[int]]:
        """``distance_list`` of each source (``unreachable`` in place of -1), by the compiled breadth-first
        search when it is built: on a 321 x 123 warehouse, 300 goals took 6 s in Python, longer than LaCAM*'s
        first plan (bench/results/lns-profile.md)."""
        from .native import NATIVE as native

        if native is None or not len(sources):
            return [[d if d >= 0 else unreachable for d in self.distance_list(s)] for s in sources]
        offsets, flat = self.csr()
        ids = np.asarray([self.index(s) if self.is_free(s) else -1 for s in sources], dtype=np.int32)
        return native.distance_tables(offsets, flat, ids, unreachable).tolist()

    def csr(self) -> tuple[np.ndarray, np.ndarray]:
        """``adjacency()`` as compressed rows (offsets per cell id, then the neighbours), int32; cached."""
        cached = self.__dict__.get("_csr")
        if cached is None:
            adj = self.adjacency()
            offsets = np.zeros(len(adj) + 1, dtype=np.int32)
            offsets[1:] = np.cumsum([len(a) for a in adj])
            flat = np.fromiter((u for a in adj for u in a), dtype=np.int32, count=int(offsets[-1]))
            cached = (offsets, flat)
            object.__setattr__(self, "_csr", cached)
        return cached

    def distances_from(self, source: Cell) -> np.ndarray:
        """Breadth-first shortest-path lengths from ``source``; -1 where unreachable. Indexed ``[y, x]``."""
        return np.asarray(self.distance_list(source), dtype=np.int32).reshape(self.height, self.width)

    def components(self) -> np.ndarray:
        """Connected-component label of every free cell (0, 1, ...), -1 on obstacles. Indexed ``[y, x]``."""
        adj = self.adjacency()
        free = (~self.blocked).ravel().tolist()
        label = [-1] * len(free)
        current = 0
        for s in range(len(free)):
            if not free[s] or label[s] >= 0:
                continue
            label[s] = current
            stack = [s]
            while stack:
                u = stack.pop()
                for w in adj[u]:
                    if label[w] < 0:
                        label[w] = current
                        stack.append(w)
            current += 1
        return np.asarray(label, dtype=np.int32).reshape(self.height, self.width)

    # -- metres -------------------------------------------------------------------------------------
    def cell_centre(self, cell: Cell) -> tuple[float, float]:
        """Centre of a cell in metres: ``origin + (x + 0.5, y + 0.5) * cell_size``."""
        return (self.origin[0] + (cell[0] + 0.5) * self.cell_size,
                self.origin[1] + (cell[1] + 0.5) * self.cell_size)

    def cell_at(self, point: Iterable[float]) -> Cell:
        """The cell containing a point in metres (it may lie off the map: check ``in_bounds``)."""
        px, py = point
        # A point on a cell boundary belongs to the cell above/right of it; the epsilon keeps binary
        # floating error (0.7 / 0.1 = 6.999...) from moving it into the cell below.
        eps = 1e-9
        return (int(np.floor((px - self.origin[0]) / self.cell_size + eps)),
                int(np.floor((py - self.origin[1]) / self.cell_size + eps)))
