"""The README's two node tables against a running graph over DDS, the way test_domains ties its domain table to
llm_nar_ros.domains: "Parameters: live and read-only" (`| node | live parameters |`) and "The node graph"
(`| node | in | out |`).

One bring-up for the module: every node executable at once, as real processes (`ros2 run llm_nar_ros <node>`,
params/room-5x4_agents-4.yaml), on the domain ``tests-graph`` 10 (llm_nar_ros.domains; test_graph.py uses other
indices of that block). No episode runs: grid_state holds its first state back (``start_delay_s``), so the
graph is quiet while parameters are set. The same graph is read through the nodes' own parameter services
(ListParameters, DescribeParameters, SetParameters) and through the DDS graph (publishers and subscriptions by
node).

Parameters: for each node the parameters whose descriptor is not ``read_only`` must be exactly its README row.
ROS itself declares ``use_sim_time`` (rclpy's TimeSource; writable, the one exception) and
``start_type_description_service`` (rclpy's TypeDescriptionService; read-only like ours). Every live parameter is
set once to another valid value and back: the answer is a success and the node's log shows
``<node>: parameter <name>: <old> -> <new>``; a read-only one is refused. bag_play runs no executor at all (its
playback is a plain loop), so it answers no parameter service: its descriptors are read in a process of its own.

Topics: the publishers and subscriptions each node of the table shows in the graph must be its row, with
``<robot>`` the params file's robots. ROS's own ``/rosout`` and ``/parameter_events`` are left out; every node of
the table also publishes ``mapf/heartbeat`` (the README says so under the table). Conditional entries are checked
in a configuration that enables them: an entry "`T` when `key` != v" or "with `key:=v` also `T`" counts only
where the condition holds, a parenthesised "`T` ... with `key: v`" replaces its entry there, and every reader of
``<prefix>/<robot>/pose`` reads ``<prefix>/poses`` with ``pose_topics: fleet`` (the README's sentence under the
table). The nodes whose rows differ in a configuration run once more in it, in a namespace of their own
(``/fleet``: pose_topics fleet, speedup 2, drive true; ``/external``: mocap with source external).

Not in the topic table (and not checked here): bag_record and bag_play (their topics are the ones recorded) and
fleet_probe (bring-up's check for another graph; it listens to heartbeats for ``probe_s``). llm_prompter runs with
its http backend against the scripted loopback server (LLM_BACKEND).
"""

from __future__ import annotations

import ast
import importlib.util
import json
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import yaml

from llm_nar_ros.domains import domain
from support.openai_server import ChatServer

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PARAMS = ROOT / "params" / "room-5x4_agents-4.yaml"
BAG = ROOT / "test" / "data" / "bags" / "room-5x4_agents-4"
DOMAIN_INDEX = 10   # of the tests-graph block: test_graph.py's bring-ups take 0, 2, 4, 5, 6, 7 and 11

pytestmark = pytest.mark.slow

# test/nodes/conftest.py's environment for node processes and its probe node, loaded by path (a conftest is not
# importable by name from another test directory).
_spec = importlib.util.spec_from_file_location("_node_support", ROOT / "test" / "nodes" / "conftest.py")
node_support = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(node_support)

ROS_OWN_PARAMETERS = {"use_sim_time", "start_type_description_service"}
ROS_OWN_WRITABLE = {"use_sim_time"}          # rclpy declares it writable; every other parameter is ours
ROS_OWN_TOPICS = {"/rosout", "/parameter_events"}
HEARTBEAT = "mapf/heartbeat"
# Where each configuration key of the README's conditions lives in a params file.
KNOBS = {"pose_topics": "/**", "speedup": "/**/kinematic_sim", "drive": "/**/gnn_nar", "source": "/**/mocap",
         "mode": "/**", "execution": "/**"}
VARIANTS = {"fleet": {"pose_topics": "fleet", "speedup": 2.0, "drive": True}, "external": {"source": "external"},
            "lifelong": {"mode": "lifelong"}, "tpg": {"execution": "tpg", "drive": True}}
