"""``llm-nar policy-server``: a lifelong planner behind a pipe, for an outside judge (bench/pogema/judge.py).

    llm-nar policy-server --planner pibt --seed 0
    llm-nar policy-server --planner lacam --commit 5 --time-limit 0.2

JSON lines on stdin, one reply line on stdout per request (flushed). Cells are ``[x, y]``, x the column to
the east, y the row to the north (the project's convention; ``rows`` are text rows, top row first):

    {"op": "reset", "rows": [".@..", ...], "agents": [[x, y], ...]}      -> {"ok": true}
    {"op": "act", "step": t, "agents": [[x, y], ...], "goals": [[x, y] or null, ...]}
                                                                          -> {"actions": [0..4, ...], "plan_time_s": f}
    {"op": "stats"}                                                       -> the planner's stats
    {"op": "close"}                                                       -> {"ok": true}, then exit 0

Actions are indices of ``core.grid.ACTIONS`` (stay, up +y, down -y, left -x, right +x). A malformed request
gets ``{"error": "..."}`` naming the field, and the server goes on serving; EOF on stdin ends it (exit 0).
stdout carries replies only: whatever else is printed (banners, logs, a library's chatter) goes to stderr.
"""

from __future__ import annotations

import json
import os
import sys
import traceback
from typing import Any, Optional, TextIO

from ..core.errors import LlmNarError, MapError
from ..core.grid import Cell, GridMap
from ..nar.acting import ACTING_MODES
from ..planners.lifelong import LIFELONG_PLANNERS, make_lifelong_planner, timed_act
from .argtypes import nonnegative_int, positive_float, positive_int
from .options import add_llm_arguments, lifelong_planner_options

class RequestError(LlmNarError):
    """A request the server cannot serve; its message names the field."""


