"""Check a ROS 2 ``--params-file`` the way rcl will read it, before rclpy sees it (no ROS needed).

rcl (rcl_yaml_param_parser) answers a bad file with an ``RCLError`` traceback inside ``rclpy.init``; this
module finds the same faults first and names each one as ``FILE:LINE: what is wrong``:

- the file must be readable UTF-8 text (a binary file is named by the line of its first bad byte);
- YAML syntax (the line comes from yaml's problem mark); aliases (``*name``) are refused, as rcl does;
- the top level is a mapping of node sections: ``/**``, ``name``, ``/ns/name``, ``/**/name``, ``ns/*``, or
  namespace keys nested as mappings (``ns: {name: {ros__parameters: ...}}``), each ending in a
  ``ros__parameters:`` mapping;
- under ``ros__parameters`` a key maps to a value ROS can hold (bool, integer, double, string, or a list of
  one of those, all of one type: rcl refuses ``[1, 2.5]``), or to a mapping of namespaced parameters
  (``a: {b: 1}`` is the parameter ``a.b``), whose leaves are checked the same way.

Scalars are typed from their text as rcl types them (not as YAML would): quoted is a string; ``true``,
``yes``, ``on``... a bool; what C's strtol reads whole an integer; what strtod reads whole a double
(``1e3``, ``.inf``, ``nan``); anything else a string (``null`` too). An empty value is an error.

Run as ``python -m llm_nar_ros.core.params_check FILE...``: prints ``error: ...`` and exits 2 on the first
bad file, exits 0 when all are good.
"""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import yaml
from yaml.reader import ReaderError

from .errors import ConfigError

PARAMS_KEY = "ros__parameters"
MAX_BYTES = 16 << 20   # far above any params file; a model file given by mistake is not read whole

_TRUE = {"Y", "y", "yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON"}
_FALSE = {"N", "n", "no", "No", "NO", "false", "False", "FALSE", "off", "Off", "OFF"}
_SPECIAL_FLOATS = {".nan", ".NaN", ".NAN", ".inf", ".Inf", ".INF", "+.inf", "+.Inf", "+.INF", "-.inf", "-.Inf",
                   "-.INF"}
# C's isspace, which strtol/strtod skip before the number.
_WS = "[ \t\n\v\f\r]*"
# strtol(value, &end, 0) consuming the whole text: decimal, 0x hex or 0 octal.
_C_INT = re.compile(_WS + r"[+-]?(?:0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)\Z")
# strtod consuming the whole text: decimal (with exponent), hex float, inf/infinity, nan/nan(chars).
_C_FLOAT = re.compile(_WS + r"[+-]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
                      r"|0[xX](?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)(?:[pP][+-]?[0-9]+)?"
                      r"|(?i:inf(?:inity)?)|(?i:nan)(?:\([0-9A-Za-z_]*\))?)\Z")


def _c_int(text: str) -> int:
    """The value strtol(text, NULL, 0) reads from a text _C_INT matched whole."""
    body = text.strip(" \t\n\v\f\r")
    sign = -1 if body.startswith("-") else 1
    digits = body.lstrip("+-")
    if digits[:2] in ("0x", "0X"):
        return sign * int(digits[2:], 16)
    if len(digits) > 1 and digits.startswith("0"):
        return sign * int(digits, 8)
    return sign * int(digits)


_NAME_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")

TYPE_NAMES = {bool: "bool", int: "integer", float: "double", str: "string"}