# No episode while the module runs: no state 0 for 10 minutes, and a monitor that does not give up meanwhile.
QUIET = {"/**/grid_state": {"start_delay_s": 600.0}, "/**/episode_monitor": {"timeout_s": 86400.0}}
# llm_prompter talks to the scripted loopback server (test/support/openai_server.py): every parameter and topic
# of the node is the same for both backends (all declared before the backend is made), and the embedded model's
# load costs a minute of CPU (test_graph's llm_nar bring-up runs it).
LLM_BACKEND = {"backend": "http", "model": "m"}
START_TIMEOUT_S = 300.0   # every node answering its parameter services (torch's import takes the longest)


# -- the README's tables -----------------------------------------------------------------------------------------

def table_rows(heading: str, header: str) -> list[list[str]]:
    """The body rows (cells, stripped) of the table headed ``header`` in the README section ``heading``."""
    lines = README.read_text().splitlines()
    assert heading in lines, f"README has no section {heading!r}"
    rest = lines[lines.index(heading):]
    assert header in rest, f"README section {heading!r} has no table {header!r}"
    rows = []
    for line in rest[rest.index(header) + 2:]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip().strip("|").split("|")])
    return rows


def ticked(text: str) -> list[str]:
    return re.findall(r"`([^`]+)`", text)


def outside_parentheses(text: str) -> str:
    out, depth = [], 0
    for ch in text:
        depth += ch == "("
        if depth == 0:
            out.append(ch)
        depth -= ch == ")" and depth > 0
    return "".join(out)


def parenthesised(text: str) -> list[str]:
    """The contents of the outermost parentheses of ``text``."""
    found, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        if ch == "(":
            depth += 1
            start = i + 1 if depth == 1 else start
        elif ch == ")" and depth:
            depth -= 1
            if depth == 0:
                found.append(text[start:i])
    return found


def items(cell: str) -> list[str]:
    """A cell's entries: split at the commas outside parentheses."""
    out, depth, current = [], 0, []
    for ch in cell:
        depth += (ch == "(") - (ch == ")")
        if ch == "," and depth == 0:
            out.append("".join(current))
            current = []
        else:
            current.append(ch)
    return out + ["".join(current)]


def is_topic(token: str) -> bool:
    # goal_pose: RViz2's topic name, the one topic of the graph without a prefix
    return ("/" in token or token == "goal_pose") and re.fullmatch(r"/?[a-z_<>]+(/[a-z_<>]+)*", token) is not None


def readme_live_parameters() -> dict[str, set[str]]:
    """node -> the parameters its row calls live ("none" and remarks in parentheses name none)."""
    live = {}
    for nodes, params in table_rows("### Parameters: live and read-only", "| node | live parameters |"):
        for node in ticked(nodes):
            live[node] = set(ticked(outside_parentheses(params)))
    return live


Condition = tuple[str, str, object]   # (key, "==" or "!=", value)


@dataclass
class Entry:
    """One entry of a topic cell: its topics, the condition it needs, and replacements under other conditions."""
    topics: list[str]
    condition: Condition | None = None
    instead: list[tuple[Condition, list[str]]] = field(default_factory=list)


def _condition(text: str) -> Condition | None:
    if m := re.search(r"`(\w+)` != ([\w.]+)", text):
        return m[1], "!=", yaml.safe_load(m[2])
    if m := re.search(r"with `(\w+):=(\w+)`", text):
        return m[1], "==", yaml.safe_load(m[2])
    return None


def entries(cell: str) -> list[Entry]:
    out = []
    for item in items(cell):
        outside = outside_parentheses(item)
        entry = Entry([t for t in ticked(outside) if is_topic(t)], _condition(outside))
        for clause in (c for inner in parenthesised(item) for c in inner.split(";")):
            m = re.search(r"with `(\w+): (\w+)`", clause)
            topics = [t for t in ticked(clause) if is_topic(t)]
            if m and topics:
                entry.instead.append(((m[1], "==", yaml.safe_load(m[2])), topics))
        if entry.topics:
            out.append(entry)
    return out


