"""Glue shared by every node: QoS profiles, validated parameters, JSON messages, run() with Jazzy shutdown.

Nothing here plans or simulates; it only moves data between ROS and the pure core.
"""

from __future__ import annotations

import json
import sys
import time
from typing import Any, Callable, Optional

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy._rclpy_pybind11 import RCLError
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from std_msgs.msg import String

from ..core.errors import BagError, ConfigError
from ..core.messages import MessageError, parse
from ..core.fleet_config import FLEET_PARAMETERS, FleetConfig

SENSOR_QOS = qos_profile_sensor_data  # poses: best effort, keep last 5
RELIABLE_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
# Latched (transient local, depth 1) for mapf/state and mapf/joint_action: a late-joining subscriber still
# gets the current step, and the episode/step check in every receiver drops a replayed old one.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

_TYPE_DEFAULTS = {list: [], float: 0.0, int: 0, str: "", bool: False}


def params_files(argv: Optional[list[str]] = None) -> list[str]:
    """The ``--params-file`` arguments of this process."""
    argv = sys.argv if argv is None else argv
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--params-file"]


def params_source(node: Node) -> str:
    """The params file(s) this process was started with, for error messages."""
    files = params_files()
    return ", ".join(files) if files else f"parameters of node '{node.get_name()}'"


def declare(node: Node, name: str, default: Any, description: str, *, low: float | None = None,
            high: float | None = None, choices: tuple | None = None) -> Any:
    """Declare one parameter with its description and range; return its value, validated."""
    desc = ParameterDescriptor(description=description)
    if low is not None and high is not None:
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
        elif isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    try:
        value = node.declare_parameter(name, default, desc).value
    except Exception as exc:  # noqa: BLE001 - rclpy raises several types for bad overrides
        raise ConfigError(f"{params_source(node)}: parameter '{name}': {exc}") from None
    if low is not None and high is not None and not isinstance(value, (bool, str, list)):
        if not low <= value <= high:
            raise ConfigError(f"{params_source(node)}: parameter '{name}': {value} is outside [{low}, {high}]")
    if choices is not None and value not in choices:
        raise ConfigError(f"{params_source(node)}: parameter '{name}': {value!r} is not one of {choices}")
    return value


def declare_fleet(node: Node) -> FleetConfig:
    """Declare the shared ``/**`` parameters and return the validated fleet configuration."""
    values = {}
    for name, (kind, description) in FLEET_PARAMETERS.items():
        default: Any = _TYPE_DEFAULTS[kind]
        if name == "map_origin":
            default = [0.0, 0.0]
        if name == "cell_size":
            default = 1.0
        # Empty-list defaults need an explicit type for rclpy: declare with the dynamic typing off.
        desc = ParameterDescriptor(description=description, dynamic_typing=kind is list)
        try:
            values[name] = node.declare_parameter(name, None if kind is list else default, desc).value
        except Exception as exc:  # noqa: BLE001
            raise ConfigError(f"{params_source(node)}: parameter '{name}': {exc}") from None
        if values[name] is None and kind is list and name == "map_origin":
            values[name] = [0.0, 0.0]
    if isinstance(values.get("map_origin"), (list, tuple)):
        values["map_origin"] = [float(v) if isinstance(v, int) else v for v in values["map_origin"]]
    if isinstance(values.get("cell_size"), int):
        values["cell_size"] = float(values["cell_size"])
    return FleetConfig.from_parameters(values, params_source(node))


def to_json_msg(payload: dict) -> String:
    return String(data=json.dumps(payload, separators=(",", ":")))


class Throttled:
    """Log a repeated warning at most once per ``period`` seconds (wall clock), counting the rest."""

    def __init__(self, node: Node, period: float = 2.0):
        self.node, self.period, self.last, self.suppressed = node, period, -1e9, 0

    def warn(self, text: str) -> None:
        now = time.monotonic()
        if now - self.last >= self.period:
            extra = f" ({self.suppressed} similar suppressed)" if self.suppressed else ""
            self.node.get_logger().warning(text + extra)
            self.last, self.suppressed = now, 0
        else:
            self.suppressed += 1


def check_undeclared(node: Node, argv: Optional[list[str]] = None) -> None:
    """Reject keys of this node's params-file sections that it never declared (rclpy ignores them)."""
    import yaml

    files = params_files(argv)
    names = {"/**", node.get_name(), node.get_fully_qualified_name(), node.get_fully_qualified_name().lstrip("/")}
    for path in files:
        try:
            doc = yaml.safe_load(open(path)) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigError(f"{path}: cannot read params file ({exc})") from None
        for section, body in doc.items():
            if section not in names or not isinstance(body, dict):
                continue
            for key in (body.get("ros__parameters") or {}):
                if not node.has_parameter(key):
                    raise ConfigError(f"{path}: parameter '{key}' in section '{section}' is not a parameter of "
                                      f"node '{node.get_name()}' (a typo?)")


TOPICS = {"state": "mapf/state", "joint_action": "mapf/joint_action", "events": "mapf/events"}


def parse_or_drop(throttled: Throttled, kind: str, msg: String) -> Optional[dict]:
    """The validated payload of a JSON message, or None after a throttled warning naming the field."""
    try:
        return parse(kind, msg.data)
    except MessageError as exc:
        throttled.warn(f"dropped {TOPICS[kind]}: {exc}")
        return None


def _spin(node: Node) -> None:
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.spin()


def run(make_node: Callable[[], Node], args: Optional[list[str]] = None,
        body: Callable[[Node], None] = _spin) -> int:
    """Init, run ``body`` (spin by default) until done or SIGINT/SIGTERM, shut down cleanly (Jazzy has no
    `with rclpy.init()`).

    A ``ConfigError`` or ``BagError`` at start-up is printed with the parameter, file or topic it names and
    exits with 2.
    """
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = make_node()
        check_undeclared(node)
        body(node)
    except (ConfigError, BagError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # A signal can invalidate the context while a callback is running; only then is this benign.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            try:
                node.destroy_node()
            except RCLError:
                pass  # the context went away with the signal: nothing left to release
        rclpy.try_shutdown()
    return code
