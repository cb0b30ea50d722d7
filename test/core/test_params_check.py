"""params_check: a ROS 2 --params-file checked as rcl reads it, every fault named as FILE:LINE: ..."""

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from llm_nar_ros.core.errors import ConfigError
from llm_nar_ros.core.params_check import check_params_file, check_text, main, rcl_type

ROOT = Path(__file__).resolve().parents[2]
PARAMS = sorted((ROOT / "params").glob("*.yaml"))


def write(tmp_path: Path, text: str, name: str = "p.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def fault(path: Path) -> str:
    with pytest.raises(ConfigError) as info:
        check_params_file(path)
    message = str(info.value)
    assert "\n" not in message, message
    return message


def at(path: Path, line: int) -> str:
    return re.escape(f"{path}:{line}: ")


@pytest.mark.parametrize("path", PARAMS, ids=lambda p: p.name)
def test_the_shipped_params_files_pass(path):
    check_params_file(path)


def test_good_forms_pass(tmp_path):
    text = """\
# every section form rcl takes
/**:
  ros__parameters:
    flag: true
    count: -3
    hex: 0x1f
    ratio: 0.5
    exp: 1e3
    big: .inf
    name: limo
    quoted: '5'
    empty_string: ''
    nothing: null
    empty_list: []
    ints: [1, 2, 3]
    doubles: [1.0, 2.5, .nan]
    names: [a, 'b', "c"]
    bools: [true, no]
    nested:
      inner: 1
      deeper: {x: [1.0, 2.0]}
kinematic_sim:
  ros__parameters: {rate_hz: 50.0}
/fleetA/mocap:
  ros__parameters: {seed: 0}
/**/grid_state:
  ros__parameters: {settle_time: 0.2}
/fleetB/*:
  ros__parameters: {}
fleetC:
  dispatcher:
    ros__parameters:
      k_p: 2.0
"""
    check_params_file(write(tmp_path, text))


def test_an_empty_file_passes(tmp_path):
    check_params_file(write(tmp_path, "# nothing yet\n"))


def test_yaml_syntax_error_names_file_and_line(tmp_path):
    path = write(tmp_path, "/**:\n  ros__parameters:\n    a: 1\n    b: [1, 2\n    c: 3\n")
    # yaml's problem mark: the line where the open list turns out unclosed; the context names where it began
    assert fault(path) == (f"{path}:5: not valid YAML: expected ',' or ']', but got ':' (while parsing a flow "
                           "sequence that starts on line 4)")
    path = write(tmp_path, "/**:\n  ros__parameters:\n    a: 1\n   b: 2\n", "indent.yaml")
    assert re.match(at(path, 4) + "not valid YAML", fault(path))


def test_not_yaml_at_all(tmp_path):
    path = write(tmp_path, "{{{ this is not a params file\n")
    assert re.match(re.escape(f"{path}:") + r"\d+: not valid YAML", fault(path))
    path = write(tmp_path, "just some words\n", "words.yaml")
    assert re.match(at(path, 1) + "the top level must be a mapping of node sections", fault(path))
    path = write(tmp_path, "- a\n- b\n", "list.yaml")
    assert re.match(at(path, 1) + "the top level must be a mapping", fault(path))


def test_binary_file(tmp_path):
    path = tmp_path / "weights.yaml"
    path.write_bytes(b"/**:\n  ros__parameters:\n" + bytes(range(256)) * 4)   # byte 10 is a newline
    assert re.match(at(path, 4) + r"not a UTF-8 text params file \(byte 0x80 at offset 152\): is it binary\?",
                    fault(path))
    path = tmp_path / "nul.yaml"
    path.write_bytes(b"/**:\n  ros__parameters:\n    a: 1\x00\n")
    assert re.match(at(path, 3) + "not a text params file \\(NUL byte\\)", fault(path))
    path = tmp_path / "utf.yaml"
    path.write_bytes(b"/**:\n  ros__parameters:\n    name: caf\xe9\n")
    assert re.match(at(path, 3) + r"not a UTF-8 text params file \(byte 0xe9", fault(path))
    path = tmp_path / "ctrl.yaml"
    path.write_bytes(b"/**:\n  ros__parameters:\n    name: a\x07b\n")
    assert re.match(at(path, 3) + "not a text file: unacceptable character #x0007", fault(path))


def test_unreadable(tmp_path):
    assert fault(tmp_path / "missing.yaml") == f"{tmp_path / 'missing.yaml'}: cannot read params file: " \
                                               "No such file or directory"
    assert "cannot read params file" in fault(tmp_path)   # a directory


def test_huge_or_deeply_nested_files(tmp_path, monkeypatch):
    import llm_nar_ros.core.params_check as params_check

    monkeypatch.setattr(params_check, "MAX_BYTES", 1 << 20)
    path = tmp_path / "model.yaml"
    path.write_bytes(b"#" * (2 << 20))
    assert fault(path) == f"{path}: larger than 1 MiB: not a params file (a model or a bag given by mistake?)"
    path = write(tmp_path, "a: " + "[" * 700 + "]" * 700 + "\n", "deep.yaml")
    assert re.match(at(path, 1) + "nested too deeply", fault(path))


def test_section_without_ros_parameters(tmp_path):
    path = write(tmp_path, "/**:\n  ros__parameters:\n    a: 1\nmocap:\n  seed: 3\n")
    message = fault(path)
    assert re.match(at(path, 5), message) and "section 'mocap/seed'" in message and "ros__parameters" in message
    path = write(tmp_path, "mocap: 5\n", "scalar.yaml")
    assert re.match(at(path, 1) + "section 'mocap': expected a mapping with 'ros__parameters:'", fault(path))
    path = write(tmp_path, "ros__parameters:\n  a: 1\n", "top.yaml")
    assert re.match(at(path, 1) + "'ros__parameters' needs a node name above it", fault(path))


def test_ros_parameters_must_be_a_mapping(tmp_path):
    path = write(tmp_path, "/**:\n  ros__parameters:\nmocap:\n  ros__parameters: {seed: 1}\n")
    assert re.match(at(path, 2) + "section '/\\*\\*': 'ros__parameters' must hold a mapping of parameters, found "
                    "no value", fault(path))
    path = write(tmp_path, "mocap:\n  ros__parameters: [1, 2]\n", "list.yaml")
    assert re.match(at(path, 2) + "section 'mocap': 'ros__parameters' must hold a mapping", fault(path))


def test_bad_node_names(tmp_path):
    path = write(tmp_path, "1mocap:\n  ros__parameters: {seed: 1}\n")
    assert re.match(at(path, 2) + "section '1mocap': node name '1mocap' is not valid", fault(path))
    path = write(tmp_path, "/fleet-a/mocap:\n  ros__parameters: {seed: 1}\n", "ns.yaml")
    assert re.match(at(path, 2) + "section '/fleet-a/mocap': namespace '/fleet-a' is not valid", fault(path))


def test_empty_value(tmp_path):
    path = write(tmp_path, "/**:\n  ros__parameters:\n    cell_size:\n    t_max: 0\n")
    assert re.match(at(path, 3) + "section '/\\*\\*', parameter 'cell_size': no value", fault(path))


def test_mixed_int_and_double_list(tmp_path):
    path = write(tmp_path, "/**:\n  ros__parameters:\n    t_max: 0\n    map_origin: [0, 0.5]\n")
    message = fault(path)
    assert re.match(at(path, 4) + "section '/\\*\\*', parameter 'map_origin': list mixes integer and double values "
                    "\\('0.5' is double\\)", message)
    assert "write 1.0, not 1" in message


@pytest.mark.parametrize("items, first, second", [
    ("[1, 'two']", "integer", "string"),
    ("[true, 1]", "bool", "integer"),
    ("[a, 2.5]", "string", "double"),
])
def test_other_mixed_lists(tmp_path, items, first, second):
    path = write(tmp_path, f"gnn_nar:\n  ros__parameters:\n    seeds: {items}\n")
    message = fault(path)
    assert re.match(at(path, 3) + f"section 'gnn_nar', parameter 'seeds': list mixes {first} and {second}", message)
    assert "write 1.0" not in message


def test_block_list_names_the_line_of_the_bad_item(tmp_path):
    path = write(tmp_path, "/**:\n  ros__parameters:\n    starts:\n      - 0\n      - 1\n      - 2.0\n      - 3\n")
    assert re.match(at(path, 6) + "section '/\\*\\*', parameter 'starts': list mixes integer and double", fault(path))


def test_nested_lists_and_maps_in_lists(tmp_path):
    path = write(tmp_path, "/**:\n  ros__parameters:\n    starts: [[0, 0], [4, 0]]\n")
    assert re.match(at(path, 3) + "section '/\\*\\*', parameter 'starts': a list may hold only bools, integers, "
                    "doubles or strings, not a list", fault(path))
    path = write(tmp_path, "/**:\n  ros__parameters:\n    robots:\n      - {name: limo1}\n", "maps.yaml")
    assert re.match(at(path, 4) + "section '/\\*\\*', parameter 'robots': .* not a mapping", fault(path))


def test_nested_mappings_are_namespaced_parameters_checked_at_their_leaves(tmp_path):
    path = write(tmp_path, "fusion:\n  ros__parameters:\n    gains:\n      pid: {p: 1.0, i: [1, 2.0]}\n")
    assert re.match(at(path, 4) + "section 'fusion', parameter 'gains.pid.i': list mixes", fault(path))
    path = write(tmp_path, "fusion:\n  ros__parameters:\n    gains:\n      p:\n", "leaf.yaml")
    assert re.match(at(path, 4) + "section 'fusion', parameter 'gains.p': no value", fault(path))


def test_namespace_sections_nested_as_mappings_name_the_whole_section(tmp_path):
    path = write(tmp_path, "fleetA:\n  mocap:\n    ros__parameters:\n      offsets: [1, 2.0]\n")
    assert re.match(at(path, 4) + "section 'fleetA/mocap', parameter 'offsets'", fault(path))


def test_aliases_are_refused_as_rcl_does(tmp_path):
    path = write(tmp_path, "/**:\n  ros__parameters:\n    a: &x 1.0\n    b: *x\n")
    assert re.match(at(path, 4) + "alias '\\*x'", fault(path))


def test_complex_keys(tmp_path):
    path = write(tmp_path, "/**:\n  ros__parameters:\n    ? [a, b]\n    : 1\n")
    assert re.match(at(path, 3) + "section '/\\*\\*': a key must be a plain name, not a list", fault(path))


def test_the_line_is_the_offending_parameters_own(tmp_path):
    text = (ROOT / "params" / "room-5x4_agents-4.yaml").read_text()
    lines = text.splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.strip().startswith("map_origin:"))
    lines[k] = "    map_origin: [0, 0.0]"
    path = write(tmp_path, "\n".join(lines) + "\n")
    assert re.match(at(path, k + 1) + "section '/\\*\\*', parameter 'map_origin'", fault(path))