def readme_topics() -> dict[str, dict[str, list[Entry]]]:
    """node -> {"in": entries, "out": entries} of the README's node graph."""
    return {ticked(node)[0]: {"in": entries(ins), "out": entries(outs)}
            for node, ins, outs in table_rows("## The node graph", "| node | in | out |")}


def holds(condition: Condition, config: dict) -> bool:
    key, op, value = condition
    assert key in config, (f"the README's topic table has a condition on `{key}`, which this test does not know: "
                           f"add it to KNOBS and VARIANTS")
    return (config[key] == value) == (op == "==")


def expected_topics(row: list[Entry], config: dict, robots: list[str], namespace: str, reader: bool) -> set[str]:
    """The fully qualified topics of one cell in ``config`` (node in ``namespace``)."""
    names = []
    for entry in row:
        if entry.condition is not None and not holds(entry.condition, config):
            continue
        chosen = next((topics for cond, topics in entry.instead if holds(cond, config)), None)
        if chosen is None:
            chosen = entry.topics
            if reader and config["pose_topics"] == "fleet":
                chosen = [re.sub(r"/<robot>/pose$", "/poses", t) for t in chosen]
        names += chosen
    expanded = {t.replace("<robot>", r) for t in names for r in robots}
    return {t if t.startswith("/") else f"{namespace.rstrip('/')}/{t}" for t in expanded}


# -- the graph ----------------------------------------------------------------------------------------------------

def params_doc() -> dict:
    return yaml.safe_load(PARAMS.read_text())


def config_of(doc: dict) -> dict:
    """The knobs of a params document; a fleet key the file leaves out takes its default (``mode``)."""
    from llm_nar_ros.core.fleet_config import OPTIONAL_DEFAULTS

    return {key: doc[section]["ros__parameters"].get(key, OPTIONAL_DEFAULTS.get(key))
            for key, section in KNOBS.items()}


def node_executables() -> list[str]:
    """Every node of setup.py's console scripts (the CLI is not a node)."""
    text = (ROOT / "setup.py").read_text()
    return re.findall(r'"(\w+) = llm_nar_ros\.nodes\.\w+:main"', text)


def overlay(path: Path, sections: dict) -> Path:
    path.write_text(yaml.safe_dump({s: {"ros__parameters": p} for s, p in sections.items()}))
    return path


@dataclass
class Started:
    exe: str
    namespace: str
    proc: subprocess.Popen
    log: Path

    @property
    def fqn(self) -> str:
        return f"{self.namespace.rstrip('/')}/{self.exe}"

    def output(self) -> str:
        return self.log.read_text() if self.log.exists() else ""


@dataclass
class Graph:
    probe: object
    nodes: dict[str, Started]                  # fqn -> process
    descriptors: dict[str, dict]               # fqn -> {name: ParameterDescriptor}
    configs: dict[str, dict]                   # namespace -> config
    robots: list[str]
    launch: object                             # (exe, namespace, *ros_args) -> Started, stopped at the end


def start(exe: str, namespace: str, env: dict, tmp: Path, *args: str) -> Started:
    log = tmp / f"{namespace.strip('/') or 'root'}-{exe}.log"
    cmd = [str(ROOT / "scripts/bin/ros2"), "run", "llm_nar_ros", exe, "--ros-args", "--params-file", str(PARAMS),
           *args]
    if namespace != "/":
        cmd += ["-r", f"__ns:={namespace}"]
    with log.open("w") as out:
        proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT, cwd=tmp, start_new_session=True)
    return Started(exe, namespace, proc, log)


def stop(started: list[Started]) -> None:
    """SIGINT to every process group (each node stops cleanly on it), SIGKILL for what is left after 20 s."""
    for s in started:
        if s.proc.poll() is None:
            os.killpg(s.proc.pid, signal.SIGINT)
    deadline = time.monotonic() + 20
    for s in started:
        try:
            s.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            os.killpg(s.proc.pid, signal.SIGKILL)
            s.proc.wait()