def add_policy_server(sub) -> None:
    p = sub.add_parser("policy-server", help="serve a lifelong planner over JSON lines (stdin/stdout)",
                       description="Serve a lifelong planner to another process: JSON requests on stdin "
                                   "(reset, act, stats, close), one JSON reply line each on stdout.")
    p.add_argument("--planner", choices=LIFELONG_PLANNERS, required=True,
                   help="pibt, nar, llm_nar (step by step), pibt_lns (a windowed PIBT plan repaired by LNS every "
                   "step) or lacam, lacam_nar, cbs (windowed)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="the planner's seed (default 0)")
    p.add_argument("--checkpoint", help="GNN-NAR checkpoint (nar, llm_nar, lacam_nar; default: the shipped one)")
    p.add_argument("--acting", choices=ACTING_MODES, default="shielded",
                   help="acting mode of nar and llm_nar (default shielded)")
    p.add_argument("--fusion-checkpoint", help="fusion weights of llm_nar (default: the shipped ones)")
    p.add_argument("--commit", type=positive_int, metavar="H",
                   help="windowed planners: steps of each plan executed before replanning (default 5)")
    p.add_argument("--time-limit", type=positive_float, metavar="S",
                   help="windowed planners: time limit of each window's search (default 1 s); pibt_lns: its search "
                   "budget per step (default 0.2 s, and at most 100 LNS rounds)")
    add_llm_arguments(p)
    p.set_defaults(func=_cmd_policy_server)


def parse_cell(value: Any, field: str, grid: GridMap) -> Cell:
    """``[x, y]`` of whole numbers, a free cell of ``grid``."""
    if (not isinstance(value, (list, tuple)) or len(value) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
        raise RequestError(f"{field}: expected [x, y] of two whole numbers, got {json.dumps(value)}")
    cell = (value[0], value[1])
    if not grid.in_bounds(cell):
        raise RequestError(f"{field}: {list(cell)} is off the {grid.width} x {grid.height} map")
    if not grid.is_free(cell):
        raise RequestError(f"{field}: {list(cell)} is an obstacle")
    return cell


def parse_cells(value: Any, field: str, grid: GridMap, count: Optional[int] = None, *,
                nullable: bool = False, distinct: bool = False) -> list[Optional[Cell]]:
    """A list of cells (``null`` allowed where ``nullable``), ``count`` of them where given."""
    if not isinstance(value, list):
        raise RequestError(f"{field}: expected a list of [x, y], got {type(value).__name__}")
    if count is not None and len(value) != count:
        raise RequestError(f"{field}: expected {count} entries (the agents of the reset), got {len(value)}")
    cells: list[Optional[Cell]] = []
    seen: dict[Cell, int] = {}
    for i, v in enumerate(value):
        cell = None if (v is None and nullable) else parse_cell(v, f"{field}[{i}]", grid)
        if distinct and cell in seen:
            raise RequestError(f"{field}[{i}]: {list(cell)} is also {field}[{seen[cell]}]'s cell")
        if cell is not None:
            seen.setdefault(cell, i)
        cells.append(cell)
    return cells


def _field(request: dict, name: str) -> Any:
    if name not in request:
        raise RequestError(f"{name}: missing from the {request.get('op')!r} request")
    return request[name]


class PolicySession:
    """One planner and the map and fleet of its last reset; ``handle`` turns a request into a reply."""

    def __init__(self, planner):
        self.planner = planner
        self.grid: Optional[GridMap] = None
        self.agents = 0

    def handle(self, request: Any) -> dict:
        if not isinstance(request, dict):
            raise RequestError(f"request: expected a JSON object, got {type(request).__name__}")
        op = request.get("op")
        if op == "reset":
            return self._reset(request)
        if op == "act":
            return self._act(request)
        if op == "stats":
            self._need_reset("stats")
            return dict(self.planner.stats())
        if op == "close":
            return {"ok": True}
        raise RequestError(f"op: unknown {json.dumps(op)} (known: reset, act, stats, close)")

    def _need_reset(self, op: str) -> GridMap:
        if self.grid is None:
            raise RequestError(f"op: {op!r} before any 'reset'")
        return self.grid

    def _reset(self, request: dict) -> dict:
        rows = _field(request, "rows")
        if not isinstance(rows, list) or not all(isinstance(r, str) for r in rows):
            raise RequestError("rows: expected a list of strings (text rows, top first, '.' free, '@' blocked)")
        try:
            grid = GridMap.from_rows(rows, source="rows", first_line=0)
        except MapError as exc:
            raise RequestError(str(exc)) from None
        agents = parse_cells(_field(request, "agents"), "agents", grid, distinct=True)
        if not agents:
            raise RequestError("agents: expected at least one agent")
        self.planner.reset(grid, agents)
        self.grid, self.agents = grid, len(agents)
        return {"ok": True}

    def _act(self, request: dict) -> dict:
        grid = self._need_reset("act")
        step = _field(request, "step")
        if not isinstance(step, int) or isinstance(step, bool) or step < 0:
            raise RequestError(f"step: expected a whole number >= 0, got {json.dumps(step)}")
        agents = parse_cells(_field(request, "agents"), "agents", grid, self.agents, distinct=True)
        goals = parse_cells(_field(request, "goals"), "goals", grid, self.agents, nullable=True)
        actions, seconds = timed_act(self.planner, agents, goals, step)
        return {"actions": [int(a) for a in actions], "plan_time_s": seconds}


def _plain(value: Any) -> Any:
    """json.dumps' fallback for numpy scalars and arrays in a planner's stats."""
    return value.tolist() if hasattr(value, "tolist") else str(value)


def serve(session: PolicySession, requests: TextIO, replies: TextIO) -> None:
    """Answer each request line until ``close`` or EOF. Nothing a request holds ends the loop: a bad one gets
    an error reply, and an unexpected failure is answered too (its traceback on stderr)."""
    for line in requests:
        if not line.strip():
            continue
        request = None
        try:
            request = json.loads(line)
            reply = session.handle(request)
        except json.JSONDecodeError as exc:
            reply = {"error": f"request: not JSON ({exc})"}
        except LlmNarError as exc:
            reply = {"error": str(exc)}
        except Exception as exc:  # a planner's bug: say so, keep the judge's pipe alive
            traceback.print_exc(file=sys.stderr)
            reply = {"error": f"internal: {type(exc).__name__}: {exc}"}
        try:
            replies.write(json.dumps(reply, default=_plain) + "\n")
            replies.flush()
        except BrokenPipeError:   # the client is gone: nobody to answer
            return
        if isinstance(request, dict) and request.get("op") == "close" and "error" not in reply:
            return


def _cmd_policy_server(args) -> int:
    # The replies get a private copy of stdout; file descriptor 1 then points at stderr, so that a print or a
    # native library's banner anywhere in the process cannot corrupt the protocol.
    replies = os.fdopen(os.dup(sys.stdout.fileno()), "w", encoding="utf-8")
    saved_fd, saved_stdout = os.dup(1), sys.stdout
    sys.stdout.flush()
    os.dup2(sys.stderr.fileno(), 1)
    sys.stdout = sys.stderr
    try:
        print(f"policy-server: planner {args.planner}, seed {args.seed}", file=sys.stderr, flush=True)
        planner = make_lifelong_planner(args.planner, seed=args.seed, **lifelong_planner_options(args))
        try:
            serve(PolicySession(planner), sys.stdin, replies)
        finally:
            if hasattr(planner, "close"):
                planner.close()
    finally:
        replies.close()
        sys.stdout = saved_stdout
        os.dup2(saved_fd, 1)
        os.close(saved_fd)
    return 0
