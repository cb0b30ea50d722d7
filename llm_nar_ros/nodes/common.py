"""Glue shared by every node: QoS profiles, validated parameters, JSON messages, run() with Jazzy shutdown.

Nothing here plans or simulates; it only moves data between ROS and the pure core.
"""

from __future__ import annotations

import array
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Optional

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy._rclpy_pybind11 import RCLError
from rclpy.node import Node
from std_msgs.msg import String

from ..core.errors import BagError, ConfigError
from ..core.liveness import NodeWatch
from ..core.messages import MessageError, max_bytes, parse
from ..core.fleet_config import DEFAULT_FLEET_ID, FLEET_PARAMETERS, OPTIONAL_DEFAULTS, FleetConfig
# the nodes import the profiles from here
from ..qos import COMMAND_QOS, EVENTS_QOS, LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS  # noqa: F401

# One process runs one node: the fleet it declared is what its JSON messages carry and what it accepts
# (set by declare_fleet; None in a process without a fleet, like a test's probe).
_fleet: Optional[FleetConfig] = None
_dropped = 0  # messages this process dropped (bad, oversized, another fleet's): reported in its heartbeats
HEARTBEAT_TOPIC = "mapf/heartbeat"
HEARTBEAT_HZ = 10.0


def params_files(argv: Optional[list[str]] = None) -> list[str]:
    """The ``--params-file`` arguments of this process."""
    argv = sys.argv if argv is None else argv
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--params-file"]


def params_source(node: Node) -> str:
    """The params file(s) this process was started with, for error messages."""
    files = params_files()
    return ", ".join(files) if files else f"parameters of node '{node.get_name()}'"


def declare(node: Node, name: str, default: Any, description: str, *, low: float | None = None,
            high: float | None = None, choices: tuple | None = None,
            live: bool | Callable[[Any], None] = False) -> Any:
    """Declare one parameter with its description and range; return its value, validated.

    ``live``: the parameter may change while the node runs (``ros2 param set``): True sets the node's
    attribute of the same name, a callable is called with the new value. Anything else is declared read-only,
    so ``ros2 param set`` is refused instead of answering "successful" for a value the node never reads again.
    """
    desc = ParameterDescriptor(description=description, read_only=not live)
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
    why = _out_of_bounds(value, low, high, choices)
    if why:
        raise ConfigError(f"{params_source(node)}: parameter '{name}': {why}")
    if live:
        apply = live if callable(live) else (lambda v, n=name: setattr(node, n, v))
        specs = node.__dict__.setdefault("_live_parameters", {})
        if not specs:
            # Registered with the first live parameter: rclpy also calls it for every later declaration,
            # which it lets through (only names already in specs are checked and applied).
            node.add_on_set_parameters_callback(lambda params: _on_set_live(node, params))
        specs[name] = (low, high, choices, apply)
    return value


def _out_of_bounds(value: Any, low, high, choices) -> str | None:
    """Why ``value`` is outside [low, high] or not one of ``choices`` (None when it is fine)."""
    if low is not None and high is not None and not isinstance(value, (bool, str, list, tuple)):
        if not low <= value <= high:  # also refuses NaN
            return f"{value} is outside [{low}, {high}]"
    if choices is not None and value not in choices:
        return f"{value!r} is not one of {choices}"
    return None


def _on_set_live(node: Node, params: list) -> SetParametersResult:
    """Check every live parameter of one set request, then apply them all and log each change.

    rclpy has already refused read-only parameters and wrong types; ranges are checked again here because
    rclpy's range check lets a value through within a tolerance of the bound. Names without a spec pass
    (``use_sim_time`` is rclpy's own; declarations of other parameters also come through here).
    """
    specs = node.__dict__.get("_live_parameters", {})
    changes = []
    for p in params:
        if p.name not in specs:
            continue
        low, high, choices, apply = specs[p.name]
        why = _out_of_bounds(p.value, low, high, choices)
        if why:
            return SetParametersResult(successful=False, reason=f"parameter '{p.name}': {why}")
        changes.append((p.name, p.value, apply))
    applied = []
    for name, value, apply in changes:
        old = node.get_parameter(name).value
        try:
            apply(value)
        except (ValueError, TypeError, ConfigError) as exc:
            # rclpy keeps every old value of a refused request: undo what this request already applied, or
            # the node would run on values its parameters no longer show.
            for done_old, done_apply in reversed(applied):
                done_apply(done_old)
            return SetParametersResult(successful=False, reason=f"parameter '{name}': {exc}")
        applied.append((old, apply))
    for (name, value, _), (old, _) in zip(changes, applied):
        node.get_logger().info(f"{node.get_fully_qualified_name()}: parameter {name}: {_shown(old)!r} -> "
                               f"{_shown(value)!r}")
    return SetParametersResult(successful=True)


