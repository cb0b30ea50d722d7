"""``eval.jsonl.read_json_lines``: the one reader of results files skips and counts what is not an object."""

import gzip
import json

from llm_nar_ros.eval.jsonl import read_json_lines


def test_objects_in_order_bad_lines_counted_file_unchanged(tmp_path):
    path = tmp_path / "rows.jsonl"
    text = '{"a": 1}\n\n[1, 2]\n{"a": 2}\nnot json\n{"a": 3, "torn'
    path.write_text(text)
    assert read_json_lines(path) == ([{"a": 1}, {"a": 2}], 3)  # a list, a non-JSON line, a torn last line
    assert path.read_text() == text  # read only, even with a torn last line
    (tmp_path / "empty.jsonl").write_text("")
    assert read_json_lines(tmp_path / "empty.jsonl") == ([], 0)


def test_gzip_by_name(tmp_path):
    path = tmp_path / "rows.jsonl.gz"
    with gzip.open(path, "wt") as f:
        f.write("".join(json.dumps({"seed": s}) + "\n" for s in range(3)))
    assert read_json_lines(str(path)) == ([{"seed": 0}, {"seed": 1}, {"seed": 2}], 0)