def call(probe, srv_type, service: str, request, timeout: float):
    client = probe.node.create_client(srv_type, service)
    try:
        probe.spin_until(client.service_is_ready, timeout, f"the service {service}")
        return probe._call(client, request, timeout, service).result()
    finally:
        probe.node.destroy_client(client)


def describe(probe, fqn: str, timeout: float) -> dict:
    """Every parameter of ``fqn`` with its descriptor, through its list_parameters and describe_parameters."""
    from rcl_interfaces.srv import DescribeParameters, ListParameters

    names = list(call(probe, ListParameters, f"{fqn}/list_parameters", ListParameters.Request(), timeout).result.names)
    answer = call(probe, DescribeParameters, f"{fqn}/describe_parameters", DescribeParameters.Request(names=names),
                  timeout)
    return {d.name: d for d in answer.descriptors}


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("readme_tables")
    env = node_support.node_env(domain("tests-graph", DOMAIN_INDEX))
    doc = params_doc()
    plain = config_of(doc)
    rows = readme_topics()
    server = ChatServer()   # llm_prompter's backend (see LLM_BACKEND)
    quiet = overlay(tmp / "quiet.yaml", {**QUIET, "/**/llm_prompter": {**LLM_BACKEND, "base_url": server.url}})
    started: list[Started] = []
    configs = {"/": plain}

    def launch(exe: str, namespace: str, *args: str) -> Started:
        started.append(start(exe, namespace, env, tmp, *args))
        return started[-1]

    with pytest.MonkeyPatch.context() as mp:
        for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR"):
            mp.setenv(key, env[key])
        probe = node_support.Probe("readme_tables_probe")
        try:
            for exe in node_executables():
                if exe == "bag_play":        # no parameter services at all: test_bag_play_declares_nothing_live
                    continue
                if exe == "fleet_probe":     # it listens for probe_s only: test_fleet_probe_declares_nothing_live
                    continue
                extra = ["-p", f"output:={tmp / 'bag'}"] if exe == "bag_record" else []
                if exe == "task_manager":   # it serves lifelong fleets only (an episode's fleet stops it at start-up)
                    extra = ["-p", "mode:=lifelong"]
                launch(exe, "/", "--params-file", str(quiet), *extra)
            for name, changes in VARIANTS.items():
                config = {**plain, **changes}
                differ = [n for n, row in rows.items()
                          if any(expected_topics(row[side], config, ["r"], "/", side == "in")
                                 != expected_topics(row[side], plain, ["r"], "/", side == "in")
                                 for side in ("in", "out"))]
                if not differ:
                    continue
                namespace = f"/{name}"
                configs[namespace] = config
                sections = {}
                for key, value in changes.items():
                    sections.setdefault(KNOBS[key], {})[key] = value
                variant = overlay(tmp / f"{name}.yaml", sections)
                for exe in differ:
                    launch(exe, namespace, "--params-file", str(quiet), "--params-file", str(variant))
            descriptors = {}
            deadline = time.monotonic() + START_TIMEOUT_S
            for s in started:
                try:
                    descriptors[s.fqn] = describe(probe, s.fqn, max(5.0, deadline - time.monotonic()))
                except AssertionError as exc:
                    raise AssertionError(f"{s.fqn} (exit {s.proc.poll()}): {exc}\n{s.output()[-3000:]}") from None
            yield Graph(probe, {s.fqn: s for s in started}, descriptors, configs,
                        list(doc["/**"]["ros__parameters"]["robots"]), launch)
        finally:
            probe.close()
            stop(started)
            server.shutdown()


# -- live and read-only parameters --------------------------------------------------------------------------------

def writable(descriptors: dict) -> set[str]:
    return {n for n, d in descriptors.items() if not d.read_only} - ROS_OWN_WRITABLE


def test_the_live_table_names_every_node_executable():
    assert set(readme_live_parameters()) == set(node_executables())