def _shown(value: Any) -> Any:
    """A parameter value as a log line shows it: rclpy hands a set double array over as array('d', ...)."""
    return list(value) if isinstance(value, array.array) else value


def live_parameters(node: Node) -> list[str]:
    """The parameters of ``node`` that may change while it runs."""
    return sorted(node.__dict__.get("_live_parameters", {}))


def declare_fleet(node: Node, own: tuple[str, ...] = ()) -> FleetConfig:
    """Declare the shared ``/**`` parameters and return the validated fleet configuration.

    ``own``: optional fleet keys that mean something else to this node (fusion's ``mode`` is its fusion mode):
    not declared as fleet keys, they take their defaults in the configuration.

    Only the keys of OPTIONAL_DEFAULTS have a default. Every other one is declared without a value, so a params
    file that lacks it stops the node (FleetConfig: "parameter 'cell_size': is missing") instead of running it
    on a guess: 1 m cells on a fleet of 0.5 m cells would drive every robot to the wrong place.
    """
    from rclpy.parameter import Parameter

    values = {}
    for name, (kind, description) in FLEET_PARAMETERS.items():
        if name in own and name in OPTIONAL_DEFAULTS:
            continue
        if kind is list:
            # No default, and the element type comes from the file: declared with dynamic typing.
            initial: Any = None
        elif name in OPTIONAL_DEFAULTS:
            initial = OPTIONAL_DEFAULTS[name]
        else:
            # Statically typed without a value: the parameter stays unset (None) unless the file gives it.
            initial = {float: Parameter.Type.DOUBLE, int: Parameter.Type.INTEGER, str: Parameter.Type.STRING}[kind]
        desc = ParameterDescriptor(description=description, dynamic_typing=kind is list, read_only=True)
        try:
            values[name] = node.declare_parameter(name, initial, desc).value
        except Exception as exc:  # noqa: BLE001
            raise ConfigError(f"{params_source(node)}: parameter '{name}': {exc}") from None
    if isinstance(values.get("map_origin"), (list, tuple)):
        values["map_origin"] = [float(v) if isinstance(v, int) else v for v in values["map_origin"]]
    global _fleet
    _fleet = FleetConfig.from_parameters(values, params_source(node))
    return _fleet


def fleet_id() -> str:
    return _fleet.fleet_id if _fleet is not None else DEFAULT_FLEET_ID


def write_journal(path: str, text: str) -> None:
    """Write a node's journal atomically (a temporary file beside it, then os.replace): a kill at any moment
    leaves the old journal or the new one, never half of one."""
    target = Path(path)
    tmp = target.with_name(target.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, target)


def to_json_msg(payload: dict) -> String:
    """A JSON payload as std_msgs/String; episode-bound payloads carry this process's fleet id."""
    if _fleet is not None and "episode" in payload and "fleet" not in payload:
        payload = {**payload, "fleet": _fleet.fleet_id}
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


def section_applies(section: str, fqn: str) -> bool:
    """Whether the params-file section ``section`` applies to the node ``fqn``, as rclpy decides it.

    rclpy (node.cpp) puts a '/' in front of the section name, turns every "/*" into "(/\\w+)" (so "/**" is
    any namespace, "/*" one level) and matches the result against the whole fully qualified name:
    ``/**`` and ``/**/kinematic_sim`` apply to /fleetA/kinematic_sim, ``kinematic_sim`` only to /kinematic_sim.
    """
    import re

    name = section if section.startswith("/") else "/" + section
    try:
        return re.fullmatch(name.replace("/*", r"(/\w+)"), fqn) is not None
    except re.error:
        return False