def rcl_type(node: yaml.ScalarNode) -> type:
    """The type rcl gives a scalar value: bool, int, float or str (from its text and quoting)."""
    text = node.value
    if node.style in ("'", '"'):
        return str
    if text in _TRUE or text in _FALSE:
        return bool
    if _C_INT.match(text) and -2 ** 63 <= _c_int(text) < 2 ** 63:
        return int  # (on overflow strtol sets ERANGE and rcl goes on to strtod)
    if text in _SPECIAL_FLOATS:
        return float
    if _C_FLOAT.match(text):
        body = text.strip()
        try:
            value = float.fromhex(body) if re.match(r"[+-]?0[xX]", body) else float(body.split("(")[0])
        except (ValueError, OverflowError):
            return str
        if re.search(r"(?i)inf|nan", body):
            return float
        # strtod sets ERANGE on overflow and underflow: rcl then keeps the text as a string
        mantissa = re.split(r"[pP]" if re.match(r"[+-]?0[xX]", body) else r"[eE]", body)[0]
        if math.isinf(value) or (value == 0.0 and re.search(r"[1-9a-fA-F]", mantissa.lstrip("+-").lstrip("0xX"))):
            return str
        if value != 0.0 and abs(value) < sys.float_info.min:
            return str
        return float
    return str


def _line(node: yaml.Node) -> int:
    return node.start_mark.line + 1


def _valid_name(section: str) -> str | None:
    """Why rcl would refuse this node section name, or None (rmw's node name / namespace rules)."""
    if section == "/**":
        return None
    namespace, sep, name = section.rpartition("/")
    if sep:
        if not namespace.startswith("/"):
            namespace = "/" + namespace
        if namespace != "/**":
            tokens = namespace[1:].split("/")
            if namespace != "/" and not all(t in ("*", "**") or _NAME_TOKEN.match(t) for t in tokens):
                return (f"namespace '{namespace}' is not valid (names of letters, digits and '_', not starting "
                        "with a digit, separated by single '/')")
    if name != "*" and not _NAME_TOKEN.match(name):
        return f"node name '{name}' is not valid (letters, digits and '_', not starting with a digit)"
    return None


class _Checker:
    def __init__(self, path: str):
        self.path = path

    def fail(self, node_or_line, text: str) -> None:
        line = node_or_line if isinstance(node_or_line, int) else _line(node_or_line)
        raise ConfigError(f"{self.path}:{line}: {text}")

    def key(self, node: yaml.Node, where: str) -> str:
        if not isinstance(node, yaml.ScalarNode):
            self.fail(node, f"{where}: a key must be a plain name, not a {_kind(node)}")
        if node.value == "":
            self.fail(node, f"{where}: empty key")
        return node.value

    def document(self, root: yaml.Node | None) -> None:
        if root is None:
            return  # an empty file (or only comments): rcl reads no parameters from it
        if not isinstance(root, yaml.MappingNode):
            self.fail(root, f"the top level must be a mapping of node sections ('/**:', 'node_name:', ...), "
                            f"not a {_kind(root)}")
        self.sections(root, [])

    def sections(self, mapping: yaml.MappingNode, namespace: list[str]) -> None:
        for key_node, value in mapping.value:
            where = f"section '{'/'.join(namespace)}'" if namespace else "top level"
            key = self.key(key_node, where)
            if key.startswith(PARAMS_KEY):
                if not namespace:
                    self.fail(key_node, f"'{key}' needs a node name above it (e.g. '/**:' or 'node_name:')")
                section = "/".join(namespace)
                why = _valid_name(section)
                if why:
                    self.fail(key_node, f"section '{section}': {why}")
                if not isinstance(value, yaml.MappingNode):
                    self.fail(value, f"section '{section}': '{PARAMS_KEY}' must hold a mapping of parameters, "
                                     f"found {_describe(value)}")
                self.parameters(section, value, [])
                continue
            name = "/".join(namespace + [key])
            if not isinstance(value, yaml.MappingNode):
                self.fail(value, f"section '{name}': expected a mapping with '{PARAMS_KEY}:' under the node "
                                 f"name, found {_describe(value)}")
            self.sections(value, namespace + [key])

    def parameters(self, section: str, mapping: yaml.MappingNode, prefix: list[str]) -> None:
        for key_node, value in mapping.value:
            key = self.key(key_node, f"section '{section}'")
            name = ".".join(prefix + [key])
            where = f"section '{section}', parameter '{name}'"
            if isinstance(value, yaml.MappingNode):
                self.parameters(section, value, prefix + [key])  # namespaced parameters: name.sub
            elif isinstance(value, yaml.SequenceNode):
                self.sequence(where, value)
            else:
                self.scalar(where, value)

    def scalar(self, where: str, node: yaml.ScalarNode) -> type:
        if node.style is None and node.value == "":
            self.fail(node, f"{where}: no value (write a bool, number, string or list; '' for an empty "
                            "string)")
        return rcl_type(node)

    def sequence(self, where: str, node: yaml.SequenceNode) -> None:
        first: type | None = None
        for item in node.value:
            if not isinstance(item, yaml.ScalarNode):
                self.fail(item, f"{where}: a list may hold only bools, integers, doubles or strings, not a "
                                f"{_kind(item)}")
            kind = self.scalar(where, item)
            if first is None:
                first = kind
            elif kind is not first:
                hint = " (write 1.0, not 1, in a list of doubles)" if {first, kind} == {int, float} else ""
                self.fail(item, f"{where}: list mixes {TYPE_NAMES[first]} and {TYPE_NAMES[kind]} values "
                                f"({item.value!r} is {TYPE_NAMES[kind]}): a ROS list holds one type{hint}")