def test_the_live_table_is_what_every_node_declares_writable(graph):
    """Over DDS: a node's parameters that DescribeParameters calls writable are exactly its README row, every
    other one is read_only (rclpy's use_sim_time aside)."""
    readme = readme_live_parameters()
    wrong = []
    for fqn, descriptors in graph.descriptors.items():   # the variants' nodes too
        code, row = writable(descriptors), readme.get(fqn.rsplit("/", 1)[-1], set())
        if code != row:
            wrong.append(f"{fqn}: writable, not in the README: {sorted(code - row)}; in the README, read-only or "
                         f"not declared: {sorted(row - code)}")
        assert ROS_OWN_PARAMETERS <= set(descriptors), fqn
    assert not wrong, "\n".join(wrong)


def test_bag_play_declares_nothing_live():
    """bag_play answers no parameter service (no executor runs): its descriptors, and the live set that
    common.live_parameters keeps, from a process of its own."""
    env = node_support.node_env(domain("tests-graph", DOMAIN_INDEX))
    code = ("import json, sys, rclpy\n"
            "from llm_nar_ros.nodes.bag_play import BagPlay\n"
            "from llm_nar_ros.nodes.common import live_parameters\n"
            "rclpy.init(args=sys.argv)\n"
            "node = BagPlay()\n"
            "names = sorted(node._parameters)\n"
            "print(json.dumps({'read_only': {n: d.read_only for n, d in zip(names, node.describe_parameters(names))},"
            " 'live': live_parameters(node)}))\n"
            "node.destroy_node()\n"
            "rclpy.shutdown()\n")
    proc = subprocess.run([sys.executable, "-c", code, "--ros-args", "-p", f"bag:={BAG}"], env=env, cwd="/",
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    found = json.loads(proc.stdout.strip().splitlines()[-1])
    assert {"bag", "rate", "topics"} <= set(found["read_only"])
    writable_here = {n for n, ro in found["read_only"].items() if not ro} - ROS_OWN_WRITABLE
    assert writable_here == set(found["live"]) == readme_live_parameters()["bag_play"]


# Minimums that another live parameter bounds: they go down, not up (kinematic_sim refuses delay_min_s above
# delay_max_s).
BOUNDED_ABOVE = {"delay_min_s"}


def another_value(descriptor, current, robots: list[str]):
    """A valid value of the parameter other than ``current``: halfway to the top of its range (to the bottom from
    the top). Longer timeouts, looser limits: nothing of the quiet graph trips on them."""
    from rcl_interfaces.msg import ParameterType

    kind = descriptor.type
    if kind == ParameterType.PARAMETER_BOOL:
        return not current
    if kind in (ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_INTEGER):
        ranges = descriptor.floating_point_range or descriptor.integer_range
        assert ranges, f"{descriptor.name}: a live number without a range"
        low, high = ranges[0].from_value, ranges[0].to_value
        if descriptor.name in BOUNDED_ABOVE:
            return round((low + current) / 2, 3)
        if kind == ParameterType.PARAMETER_INTEGER:
            return current + max(1, (high - current) // 2) if current < high else low
        return round(current + (high - current) / 2, 3) if current < high else round((low + current) / 2, 3)
    if kind == ParameterType.PARAMETER_STRING_ARRAY:
        return [robots[1]] if list(current) != [robots[1]] else [robots[0]]
    if kind == ParameterType.PARAMETER_DOUBLE_ARRAY:   # kinematic_sim's speed_factors: one factor for every robot
        return [0.5] if list(current) != [0.5] else [1.0]
    if kind == ParameterType.PARAMETER_STRING and descriptor.name == "hold_robot":   # kinematic_sim: a short hold
        return f"{robots[0]}:0.5" if current == "" else ""
    raise AssertionError(f"no other value known for a parameter of type {kind} ({descriptor.name})")


def applied(node: Started, name: str, old, new) -> bool:
    return f"{node.fqn}: parameter {name}: {old!r} -> {new!r}" in node.output()


def refuses_a_read_only_parameter(probe, fqn: str, descriptors: dict) -> None:
    """SetParameters on one read-only parameter of ours (to its own value) is refused as read-only."""
    ours = sorted(n for n, d in descriptors.items() if d.read_only and n not in ROS_OWN_PARAMETERS)
    assert ours, fqn
    (value,) = probe.get_parameters(fqn, ours[0])
    (result,) = probe.set_parameters(fqn, **{ours[0]: value})
    assert not result.successful and "read-only" in result.reason, (fqn, ours[0], result.reason)


def test_fleet_probe_declares_nothing_live(graph):
    """fleet_probe listens for probe_s (60 s at most) and exits: started here and read at once."""
    node = graph.launch("fleet_probe", "/", "-p", "names:=[no_node_is_named_so]", "-p", "probe_s:=60.0")
    descriptors = describe(graph.probe, node.fqn, 50.0)
    assert writable(descriptors) == readme_live_parameters()["fleet_probe"]
    assert ROS_OWN_PARAMETERS <= set(descriptors)
    refuses_a_read_only_parameter(graph.probe, node.fqn, descriptors)


@pytest.mark.parametrize("exe", sorted(set(readme_live_parameters()) - {"bag_play", "fleet_probe"}))
def test_every_live_parameter_applies_when_set_and_every_other_is_refused(graph, exe):
    """For each writable parameter: SetParameters to another valid value succeeds and the node logs
    "<node>: parameter <name>: <old> -> <new>" (its apply ran), then back to the old value the same way.
    One read-only parameter of ours is refused. (bag_play and fleet_probe: the tests above.)"""
    fqn = f"/{exe}"
    node, descriptors, probe = graph.nodes[fqn], graph.descriptors[fqn], graph.probe
    for name in sorted(writable(descriptors)):
        (old,) = probe.get_parameters(fqn, name)
        new = another_value(descriptors[name], old, graph.robots)
        for before, after in ((old, new), (new, old)):
            (result,) = probe.set_parameters(fqn, **{name: after})
            assert result.successful, f"{fqn} {name} := {after!r}: {result.reason}"
            try:
                probe.spin_until(lambda n=name, b=before, a=after: applied(node, n, b, a), 30,
                                 f"'{fqn}: parameter {name}: {before!r} -> {after!r}' in its log")
            except AssertionError as exc:
                raise AssertionError(f"{exc}; its log ends:\n{node.output()[-2000:]}") from None
    refuses_a_read_only_parameter(probe, fqn, descriptors)


def _declared_live_true() -> list[tuple[str, str, ast.Module]]:
    """(module, parameter, tree) for every ``declare(self, "<name>", ..., live=True)`` of the node modules."""
    found = []
    for path in sorted((ROOT / "llm_nar_ros" / "nodes").glob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        for call_node in ast.walk(tree):
            if (isinstance(call_node, ast.Call) and getattr(call_node.func, "id", "") == "declare"
                    and len(call_node.args) >= 2 and isinstance(call_node.args[1], ast.Constant)
                    and any(k.arg == "live" and isinstance(k.value, ast.Constant) and k.value.value is True
                            for k in call_node.keywords)):
                found.append((path.stem, call_node.args[1].value, tree))
    return found


def test_a_live_true_parameter_is_read_by_its_node():
    """``live=True`` sets the node's attribute of the parameter's name: some code of that node must read it
    (the set-and-log test above cannot see an attribute nothing reads)."""
    found = _declared_live_true()
    assert len(found) >= 5
    for module, name, tree in found:
        reads = [a for a in ast.walk(tree) if isinstance(a, ast.Attribute) and a.attr == name
                 and isinstance(a.ctx, ast.Load) and getattr(a.value, "id", "") == "self"]
        assert reads, f"nodes/{module}.py: live parameter {name!r} sets self.{name}, which nothing reads"


def test_mocap_dropouts_apply_at_once(graph):
    """The effect of two live parameters, where it is cheap to see: dropout_robots [limo2] with dropout_prob 1
    silences limo2's mocap pose and only it; back to the old values, limo2 comes back."""
    from geometry_msgs.msg import PoseStamped

    from llm_nar_ros.nodes.common import SENSOR_QOS

    probe, fqn = graph.probe, "/mocap"
    first, second = graph.robots[0], graph.robots[1]
    arrivals: list[str] = []
    for robot in (first, second):
        probe.node.create_subscription(PoseStamped, f"/mocap/{robot}/pose", lambda _m, r=robot: arrivals.append(r),
                                       SENSOR_QOS)
    probe.spin_until(lambda: second in arrivals and first in arrivals, 30, "mocap poses of both robots")
    old_prob, old_robots = probe.get_parameters(fqn, "dropout_prob", "dropout_robots")
    try:
        assert all(r.successful for r in probe.set_parameters(fqn, dropout_robots=[second], dropout_prob=1.0))
        mark = len(arrivals)
        # Poses already on their way when the answer came are let through: the first 20 of the other robot.
        probe.spin_until(lambda: arrivals[mark:].count(first) >= 120, 60, f"120 poses of {first}")
        after = arrivals[mark:]
        settled = [i for i, r in enumerate(after) if r == first][20]
        assert second not in after[settled:], f"{second} still published with dropout_prob 1"
    finally:
        probe.set_parameters(fqn, dropout_robots=list(old_robots), dropout_prob=old_prob)
    mark = len(arrivals)
    probe.spin_until(lambda: second in arrivals[mark:], 30, f"{second}'s poses back")


# -- the topic table ----------------------------------------------------------------------------------------------

def graph_topics(graph: Graph, fqn: str, side: str) -> set[str]:
    ns, name = fqn.rsplit("/", 1)
    read = (graph.probe.node.get_subscriber_names_and_types_by_node if side == "in"
            else graph.probe.node.get_publisher_names_and_types_by_node)
    return {t for t, _ in read(name, ns or "/")} - ROS_OWN_TOPICS


def test_the_topic_table_names_the_graph_nodes():
    graph_nodes = set(readme_topics())
    assert graph_nodes == set(node_executables()) - {"bag_record", "bag_play", "fleet_probe"}


def test_the_readme_says_every_node_publishes_heartbeats():
    text = README.read_text()
    section = text[text.index("## The node graph"):text.index("### Parameters: live and read-only")]
    assert f"every node of the table also publishes `{HEARTBEAT}`" in " ".join(section.split())


@pytest.mark.parametrize("exe", sorted(readme_topics()))
def test_every_topic_of_the_row_and_no_other(graph, exe):
    """The node's publishers and subscriptions in the graph are its row (in each configuration it ran in)."""
    row = readme_topics()[exe]
    ran = [(ns, config) for ns, config in graph.configs.items() if f"{ns.rstrip('/')}/{exe}" in graph.nodes]
    assert ran
    wrong = []
    for namespace, config in ran:
        fqn = f"{namespace.rstrip('/')}/{exe}"
        want = {side: expected_topics(row[side], config, graph.robots, namespace, side == "in")
                for side in ("in", "out")}
        want["out"].add(f"{namespace.rstrip('/')}/{HEARTBEAT}")
        # Discovery of a node's endpoints by the probe is asynchronous: wait for its row (bounded), then compare
        # (a row the node does not match is reported below, with what it has).
        try:
            graph.probe.spin_until(lambda w=want, f=fqn: all(w[s] <= graph_topics(graph, f, s) for s in w), 30,
                                   f"the topics of {fqn}")
        except AssertionError:
            pass
        for side in ("in", "out"):
            seen = graph_topics(graph, fqn, side)
            if seen != want[side]:
                wrong.append(f"{fqn} {side}: in the graph, not in the README: {sorted(seen - want[side])}; in the "
                             f"README, not in the graph: {sorted(want[side] - seen)}")
    assert not wrong, "\n".join(wrong)