def _sections(doc: Any, path: tuple = ()) -> list[tuple[str, dict]]:
    """Every (section name, parameters) of a params document; nested namespace keys joined by '/'."""
    found = []
    for key, body in (doc or {}).items() if isinstance(doc, dict) else ():
        if key == "ros__parameters" and path:
            found.append(("/".join(path), body if isinstance(body, dict) else {}))
        elif isinstance(body, dict):
            found += _sections(body, path + (str(key),))
    return found


def _names(params: dict, prefix: str = "") -> list[str]:
    """Parameter names of a section; nested mappings are dotted names (``a: {b: 1}`` is ``a.b``), as in rcl."""
    out = []
    for key, value in params.items():
        out += _names(value, f"{prefix}{key}.") if isinstance(value, dict) else [f"{prefix}{key}"]
    return out


def check_undeclared(node: Node, argv: Optional[list[str]] = None) -> None:
    """Reject keys of this node's own params-file sections that it never declared (rclpy ignores them), and a
    plain section of its name (``kinematic_sim:``) when the node runs in a namespace (rcl would not apply it).

    A section that names this node (``kinematic_sim``, ``/**/kinematic_sim``, ``/fleetA/kinematic_sim``) is its
    own: an unknown key there is a typo. A section whose node name is a wildcard (``/**``, ``/fleetA/*``) is
    shared by every node it matches, and as in ROS each node takes only the keys it declares.
    """
    import yaml

    fqn = node.get_fully_qualified_name()
    who = f"'{node.get_name()}'" + (f" ({fqn})" if node.get_namespace() != "/" else "")
    for path in params_files(argv):
        try:
            doc = yaml.safe_load(open(path)) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigError(f"{path}: cannot read params file ({exc})") from None
        for section, params in _sections(doc):
            if section == node.get_name() and node.get_namespace() != "/":
                # rcl reads a plain 'kinematic_sim:' as /kinematic_sim: in a namespace the node would run on
                # its defaults without a word (the bug of issue 14).
                raise ConfigError(f"{path}: section '{section}' applies only to /{section}, not to {fqn}: name it "
                                  f"'/**/{section}' (any namespace) or '{fqn}'")
            if "*" in section.rsplit("/", 1)[-1] or not section_applies(section, fqn):
                continue
            for key in _names(params):
                if not node.has_parameter(key):
                    raise ConfigError(f"{path}: parameter '{key}' in section '{section}' is not a parameter of "
                                      f"node {who} (a typo?)")


TOPICS = {"state": "mapf/state", "joint_action": "mapf/joint_action", "events": "mapf/events",
          "heartbeat": HEARTBEAT_TOPIC, "llm_actions": "mapf/llm/actions", "nar_proposal": "mapf/nar/proposal",
          "plan": "mapf/plan"}


_foreign_fleets: set = set()
_drop_events: dict = {}   # node -> [events publisher, wall time of the last dropped_message event]
DROP_EVENT_PERIOD_S = 2.0


def count_drop(throttled: Throttled, topic: str, why: str) -> None:
    """Count a dropped message and report it: a throttled log line and a throttled ``dropped_message`` event."""
    global _dropped
    _dropped += 1
    throttled.warn(f"dropped {topic}: {why}")
    node = throttled.node
    entry = _drop_events.get(id(node))
    if entry is None:
        entry = _drop_events[id(node)] = [node.create_publisher(String, "mapf/events", EVENTS_QOS), -1e9]
    now = time.monotonic()
    if now - entry[1] >= DROP_EVENT_PERIOD_S:
        entry[1] = now
        entry[0].publish(to_json_msg({"event": "dropped_message", "episode": "", "step": 0,
                                      "stamp": node.get_clock().now().nanoseconds * 1e-9,
                                      "source": node.get_name(), "value": _dropped,
                                      "detail": f"{topic}: {why[:300]} ({_dropped} dropped so far)"}))


