"""JSON payloads: every schema's example validates; bad payloads name the field."""

import json
import re

import pytest

from llm_nar_ros.core.messages import SCHEMAS, MessageError, parse, schema_directory, validate


def test_examples_validate():
    for kind, name in SCHEMAS.items():
        schema = json.loads((schema_directory() / name).read_text())
        assert schema["examples"]
        for example in schema["examples"]:
            validate(kind, example)


@pytest.mark.parametrize("text,field", [
    ('{"episode": "e", "step": 1, "actions": [7], "planner": "x"}', "actions/0"),
    ('{"episode": "e", "step": -1, "actions": [0], "planner": "x"}', "step"),
    ('{"episode": "e", "actions": [0], "planner": "x"}', "(top level)"),
])
def test_bad_joint_actions_name_the_field(text, field):
    with pytest.raises(MessageError, match=re.escape(f"field '{field}'")):
        parse("joint_action", text)


def test_not_json_or_not_an_object():
    with pytest.raises(MessageError, match="not JSON"):
        parse("state", "{oops")
    with pytest.raises(MessageError, match="expected a JSON object"):
        parse("state", "[1, 2]")
