"""JSON payloads carried in std_msgs/String: parse and validate against msg_schemas/ (no ROS here).

A bad payload raises ``MessageError`` whose message names the field at fault; nodes log it (throttled)
and drop the message.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import jsonschema

from .errors import LlmNarError

SCHEMAS = {"state": "mapf_state.schema.json", "joint_action": "mapf_joint_action.schema.json",
           "events": "mapf_events.schema.json", "solve_result": "solve_result.schema.json",
           "nar_proposal": "mapf_nar_proposal.schema.json", "llm_actions": "mapf_llm_actions.schema.json",
           "heartbeat": "mapf_heartbeat.schema.json", "plan": "mapf_plan.schema.json",
           "task": "mapf_task.schema.json", "goals": "mapf_goals.schema.json",
           "fleet_command": "mapf_fleet_command.schema.json", "progress": "mapf_progress.schema.json"}

# Size bounds, checked before any parsing: (fixed bytes, bytes per robot). A state holds a name and two cells
# per robot, a joint action one digit, an event names robots in its detail; far above any honest message of
# the fleet, far below what would stall a control loop (a 4 MB joint action took a minute to validate).
_SIZE_BOUNDS = {"state": (4096, 256), "joint_action": (1024, 64), "events": (65536, 512),
                "nar_proposal": (4096, 512), "llm_actions": (262144, 8192), "heartbeat": (4096, 0),
                "solve_result": (1 << 30, 0),
                # a plan holds up to a horizon of cells per robot (about 8 bytes each): 2000 cells a robot
                "plan": (4096, 16384),
                # a task of up to 64 errands; goals: a name, a cell and a task id per robot; a fleet command
                "task": (16384, 0), "goals": (4096, 256), "fleet_command": (1024, 0),
                # progress: a name, two cells, a stamp and a few waited-for names per robot
                "progress": (4096, 512)}


def state_digest(positions) -> str:
    """A short digest of a state's cells, carried by the joint action computed for it ("state"): grid_state
    and the dispatcher drop an action computed for other cells (a forged state must not steer the fleet)."""
    import hashlib

    text = json.dumps([[int(v) for v in c] for c in positions], separators=(",", ":"))
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def max_bytes(kind: str, robots: int) -> int:
    """The largest payload of ``kind`` accepted for a fleet of ``robots`` robots, in bytes of JSON text."""
    fixed, per_robot = _SIZE_BOUNDS[kind]
    return fixed + per_robot * max(robots, 1)


class MessageError(LlmNarError, ValueError):
    """A message that is not JSON or violates its schema."""


def schema_directory() -> Path:
    """msg_schemas/ beside the source tree, or share/llm_nar_ros/msg_schemas of the install space."""
    here = Path(__file__).resolve()
    candidates = [here.parents[2] / "msg_schemas"]
    # <prefix>/lib/python3.X/site-packages/llm_nar_ros/core/messages.py -> <prefix>/share/llm_nar_ros
    if len(here.parents) > 5:
        candidates.append(here.parents[5] / "share" / "llm_nar_ros" / "msg_schemas")
    for c in candidates:
        if (c / SCHEMAS["state"]).is_file():
            return c
    raise FileNotFoundError(f"msg_schemas/ not found (looked in {', '.join(map(str, candidates))})")


@functools.lru_cache(maxsize=None)
def validator(kind: str) -> jsonschema.protocols.Validator:
    schema = json.loads((schema_directory() / SCHEMAS[kind]).read_text())
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(_inline_refs(schema))


def _inline_refs(schema: dict) -> dict:
    """The schema with its local ``{"$ref": "#/$defs/name"}`` replaced by the definitions themselves: the same
    rules, but jsonschema no longer resolves a reference per array item (a 128-robot state: 17 -> 10 ms)."""
    defs = schema.get("$defs", {})

    def inline(node, depth: int = 0):
        if depth > 32:
            raise ValueError("schema definitions refer to themselves")
        if isinstance(node, dict):
            ref = node.get("$ref")
            if len(node) == 1 and isinstance(ref, str) and ref.startswith("#/$defs/") and ref[8:] in defs:
                return inline(defs[ref[8:]], depth + 1)
            return {k: inline(v, depth) for k, v in node.items()}
        if isinstance(node, list):
            return [inline(v, depth) for v in node]
        return node

    return inline(schema)


def validate(kind: str, payload: dict) -> dict:
    """Raise ``MessageError`` naming the first field that violates the schema of ``kind``."""
    error = jsonschema.exceptions.best_match(validator(kind).iter_errors(payload))
    if error is not None:
        where = "/".join(str(p) for p in error.absolute_path) or "(top level)"
        raise MessageError(f"{kind} message: field '{where}': {error.message}")
    return payload


def parse(kind: str, text: str, limit: int | None = None) -> dict:
    """JSON text -> validated dict (``MessageError`` on anything else, also on text over ``limit`` bytes)."""
    if limit is not None and len(text) > limit:
        raise MessageError(f"{kind} message: {len(text)} bytes, over the limit of {limit} bytes (not parsed)")
    try:
        payload = json.loads(text)
    except (json.JSONDecodeError, TypeError) as exc:
        raise MessageError(f"{kind} message: not JSON ({exc})") from None
    except RecursionError:
        # The parser recurses once per level of nesting: a kilobyte of brackets, inside every size bound, goes
        # deeper than Python's stack and raises this instead of a JSONDecodeError (it crashed the dispatcher).
        raise MessageError(f"{kind} message: not JSON (nested deeper than the parser's recursion limit)") from None
    if not isinstance(payload, dict):
        raise MessageError(f"{kind} message: expected a JSON object, got {type(payload).__name__}")
    try:
        return validate(kind, payload)
    except RecursionError:
        # Parsed just inside the limit, its value can still be too deep for the error's repr or the schema walk.
        raise MessageError(f"{kind} message: nested too deeply to check against its schema") from None