def parse_or_drop(throttled: Throttled, kind: str, msg: String, absent_is_ours: bool = False) -> Optional[dict]:
    """The validated payload of a JSON message of this process's fleet, or None after a throttled warning.

    Checked in this order, cheapest first: size (before parsing, against the fleet's robot count), JSON and
    schema (the warning names the field), fleet id (another fleet's message is dropped, and the first one of
    each foreign fleet is logged by name), array lengths of states and joint actions against the fleet.
    ``absent_is_ours``: a message without a fleet id is this graph's (an operator's command, typed by hand with
    ``ros2 topic pub``); one naming another fleet is still dropped.
    """
    global _dropped
    n = len(_fleet.robots) if _fleet is not None else 1
    topic = TOPICS.get(kind, kind)
    try:
        payload = parse(kind, msg.data, max_bytes(kind, n) if _fleet is not None else None)
    except MessageError as exc:
        count_drop(throttled, topic, str(exc))
        return None
    if _fleet is None:
        return payload
    fleet = payload.get("fleet", _fleet.fleet_id if absent_is_ours else DEFAULT_FLEET_ID)
    if fleet != _fleet.fleet_id:
        _dropped += 1
        if fleet not in _foreign_fleets:
            _foreign_fleets.add(fleet)
            throttled.node.get_logger().warning(
                f"ignoring {topic} of fleet {fleet!r}: this graph is fleet {_fleet.fleet_id!r} (two graphs on one "
                f"ROS domain? further messages of that fleet are dropped without a word)")
        return None
    why = None
    if kind == "state":
        if payload["robots"] != list(_fleet.robots):
            why = f"robots {payload['robots'][:8]} are not the fleet's {list(_fleet.robots)[:8]}"
        elif not len(payload["positions"]) == len(payload["goals"]) == n:
            why = f"{len(payload['positions'])} positions and {len(payload['goals'])} goals for {n} robots"
    elif kind == "joint_action" and len(payload["actions"]) != n:
        why = f"{len(payload['actions'])} actions for {n} robots"
    elif kind == "plan" and len(payload["paths"]) != n:
        why = f"{len(payload['paths'])} paths for {n} robots"
    if why is not None:
        count_drop(throttled, topic, why)
        return None
    return payload


def dropped_count() -> int:
    return _dropped


class Heartbeat:
    """Publish this node's heartbeat on ``mapf/heartbeat`` at HEARTBEAT_HZ from a thread of its own.

    Its own thread, so a callback that computes for seconds (a CBS plan, an LLM answer) does not make the
    node look dead; a killed or crashed process stops beating at once. The stamp is the node's clock.
    """

    def __init__(self, node: Node, hz: float = HEARTBEAT_HZ):
        self.node, self.period = node, 1.0 / hz
        self.pub = node.create_publisher(String, HEARTBEAT_TOPIC, RELIABLE_QOS)
        self.name = node.get_fully_qualified_name()
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._beat, name="heartbeat", daemon=True)
        self.thread.start()

    def _beat(self) -> None:
        import os

        seq = 0
        supervisor = os.environ.get("LLM_NAR_SUPERVISOR_PID", "")
        while not self._stop.is_set():
            if supervisor.isdigit() and not _process_alive(int(supervisor)):
                # The bring-up that started us is gone (killed without its cleanup): an orphaned node must
                # not go on driving. SIGTERM ourselves: run() stops the node the normal way (zero twists).
                print(f"error: {self.name}: the bring-up (pid {supervisor}) is gone: stopping", file=sys.stderr,
                      flush=True)
                os.kill(os.getpid(), signal.SIGTERM)
                return
            try:
                stamp = self.node.get_clock().now().nanoseconds * 1e-9
                self.pub.publish(String(data=json.dumps(
                    {"fleet": fleet_id(), "node": self.name, "pid": os.getpid(), "host": PROCESS_SPACE, "seq": seq,
                     "stamp": stamp, "dropped": _dropped}, separators=(",", ":"))))
            except Exception:  # noqa: BLE001 - the context is going away: stop beating
                return
            seq += 1
            self._stop.wait(self.period)

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(timeout=1.0)


