"""Reply parsing: one action per agent from whatever the LLM wrote; anything unusable becomes "stay".

Accepted, per agent i (numbered from 1 as in the prompts), case-insensitive:

- ``Agent i: up`` (also "move up", "go north"; north/south/west/east, wait/hold/none -> the same actions);
- ``Agent i: move to (x, y)`` or ``Agent i ... Next Position: (x, y)``: a target cell, turned into the
  action from the agent's current cell (the same cell -> stay);
- JSON anywhere in the reply: ``{"Agent 1": "up", ...}``, ``{"1": "up"}``, ``{"actions": {...}}`` or a list
  ``[{"agent": 1, "action": "up"} | {"agent": 1, "next": [x, y]}, ...]``.

An answer that lists several moves ("up, down, left, right or stay", "left or right") chooses none. A
missing, unknown or illegal move (off the map, into an obstacle, not a neighbouring cell) becomes stay and
is counted as invalid for that agent, with the reason. Repeated lines for an agent (the first one counts)
and agents that do not exist are ignored and counted. Nothing from a reply is ever evaluated; replies over
``MAX_REPLY_CHARS`` are cut before parsing (counted).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from typing import Optional, Sequence

from ..core.grid import ACTION_DELTAS, ACTION_INDEX, Cell, GridMap

MAX_REPLY_CHARS = 20_000
SYNONYMS = {
    "up": "up", "north": "up", "u": "up",
    "down": "down", "south": "down", "d": "down",
    "left": "left", "west": "left", "l": "left",
    "right": "right", "east": "right", "r": "right",
    "stay": "stay", "wait": "stay", "hold": "stay", "none": "stay", "stop": "stay", "remain": "stay",
}
_WORD = "|".join(sorted(SYNONYMS, key=len, reverse=True))
_AGENT_LINE = re.compile(r"\bagent\s*#?\s*(\d{1,6})\b(.*)", re.IGNORECASE)
_COORD = re.compile(r"\(\s*(-?\d{1,6})\s*,\s*(-?\d{1,6})\s*\)")
_MOVE = re.compile(rf"(?<![a-z])({_WORD})(?![a-z])", re.IGNORECASE)
# A move word followed, after list separators only, by another one: "up, down, left, right or stay" (the
# answer format echoed back) or "left or right" names no single move.
_MENU = re.compile(rf"\s*(?:[,/|]|\bor\b|\band\b)\s*(?:or\s+)?({_WORD})(?![a-z])", re.IGNORECASE)


@dataclass
class ParseResult:
    actions: list[int]                       # one per agent; 0 (stay) where invalid
    valid: list[bool]                        # the agent's answer was usable
    reasons: list[Optional[str]]             # why an answer was invalid (None where valid)
    duplicates: int = 0                      # repeated answers for an agent (ignored)
    extra: int = 0                           # answers for agents that do not exist (ignored)
    truncated: bool = False                  # the reply was longer than MAX_REPLY_CHARS
    source: str = "none"                     # "lines", "json" or "none"
    # Per agent, the [start, end) character span of the line its answer came from (line format only), so
    # Theta can pool the hidden states of exactly that agent's reply tokens.
    spans: list[Optional[tuple[int, int]]] = field(default_factory=list)

    @property
    def invalid(self) -> int:
        return sum(not v for v in self.valid)

    def as_dict(self) -> dict:
        return {"actions": self.actions, "valid": self.valid, "reasons": self.reasons, "invalid": self.invalid,
                "duplicates": self.duplicates, "extra": self.extra, "truncated": self.truncated,
                "source": self.source}


def _target_action(grid: GridMap, here: Cell, target: Cell) -> tuple[Optional[int], Optional[str]]:
    if not grid.in_bounds(target):
        return None, f"target {target} is off the map"
    if not grid.is_free(target):
        return None, f"target {target} is an obstacle"
    delta = (target[0] - here[0], target[1] - here[1])
    if delta not in ACTION_DELTAS:
        return None, f"target {target} is not a neighbour of {here}"
    return ACTION_DELTAS.index(delta), None


def _move_action(grid: GridMap, here: Cell, word: str) -> tuple[Optional[int], Optional[str]]:
    a = ACTION_INDEX[SYNONYMS[word.lower()]]
    dx, dy = ACTION_DELTAS[a]
    cand = (here[0] + dx, here[1] + dy)
    if a and not grid.in_bounds(cand):
        return None, f"{word} leaves the map"
    if a and not grid.is_free(cand):
        return None, f"{word} runs into an obstacle"
    return a, None


def _answer(grid: GridMap, here: Cell, value) -> tuple[Optional[int], Optional[str]]:
    """An action from one agent's answer: a move word, a text holding a move or a cell, or a [x, y] pair."""
    if isinstance(value, (list, tuple)) and len(value) == 2 and all(isinstance(v, int) for v in value):
        return _target_action(grid, here, (int(value[0]), int(value[1])))
    if isinstance(value, dict):
        for key in ("action", "move", "direction"):
            if key in value:
                return _answer(grid, here, value[key])
        for key in ("next", "next_position", "target", "position"):
            if key in value:
                return _answer(grid, here, value[key])
        return None, "no action in the object"
    if not isinstance(value, str):
        return None, f"unusable answer of type {type(value).__name__}"
    text = value
    coord = re.search(r"next\s*position\s*:?\s*" + _COORD.pattern, text, re.IGNORECASE) or \
        re.search(r"(?:move|go|goes|moves)\s*to\s*" + _COORD.pattern, text, re.IGNORECASE)
    if coord:
        return _target_action(grid, here, (int(coord.group(1)), int(coord.group(2))))
    move = _MOVE.search(text)
    if move:
        other = _MENU.match(text, move.end())
        if other and SYNONYMS[other.group(1).lower()] != SYNONYMS[move.group(1).lower()]:
            return None, "several moves listed, none chosen"
        return _move_action(grid, here, move.group(1))
    cells = _COORD.findall(text)
    if len(cells) == 1:  # "Agent 2: (3, 4)" — a bare target cell
        return _target_action(grid, here, (int(cells[0][0]), int(cells[0][1])))
    return None, "no move in the answer" if text.strip() else "empty answer"


