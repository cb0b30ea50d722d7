"""Bounded input (core/messages.parse): the size bound of a JSON message is checked before any parsing
(``max_bytes``), and a message nested deeper than the parser can go is a ``MessageError`` like any other.

The fault suite's big message is a valid 4 MB joint action: it would be dropped even if it were parsed first
(the schema or the robot count refuses it, only later). These tests tell the two orders apart: the oversized
texts here are not JSON at all, or would pass the schema, so the error names the size only if the size came
first; and a spy on the JSON parser and the schema validator shows that neither ran.

Nesting: Python's JSON parser recurses per level, and a kilobyte of brackets (inside every bound) raised
RecursionError out of parse(): a 1.1 kB message on mapf/joint_action killed the dispatcher.
"""

from __future__ import annotations

import json

import pytest

from llm_nar_ros.core import messages
from llm_nar_ros.core.messages import MessageError, max_bytes, parse


class ParserSpy:
    """Stands in for the ``json`` module and the schema validator inside core/messages, counting their calls."""

    def __init__(self, monkeypatch):
        self.loads_calls = 0
        self.validate_calls = 0
        real_validate = messages.validate

        def loads(text, *args, **kwargs):
            self.loads_calls += 1
            return json.loads(text, *args, **kwargs)

        def validate(kind, payload):
            self.validate_calls += 1
            return real_validate(kind, payload)

        spy_json = type("SpyJson", (), {"loads": staticmethod(loads), "JSONDecodeError": json.JSONDecodeError,
                                        "dumps": staticmethod(json.dumps)})
        monkeypatch.setattr(messages, "json", spy_json)
        monkeypatch.setattr(messages, "validate", validate)


@pytest.fixture
def spy(monkeypatch):
    return ParserSpy(monkeypatch)


def test_an_oversized_text_that_is_not_json_is_refused_for_its_size_unparsed(spy):
    limit = max_bytes("joint_action", 4)
    text = "{" * (limit + 1)          # not JSON: parsed first, this would be "not JSON"
    with pytest.raises(MessageError) as err:
        parse("joint_action", text, limit)
    assert str(err.value) == (f"joint_action message: {limit + 1} bytes, over the limit of {limit} bytes "
                              "(not parsed)")
    assert (spy.loads_calls, spy.validate_calls) == (0, 0)


def test_an_oversized_valid_message_is_refused_for_its_size_unparsed(spy):
    """A joint action the schema accepts (a long planner name): only the size refuses it."""
    limit = max_bytes("joint_action", 4)
    payload = {"episode": "e", "step": 0, "actions": [0, 1, 2, 3], "planner": "x" * limit}
    text = json.dumps(payload)
    messages.validate("joint_action", json.loads(text))   # the schema has nothing against it
    spy.loads_calls = spy.validate_calls = 0
    with pytest.raises(MessageError, match=r"over the limit of \d+ bytes \(not parsed\)"):
        parse("joint_action", text, limit)
    assert (spy.loads_calls, spy.validate_calls) == (0, 0)


def test_a_text_at_the_limit_is_parsed(spy):
    """The bound is inclusive, and under it the parser and the schema run (the spy sees them)."""
    base = {"episode": "e", "step": 0, "actions": [0, 1], "planner": ""}
    limit = len(json.dumps(base)) + 10
    text = json.dumps({**base, "planner": "p" * 10})
    assert len(text) == limit
    assert parse("joint_action", text, limit)["planner"] == "p" * 10
    assert (spy.loads_calls, spy.validate_calls) == (1, 1)
    with pytest.raises(MessageError, match="over the limit"):
        parse("joint_action", text + " ", limit)



def test_a_message_nested_deeper_than_the_parser_goes_is_a_message_error():
    text = "[" * 1100
    assert len(text) <= max_bytes("joint_action", 2)
    with pytest.raises(MessageError, match=r"^joint_action message: not JSON \(nested deeper than the parser's "):
        parse("joint_action", text, max_bytes("joint_action", 2))


def _called_from_deeper(frames: int, fn):
    """``fn()`` called with ``frames`` more frames on the stack (a node's callback runs deep in rclpy's)."""
    return fn() if frames == 0 else _called_from_deeper(frames - 1, fn)


def test_a_value_nested_just_inside_the_parser_is_a_message_error_too():
    """Parsed, a field this deep can still exhaust the stack in the schema check (the error's repr of it). Where
    that happens depends on how deep the caller's stack already is (a window of a few frames), so from ever
    deeper stacks until the parser itself gives up: always a MessageError, and the window was passed through."""
    depth = 860
    text = '{"episode": "e", "step": 0, "planner": "p", "actions": ' + "[" * depth + "]" * depth + "}"
    seen = []
    for frames in range(0, 400):
        with pytest.raises(MessageError, match="^joint_action message: ") as err:
            _called_from_deeper(frames, lambda: parse("joint_action", text))
        seen.append(str(err.value).split(": ", 1)[1][:24])
        if seen[-1].startswith("not JSON"):
            break
    assert seen[0].startswith("field 'actions/0'") and seen[-1] == "not JSON (nested deeper ", seen[::10]
    assert "nested too deeply to che" in seen, sorted(set(seen))