def _process_space() -> str:
    """This machine's boot id and this process's pid namespace: two nodes with the same value can check each
    other's pid (empty when /proc cannot tell, and then no node is taken for local)."""
    import os

    try:
        with open("/proc/sys/kernel/random/boot_id") as fh:
            boot = fh.read().strip()
        return f"{boot}/{os.readlink('/proc/self/ns/pid')}"
    except OSError:
        return ""


PROCESS_SPACE = _process_space()


def _process_alive(pid: int) -> bool:
    """The process exists and is not a zombie (a killed parent stays a zombie until it is reaped)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


class HeartbeatWatch:
    """The node side of core.liveness.NodeWatch: heartbeats of this fleet in, lost/back nodes out.

    ``poll()`` is called from a steady-clock timer; heartbeats of another fleet are ignored (and the first
    one of each foreign fleet logged).
    """

    def __init__(self, node: Node, required: list[str], lease_s: float):
        self.node = node
        self.watch = NodeWatch(lease_s=lease_s, required=NodeWatch.names(r for r in required if r),
                               started=time.monotonic())
        self.restarted: list[str] = []
        self.rivals: dict[str, tuple[str, float]] = {}   # our node name -> (other fleet, last heard)
        self.throttled = Throttled(node)
        node.create_subscription(String, HEARTBEAT_TOPIC, self._on_beat, RELIABLE_QOS)

    def _on_beat(self, msg: String) -> None:
        try:
            beat = parse("heartbeat", msg.data, max_bytes("heartbeat", 1))
        except MessageError as exc:
            self.throttled.warn(f"dropped {HEARTBEAT_TOPIC}: {exc}")
            return
        if beat["fleet"] != fleet_id():
            if beat["fleet"] not in _foreign_fleets:
                _foreign_fleets.add(beat["fleet"])
                self.node.get_logger().warning(f"ignoring heartbeats of fleet {beat['fleet']!r} (node "
                                               f"{beat['node']}): this graph is fleet {fleet_id()!r}")
            if beat["node"] in self.watch.required:
                # Another graph runs a node of ours under the same name: its poses and commands share our
                # topics (PoseStamped carries no fleet id), so nothing of ours can be trusted while it lasts.
                self.rivals[beat["node"]] = (beat["fleet"], time.monotonic())
            return
        local = bool(PROCESS_SPACE) and beat.get("host") == PROCESS_SPACE
        if self.watch.beat(beat["node"], time.monotonic(), beat.get("pid"), local):
            self.restarted.append(beat["node"])

    def poll(self) -> tuple[list[str], list[str]]:
        # Local nodes' pids are checked too: a killed node is lost within one watch period, not one lease.
        return self.watch.check(time.monotonic(), _process_alive)

    def rival_graphs(self) -> dict[str, str]:
        """Our node names that another fleet's node also runs now (heard within the lease) -> that fleet."""
        now = time.monotonic()
        return {n: f for n, (f, t) in self.rivals.items() if now - t <= self.watch.lease_s}


def wait_acked(publishers: list, timeout_s: float = 0.5) -> None:
    """Wait until reliable subscribers acknowledged what ``publishers`` sent (bounded: exiting matters more)."""
    from rclpy.duration import Duration

    for pub in publishers:
        try:
            pub.wait_for_all_acked(Duration(nanoseconds=int(timeout_s * 1e9)))
        except Exception:  # noqa: BLE001 - a publisher without subscribers or a closing context
            pass


_stop_requested = threading.Event()
_stop_signal: list[int] = []   # the signal that asked this process to stop (SIGINT, SIGTERM), once one did


def stop_signal() -> Optional[int]:
    """SIGINT or SIGTERM, whichever asked this process to stop first (None: none did). grid_state tells an
    operator's SIGINT (end the lifelong run, with its metrics) from a process manager's SIGTERM (exit, the
    journal goes on)."""
    return _stop_signal[0] if _stop_signal else None


def stop_requested() -> bool:
    """True once SIGINT or SIGTERM arrived: a body that loops on its own (bag_play) ends when it turns."""
    return _stop_requested.is_set()