@pytest.mark.parametrize("text, kind", [
    ("1", int), ("-3", int), ("+5", int), ("0x1F", int), ("010", int), ("9223372036854775807", int),
    ("9223372036854775808", float),              # strtol overflows, strtod reads it
    ("08", float),                               # strtol stops at '8'; strtod reads 8.0
    ("1.5", float), ("1.", float), (".5", float), ("1e3", float), ("-2E-2", float), (".inf", float),
    ("-.Inf", float), ("nan", float), ("inf", float), ("0x1p3", float),
    ("1e999", str), ("1e-400", str),             # ERANGE: rcl keeps the text
    ("true", bool), ("Yes", bool), ("off", bool), ("n", bool),
    ("abc", str), ("null", str), ("~", str), ("1_000", str), ("5e", str), ("'5'", str), ('"true"', str),
])
def test_scalars_are_typed_as_rcl_types_them(text, kind):
    node = yaml.compose(f"v: {text}").value[0][1]
    assert rcl_type(node) is kind


def test_check_text_uses_the_given_name():
    with pytest.raises(ConfigError, match=re.escape("inline:3: section 'x', parameter 'v': list mixes")):
        check_text("x:\n  ros__parameters:\n    v: [1, 1.5]\n", "inline")


def test_main_prints_one_error_line_and_exits_2(tmp_path, capsys):
    good = ROOT / "params" / "room-5x4_agents-4.yaml"
    bad = write(tmp_path, "/**:\n  ros__parameters:\n    t_max: [1, 2.0]\n")
    assert main([str(good)]) == 0
    assert main([str(good), str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [f"error: {bad}:3: section '/**', parameter 't_max': list mixes integer and double "
                                "values ('2.0' is double): a ROS list holds one type (write 1.0, not 1, in a list of "
                                "doubles)"]


def test_module_runs_as_a_script(tmp_path):
    bad = tmp_path / "bin.yaml"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00")
    proc = subprocess.run([sys.executable, "-m", "llm_nar_ros.core.params_check", str(bad)], capture_output=True,
                          text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [f"error: {bad}:1: not a UTF-8 text params file (byte 0x89 at offset 0): "
                                        "is it binary?"]