def _json_answers(text: str) -> Optional[list[tuple[int, object]]]:
    """(agent number, answer) pairs from the first JSON object or list in the text, if any."""
    decoder = json.JSONDecoder()
    for start in (m.start() for m in re.finditer(r"[\[{]", text)):
        try:
            obj, _ = decoder.raw_decode(text, start)
        except ValueError:
            continue
        if isinstance(obj, dict) and "actions" in obj:
            obj = obj["actions"]
        pairs: list[tuple[int, object]] = []
        if isinstance(obj, dict):
            for k, v in obj.items():
                m = re.fullmatch(r"\s*(?:agent\s*_?)?(\d{1,6})\s*", str(k), re.IGNORECASE)
                if m:
                    pairs.append((int(m.group(1)), v))
        elif isinstance(obj, list):
            for i, item in enumerate(obj, start=1):
                if isinstance(item, dict) and "agent" in item:
                    try:
                        pairs.append((int(str(item["agent"]).lower().replace("agent", "").strip()), item))
                    except ValueError:
                        continue
                elif isinstance(item, str):
                    pairs.append((i, item))
        if pairs:
            return pairs
    return None


def _line_answers(text: str) -> list[tuple[int, str, tuple[int, int]]]:
    pairs = []
    offset = 0
    for line in text.splitlines(keepends=True):
        m = _AGENT_LINE.search(line)
        if m:
            pairs.append((int(m.group(1)), m.group(2).strip().lstrip(":-=>\t "),
                          (offset + m.start(), offset + len(line.rstrip("\r\n")))))
        offset += len(line)
    return pairs


def parse_reply(text: str, grid: GridMap, positions: Sequence[Cell]) -> ParseResult:
    """One action per agent (see the module docstring). Never raises on any text."""
    n = len(positions)
    positions = [tuple(map(int, p)) for p in positions]
    res = ParseResult(actions=[0] * n, valid=[False] * n, reasons=["no answer"] * n, spans=[None] * n)
    if not isinstance(text, str):
        text = ""
    if len(text) > MAX_REPLY_CHARS:
        text, res.truncated = text[:MAX_REPLY_CHARS], True
    pairs: list[tuple] = _line_answers(text)
    res.source = "lines" if pairs else "none"
    found = _json_answers(text) if ("{" in text or "[" in text) else None
    if found and len(found) >= len(pairs):  # JSON's "Agent 1": keys also look like lines
        pairs, res.source = [(k, v, None) for k, v in found], "json"
    seen: set[int] = set()
    for number, answer, span in pairs:
        i = number - 1
        if not 0 <= i < n:
            res.extra += 1
            continue
        if i in seen:
            res.duplicates += 1
            continue
        seen.add(i)
        res.spans[i] = span
        try:
            action, why = _answer(grid, positions[i], answer)
        except (ValueError, KeyError, TypeError, RecursionError) as exc:  # a hostile object: stay, say why
            action, why = None, f"unusable answer ({type(exc).__name__})"
        if action is None:
            res.reasons[i] = why
        else:
            res.actions[i], res.valid[i], res.reasons[i] = action, True, None
    return res