def _spin(node: Node) -> None:
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while not _stop_requested.is_set():
        executor.spin_once(timeout_sec=0.1)  # our signal handler runs between two waits


def spin_events(node: Node) -> None:
    """A ``run`` body for nodes with many topics or messages (the fleet's nodes, a viewer of every pose):
    rclpy's EventsExecutor (C++) costs about a third of the default one's CPU. The default executor rebuilds
    its wait set at every wake-up, with two QoS event handlers per publisher and subscription: at 64 robots
    (64 cmd_vel topics) that rebuild was a third of the dispatcher's and the simulator's time."""
    from rclpy.experimental import EventsExecutor

    executor = EventsExecutor()
    executor.add_node(node)
    while not _stop_requested.is_set():
        executor.spin_once(timeout_sec=0.1)


def _request_stop(signum, frame) -> None:
    # rclpy's own handlers would shut the context down at once, and a node could not send its last
    # commands (zero twists) any more. Ours only sets a flag the body polls: raising KeyboardInterrupt
    # from here was lost whenever the signal landed inside a finalizer (rclpy's Future.__del__ ran at
    # that moment and Python only printed "Exception ignored"), and the node never exited.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if not _stop_signal:
        _stop_signal.append(signum)
    _stop_requested.set()


def build_node(make_node: Callable[[], Node], partial: list) -> Node:
    """``make_node()``; a Node class is built in two steps so that ``partial`` holds the half-built node when
    its constructor raises (a parameter refused at start-up is then logged by that node: log_error)."""
    if isinstance(make_node, type):
        made = make_node.__new__(make_node)
        partial.append(made)
        made.__init__()
        return made
    return make_node()


def log_error(node: Optional[Node], text: str) -> None:
    """``text`` through the node's logger as well (its log file and /rosout), when the node got that far."""
    if node is None:
        return
    try:
        node.get_logger().error(text)
    except Exception:  # noqa: BLE001 - failed before rclpy's Node.__init__: stderr has it already
        pass


def run(make_node: Callable[[], Node], args: Optional[list[str]] = None,
        body: Callable[[Node], None] = _spin, heartbeat: bool = True) -> int:
    """Init, run ``body`` (spin by default) until done or SIGINT/SIGTERM, shut down cleanly (Jazzy has no
    `with rclpy.init()`).

    A ``ConfigError`` or ``BagError`` at start-up is printed with the parameter, file or topic it names and
    exits with 2. SIGINT and SIGTERM end the body; the node's ``on_shutdown()`` (if it has one: the
    dispatcher's zero twists) runs while the context is still valid, and the exit code is 0. Every node
    publishes heartbeats on ``mapf/heartbeat`` from the moment it is constructed (see ``Heartbeat``).
    """
    # Params files are checked before rclpy sees them: rcl answers a bad one with an RCLError traceback.
    from ..core.params_check import check_params_file
    try:
        for path in params_files(args):
            check_params_file(path)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _request_stop)
    node = None
    beating = None
    code = 0
    partial: list[Node] = []  # the node under construction: a start-up error goes to its logger too
    try:
        node = build_node(make_node, partial)
        check_undeclared(node)
        beating = Heartbeat(node) if heartbeat else None
        body(node)
    except (ConfigError, BagError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        log_error(node or (partial[0] if partial else None), f"error: {exc}")
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # A signal can invalidate the context while a callback is running; only then is this benign.
        if rclpy.ok():
            raise
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if beating is not None:
            beating.stop()
        if node is not None:
            stop = getattr(node, "on_shutdown", None)
            if stop is not None and rclpy.ok():
                try:
                    stop()
                except Exception as exc:  # noqa: BLE001 - the exit must go on; say what failed
                    print(f"error: {node.get_name()}: stopping on shutdown failed: {exc}", file=sys.stderr)
                    code = code or 1
            try:
                node.destroy_node()
            except RCLError:
                pass  # the context went away with the signal: nothing left to release
        elif partial:
            try:
                partial[0].destroy_node()
            except Exception:  # noqa: BLE001 - half-built: release what there is
                pass
        rclpy.try_shutdown()
    return code