def _kind(node: yaml.Node) -> str:
    return {yaml.MappingNode: "mapping", yaml.SequenceNode: "list"}.get(type(node), "scalar")


def _describe(node: yaml.Node) -> str:
    if isinstance(node, yaml.ScalarNode):
        return "no value" if node.style is None and node.value == "" else f"the value {node.value!r}"
    return f"a {_kind(node)}"


def check_text(text: str, path: str = "<params>") -> None:
    """Check params-file text; raise ConfigError ``PATH:LINE: ...`` at the first fault."""
    checker = _Checker(path)
    try:
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            if isinstance(event, yaml.AliasEvent):
                checker.fail(event.start_mark.line + 1, f"alias '*{event.anchor}': ROS params files cannot "
                                                        "use YAML aliases (write the value out)")
        documents = list(yaml.compose_all(text, Loader=yaml.SafeLoader))
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else 1
        problem = exc.problem or exc.context or str(exc).splitlines()[0]
        if exc.problem and exc.context:
            where = (f" that starts on line {exc.context_mark.line + 1}"
                     if exc.context_mark is not None and exc.context_mark.line + 1 != line else "")
            problem += f" ({exc.context}{where})"
        raise ConfigError(f"{path}:{line}: not valid YAML: {problem}") from None
    except ReaderError as exc:
        line = text.count("\n", 0, exc.position) + 1
        raise ConfigError(f"{path}:{line}: not a text file: unacceptable character #x{exc.character:04x}"
                          if isinstance(exc.character, int) else f"{path}:{line}: {exc.reason}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}:1: not valid YAML: {str(exc).splitlines()[0]}") from None
    except RecursionError:
        raise ConfigError(f"{path}:1: nested too deeply for a params file") from None
    for root in documents:
        checker.document(root)


def check_params_file(path: str | Path) -> None:
    """Check one ``--params-file`` as rcl will read it; raise ConfigError ``FILE:LINE: ...`` naming the fault."""
    name = str(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"{name}: cannot read params file: {exc.strerror or exc}") from None
    if len(data) > MAX_BYTES:
        raise ConfigError(f"{name}: larger than {MAX_BYTES >> 20} MiB: not a params file (a model or a bag given "
                          "by mistake?)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ConfigError(f"{name}:{line}: not a UTF-8 text params file (byte 0x{data[exc.start]:02x} at offset "
                          f"{exc.start}): is it binary?") from None
    if text.startswith("\ufeff"):
        text = text[1:]
    if "\x00" in text:
        line = text.count("\n", 0, text.index("\x00")) + 1
        raise ConfigError(f"{name}:{line}: not a text params file (NUL byte): is it binary?")
    check_text(text, name)


def main(argv: list[str] | None = None) -> int:
    files = sys.argv[1:] if argv is None else argv
    if not files:
        print("usage: python -m llm_nar_ros.core.params_check PARAMS.yaml...", file=sys.stderr)
        return 2
    for path in files:
        try:
            check_params_file(path)
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
