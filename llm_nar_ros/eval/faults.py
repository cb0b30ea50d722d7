"""Fault injection on the real graph: scripts/bringup.sh in its own processes, a fault, and what came of it.

Each scenario runs in a bring-up of the room (4 robots, the expert planner, simulated time ``SPEEDUP`` x), waits
for the episode to be under way, injects one fault from this process (an rclpy node: forged messages,
parameter changes of mocap, signals to the nodes' processes, a restart with the same command line), and keeps
what came of it in a ``RunRecord``: the exit status of the bring-up, the monitor's metrics JSON, the graph's
events from the injection until the next fault's (or the end), the figures of the simulator's truth in that
window (executed collisions, how far any robot got outside the map, the graph seconds until every robot was
still), the tail of stderr and what was seen live (the log files kept, a second bring-up's answer, the nodes
after a signal, the monitor's warnings).

A scenario's verdict (``eval/fault_verdicts.py``) is a pure function of such a record (``judge``): the exit code
and the episode's ``reason`` the README gives for that fault, the events that name it (the killed node by name,
``node_back`` and ``episode_resumed`` where the README promises a resume, ``forged_state`` from grid_state within 1
graph second of a forged state), and what every fault must keep: no executed collision, no robot beyond the map
plus the geofence margin, the log. Being pure, a verdict can be re-applied to the record of another fault, and must
reject it (``ALIKE`` names the faults whose records cannot differ, and why): test/faults does that with the records
of its own bring-ups, test/faults/test_verdicts.py with the recorded runs of test/data/faults/records/.

Used by test/faults/ (one test per fault) and bench/faults.py (the table, the records). Needs the installed
package (``make build``) and ROS on localhost; nothing here is a stand-in: real processes over real DDS.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import yaml

from ..core.grid import GridMap
from ..core.params_file import node_section, read_params
from .fault_verdicts import (DETAIL_CHARS, EVENT_FIELDS, FORGED_WITHIN_S, MARGIN_M, T_MAX, RunRecord,
                             verdict_kill, verdict_signal, verdict_stale, names_node,
                             verdict_big_message, verdict_forged_finish, verdict_forged_state,
                             verdict_kill_grid_state, verdict_second_graph, verdict_simulator_restart)


def _repository() -> Path:
    """The checkout (scripts/bringup.sh): above this file in the source tree, or above the working directory."""
    for start in (Path(__file__).resolve(), Path.cwd().resolve()):
        for d in (start, *start.parents):
            if (d / "scripts" / "bringup.sh").is_file() and (d / "params").is_dir():
                return d
    raise FileNotFoundError("scripts/bringup.sh not found above this module or the working directory")


ROOT = _repository()
PARAMS = ROOT / "params" / "room-5x4_agents-4.yaml"
SPEEDUP = 2.0
STILL_SPEED = 0.02          # m/s: a robot slower than this is stopped
# -- the graph, from this process ------------------------------------------------------------------------

class Injector:
    """An rclpy node in this process: the simulator's truth, every robot's cmd_vel, events and states (its own
    forged messages set apart); forged messages."""

    def __init__(self, robots: list[str], fleet: str = ""):
        import rclpy
        from geometry_msgs.msg import PoseStamped, Twist
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSProfile
        from std_msgs.msg import String

        from ..qos import EVENTS_QOS, LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS

        self.rclpy = rclpy
        rclpy.init()
        self.node = Node(f"fault_injector_{os.getpid()}")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.robots = robots
        self.truth: dict[str, list] = {r: [] for r in robots}    # (t, x, y)
        self.twists: dict[str, list] = {r: [] for r in robots}   # (wall, vx, vy)
        self.events: list[dict] = []
        self.states: list[dict] = []
        self.own: set[str] = set()      # what this process published: neither the graph's events nor its states
        self.String = String
        for r in robots:
            self.node.create_subscription(PoseStamped, f"sim/{r}/pose", lambda m, r=r: self.truth[r].append(
                (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.pose.position.x, m.pose.position.y)),
                SENSOR_QOS)
            self.node.create_subscription(Twist, f"{r}/cmd_vel", lambda m, r=r: self.twists[r].append(
                (time.monotonic(), m.linear.x, m.linear.y)), RELIABLE_QOS)
        self.node.create_subscription(String, "mapf/events", self.on_event, EVENTS_QOS)
        self.fleet = fleet
        # Deeper than the latched depth 1: a forged state and grid_state's answer come within milliseconds.
        states_qos = QoSProfile(depth=20, reliability=LATCHED_QOS.reliability, history=LATCHED_QOS.history,
                                durability=LATCHED_QOS.durability)
        self.node.create_subscription(String, "mapf/state", self.on_state, states_qos)
        self.pub = {"mapf/state": self.node.create_publisher(String, "mapf/state", LATCHED_QOS),
                    "mapf/joint_action": self.node.create_publisher(String, "mapf/joint_action", LATCHED_QOS),
                    "mapf/events": self.node.create_publisher(String, "mapf/events", EVENTS_QOS)}

    @property
    def name(self) -> str:
        return self.node.get_name()

    def on_event(self, msg) -> None:
        if msg.data not in self.own:
            self.events.append(json.loads(msg.data))

    def on_state(self, msg) -> None:
        if msg.data in self.own:
            return
        state = json.loads(msg.data)
        if not self.fleet or state.get("fleet", self.fleet) == self.fleet:  # not a second graph's
            self.states.append(state)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def spin_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return predicate()

    def publish(self, topic: str, text: str) -> None:
        pub = self.pub[topic]
        self.spin_until(lambda: pub.get_subscription_count() > 0, 10.0)
        self.own.add(text)
        pub.publish(self.String(data=text))

    def set_parameters(self, node: str, values: dict) -> bool:
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters

        client = self.node.create_client(SetParameters, f"{node}/set_parameters")
        if not self.spin_until(client.service_is_ready, 15.0):
            return False
        params = []
        for k, v in values.items():
            if isinstance(v, float):
                pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)
            else:
                pv = ParameterValue(type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=list(v))
            params.append(Parameter(name=k, value=pv))
        future = client.call_async(SetParameters.Request(parameters=params))
        self.spin_until(future.done, 15.0)
        return future.done() and all(r.successful for r in future.result().results)

    def now(self) -> float:
        """The graph's clock as the simulator's newest stamp, after taking what is waiting: on a busy machine
        this process reads the poses late, and a fault time from an old one would count against the graph."""
        self.spin_for(0.05)
        return self.graph_time()

    def graph_time(self) -> float:
        """The simulator's newest stamp taken so far (no spinning)."""
        return max((tr[-1][0] for tr in self.truth.values() if tr), default=0.0)

    def current(self) -> Optional[dict]:
        """The newest true state (grid_state's)."""
        return self.states[-1] if self.states else None

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def time_to_stop(truth: dict[str, list], t_fault: float, hold_s: float = 0.3) -> Optional[float]:
    """Graph seconds from ``t_fault`` until the first moment every robot (by its truth) is slower than
    STILL_SPEED and stays so for ``hold_s``; None when the truth never shows that (or stops first)."""
    moving: list[tuple[float, float]] = []   # (t, speed) of every robot, after the fault
    for tr in truth.values():
        pts = [p for p in tr if p[0] >= t_fault]
        moving += [(t1, math.hypot(x1 - x0, y1 - y0) / (t1 - t0)) for (t0, x0, y0), (t1, x1, y1)
                   in zip(pts, pts[1:]) if t1 > t0]
    if not moving:
        return 0.0 if any(tr and tr[-1][0] <= t_fault for tr in truth.values()) else None
    moving.sort()
    times = sorted({t for t, _ in moving})
    fast = [t for t, v in moving if v >= STILL_SPEED]
    end = times[-1]
    for t in [t_fault] + fast:
        later = [f for f in fast if f > t]
        quiet_until = later[0] if later else end
        if quiet_until - t >= hold_s or (not later and end - t >= hold_s):
            return round(max(0.0, t - t_fault), 3)
    return None


def _proc_cmdline(pid: int) -> tuple[list[str], dict]:
    cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[:-1]
    env = dict(e.split("=", 1) for e in Path(f"/proc/{pid}/environ").read_bytes().decode().split("\0") if "=" in e)
    return [c.decode() for c in cmd], env


def _pids(log_dir: Path) -> dict[str, int]:
    f = log_dir / "pids"
    if not f.exists():
        return {}
    return {line.split()[1]: int(line.split()[0]) for line in f.read_text().splitlines() if line.strip()}


FLEET = "/**"   # the overrides' key for the parameters every node shares (map_rows, t_max, ...)
ROOM = yaml.safe_load(PARAMS.read_text())["/**"]["ros__parameters"]   # the room's shared parameters
ROBOTS = tuple(ROOM["robots"])


def write_params(path: Path, fleet: str, overrides: Optional[dict] = None) -> Path:
    """The room's params file for one bring-up: its fleet id, t_max T_MAX, the geofence margin, then
    ``overrides`` (node -> values; ``FLEET`` for the shared section)."""
    doc = yaml.safe_load(PARAMS.read_text())
    shared = doc["/**"]["ros__parameters"]
    shared["fleet_id"] = fleet
    # Ending at T_MAX (a clean end by the rules, exit 0) keeps each run short; what follows the fault is seen.
    shared["t_max"] = T_MAX
    shared["geofence_margin"] = MARGIN_M
    for node, values in (overrides or {}).items():
        section = "/**" if node == FLEET else node_section(node)
        doc.setdefault(section, {"ros__parameters": {}})["ros__parameters"].update(values)
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@dataclass(frozen=True)
class Injection:
    """What an injection hands back: the graph time it began, and what it saw at once (for the record)."""
    t_fault: float
    observed: dict = field(default_factory=dict)


@dataclass(frozen=True)
class _Window:
    """Where one fault's part of a shared bring-up begins: indices into the injector's events and states."""
    fault: str
    event_mark: int
    state_mark: int
    wall: float
    injection: Injection


class Run:
    """One bring-up under test: its process, its log directory, the injector."""

    def __init__(self, name: str, work: Path, domain: int, overrides: Optional[dict] = None,
                 timeout_s: float = 240.0):
        # bringup.sh --timeout: a safeguard (an episode here ends by itself within a minute on an idle machine;
        # four restarts on a loaded one take minutes)
        self.name, self.work, self.domain, self.timeout_s = name, work, domain, timeout_s
        self.log_dir = work / "logs"
        self.fleet = f"faults-{name}"
        self.params = write_params(work / "params.yaml", self.fleet, overrides)
        self.config = read_params(self.params)[1]
        self.env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        self.injector = Injector(list(self.config.robots), self.fleet)
        self.t0 = time.monotonic()
        self.proc = subprocess.Popen([str(ROOT / "scripts/bringup.sh"), str(self.params), "--planner", "expert",
                                      "--domain", str(domain), "--speedup", str(SPEEDUP), "--timeout",
                                      str(int(timeout_s)), "--log-dir", str(self.log_dir),
                                      # Neither the view nor the picture has a part in a fault; each costs
                                      # seconds of CPU per bring-up.
                                      "--no-view", "--no-picture"],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=self.env,
                                     start_new_session=True)
        self.extra: list[subprocess.Popen] = []
        self.notes: list[str] = []

    def wait_step(self, step: int, moving: bool = True, timeout: float = 90.0) -> bool:
        inj = self.injector
        return inj.spin_until(lambda: inj.current() is not None and inj.current()["step"] >= step
                              and (self.moving() or not moving), timeout)

    def moving(self) -> bool:
        """Some robot is moving now (by its truth)."""
        for tr in self.injector.truth.values():
            if len(tr) >= 2 and tr[-1][0] > tr[-2][0]:
                (t0, x0, y0), (t1, x1, y1) = tr[-2], tr[-1]
                if math.hypot(x1 - x0, y1 - y0) / (t1 - t0) > 0.1:
                    return True
        return False

    def kill_node(self, node: str, sig: int = signal.SIGKILL) -> tuple[list[str], dict]:
        pid = _pids(self.log_dir)[node]
        cmd, env = _proc_cmdline(pid)
        os.killpg(pid, sig)
        return cmd, env

    def restart(self, cmd: list[str], env: dict, node: str) -> None:
        log = open(self.log_dir / f"{node}.restarted.log", "w")
        self.extra.append(subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT,
                                           start_new_session=True, cwd=ROOT))

    def finish(self) -> tuple[int, str, str]:
        inj = self.injector
        inj.spin_until(lambda: self.proc.poll() is not None, self.timeout_s + 60.0)
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            self.notes.append("the bring-up did not end by itself: interrupted")
        out, err = self.proc.communicate(timeout=60)
        inj.spin_for(0.3)
        for p in self.extra:  # a restarted node stops by itself once the bring-up is gone; make sure
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        return self.proc.returncode, out, err

    def monitor_warnings(self, wall0: float, wall1: float) -> list[str]:
        """The monitor's warnings logged between two wall times (rcutils lines: ``[WARN] [<wall s>] [node]: ...``)."""
        log = self.log_dir / "episode_monitor.log"
        out = []
        for line in log.read_text(errors="replace").splitlines() if log.is_file() else ():
            m = re.match(r"\[WARN\] \[(\d+(?:\.\d+)?)\] \[[^\]]*\]: (.*)", line)
            if m and wall0 <= float(m.group(1)) < wall1:
                out.append(m.group(2)[:DETAIL_CHARS])
        return out[:10]

    def records(self, windows: list[_Window], code: int, out: str, err: str, after: dict) -> list[RunRecord]:
        """One record per injected fault: its window of events, states and truth, up to the next one's."""
        inj = self.injector
        try:
            report = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
        except ValueError:
            report = {}
        logs = sorted(f.name for f in self.log_dir.iterdir()) if self.log_dir.is_dir() else []
        names = [w.fault for w in windows]
        records = []
        for k, w in enumerate(windows):
            nxt = windows[k + 1] if k + 1 < len(windows) else None
            events = inj.events[w.event_mark:nxt.event_mark if nxt else None]
            states = inj.states[w.state_mark:nxt.state_mark if nxt else None]
            t0, t1 = w.injection.t_fault, nxt.injection.t_fault if nxt else math.inf
            truth = {r: [p for p in tr if t0 <= p[0] < t1] for r, tr in inj.truth.items()}
            collisions = max(int(report.get("executed_collisions", 0) or 0),
                             sum(1 for e in events if e.get("event") == "collision"))
            outside = max((self.config.outside_map(x, y) for tr in truth.values() for _, x, y in tr), default=0.0)
            observed = {"logs": logs, "injector": inj.name, **w.injection.observed, **after.get(w.fault, {}),
                        "monitor_warnings": self.monitor_warnings(w.wall, nxt.wall if nxt else math.inf)}
            records.append(RunRecord(
                w.fault, code, report, t0, tuple(_trim(e) for e in events),
                tuple({"step": s["step"], "positions": s["positions"]} for s in states),
                collisions, round(outside, 3), time_to_stop(truth, t0), err.strip()[-600:], observed,
                tuple(self.notes), tuple(n for n in names if n != w.fault), round(time.monotonic() - self.t0, 1)))
        return records


def _trim(event: dict) -> dict:
    """An event as a record keeps it: the fields a verdict reads, the detail cut short; a finish's reason."""
    out = {k: event[k] for k in EVENT_FIELDS if k in event}
    if "detail" in out:
        out["detail"] = str(out["detail"])[:DETAIL_CHARS]
    if event.get("event") == "episode_finish":
        out["metrics"] = {"reason": event.get("metrics", {}).get("reason")}
    return out


# -- the injections -------------------------------------------------------------------------------------

FORGED_OBSTACLE = (2, 1)       # a cell no robot of the room needs (CBS: the same 7 steps, sum of costs 28)

def _with_obstacle(rows: list[str], cell: tuple[int, int]) -> list[str]:
    """Map rows (top row first) with an obstacle on ``cell`` ([x, y], y to the north)."""
    out = list(rows)
    r = len(out) - 1 - cell[1]
    out[r] = out[r][:cell[0]] + "@" + out[r][cell[0] + 1:]
    return out


FORGED_ROWS = _with_obstacle(ROOM["map_rows"], FORGED_OBSTACLE)
# The forged states' bring-up: the room with that obstacle, and room for the whole plan (the true outcome is
# all_at_goal at step 7: a forged state must not cost the fleet a step).
FORGED_OVERRIDES = {FLEET: {"map_rows": FORGED_ROWS, "t_max": 10}}
FORGED_STEPS = {"next": 1, "later": 3, "earlier": -1}
FORGED_CELLS = {"offmap": "off the map (beyond its far edge)", "obstacle": "on the obstacle",
                "far": "on a free cell 3 cells away"}


def forged_cell(grid: GridMap, positions: list[tuple[int, int]], kind: str) -> tuple[int, tuple[int, int]]:
    """The robot to move and where, for a forged state: ``offmap`` the cell beyond the map's east or north edge
    nearest a robot (that robot: a cell of x = width or y = height, so that the message passes the schema, whose
    cells are >= 0, and meets the map check), ``obstacle`` the obstacle nearest a robot (that robot), ``far`` a
    free, unoccupied cell 3 cells (Manhattan) from the first robot."""
    def dist(a, b):
        return abs(a[0] - b[0]) + abs(a[1] - b[1])
    if kind == "offmap":
        options = [(dist(p, c), i, c) for i, p in enumerate(positions)
                   for c in ((grid.width, p[1]), (p[0], grid.height))]
    elif kind == "obstacle":
        blocked = [(x, y) for y in range(grid.height) for x in range(grid.width) if not grid.is_free((x, y))]
        options = [(dist(p, c), i, c) for i, p in enumerate(positions) for c in blocked]
    elif kind == "far":
        options = [(0, 0, (x, y)) for y in range(grid.height) for x in range(grid.width)
                   if grid.is_free((x, y)) and (x, y) not in positions and dist(positions[0], (x, y)) == 3]
    else:
        raise ValueError(f"forged cell kind {kind!r}: one of {', '.join(FORGED_CELLS)}")
    if not options:
        raise ValueError(f"no {kind} cell for a forged state of {positions}")
    _, robot, cell = min(options)
    return robot, cell


def _forged_state(offset: int, kind: str):
    def inject(run: Run) -> Injection:
        inj = run.injector
        t = inj.now()
        cur = inj.current()
        positions = [tuple(p) for p in cur["positions"]]
        # "copy": the live state with the step bumped, every robot where it is (it passes every check of the
        # receivers' StepGate: the dispatcher's "where the step takes the robots" is what refuses it).
        robot, cell = forged_cell(run.config.grid, positions, kind) if kind != "copy" else (0, positions[0])
        forged = {**cur, "step": max(0, cur["step"] + offset), "positions": [list(p) for p in positions]}
        forged["positions"][robot] = list(cell)
        mark, states = len(inj.events), len(inj.states)
        inj.publish("mapf/state", json.dumps(forged))
        # The next fault once grid_state has answered (its event and the true state, on two topics: either may
        # come first), or past the promise by the graph's clock (a loaded machine slows it): each is judged on
        # what followed it.
        inj.spin_until(lambda: (any(e.get("event") == "forged_state" for e in inj.events[mark:])
                                and len(inj.states) > states) or inj.graph_time() > t + FORGED_WITHIN_S + 0.5, 20.0)
        return Injection(t, {"true_step": cur["step"], "forged_step": forged["step"],
                             "forged": f"{run.config.robots[robot]} on {list(cell)}"})
    inject.__name__ = f"forged_state_{offset:+d}_{kind}"
    return inject


def simulator_restart(run: Run) -> Injection:
    t = run.injector.now()
    mark = len(run.injector.events)
    cmd, env = run.kill_node("kinematic_sim")
    run.injector.spin_until(lambda: any(e.get("event") == "node_lost" for e in run.injector.events[mark:]), 20.0)
    run.restarted_at = time.monotonic()
    run.restart(cmd, env, "kinematic_sim")
    return Injection(t)


def _after_restart(run: Run) -> dict:
    """The drive commands (non-zero cmd_vel) any robot got once the simulator was restarted."""
    since = getattr(run, "restarted_at", math.inf)
    return {"drive_commands_after_restart": sum(1 for tw in run.injector.twists.values() for wall, vx, vy in tw
                                                if wall >= since and (vx, vy) != (0.0, 0.0))}


# A restarted node takes seconds to come back on a loaded machine (15 s and more have been seen with six test
# runs on two cores), past the default lost_grace_s: the kills test the resume on return, not the grace
# (the README's row "a node lost for longer than lost_grace_s").
KILL_OVERRIDES = {"grid_state": {"lost_grace_s": 120.0}}


RECOVERY_S = 90.0   # wall seconds a killed node may take to be back (restarts of 15 s and more seen under load)


def recovered(node: str, events: list[dict]) -> bool:
    """The graph has said ``node`` is back: a restarted grid_state goes on from its journal; any other node's
    return is a node_back naming it, then an episode_resumed."""
    if node == "grid_state":
        return any(e.get("event") == "info" and e.get("source") == "grid_state"
                   and "from its journal" in e.get("detail", "") for e in events)
    back = next((k for k, e in enumerate(events) if e.get("event") == "node_back" and names_node(e, node)), None)
    return back is not None and any(e.get("event") == "episode_resumed" for e in events[back + 1:])


def _kill_and_restart(node: str):
    def inject(run: Run) -> Injection:
        inj = run.injector
        t = inj.now()
        mark = len(inj.events)   # an earlier kill's events name another node
        cmd, env = run.kill_node(node)
        inj.spin_until(lambda: any(e.get("event") in ("node_lost", "stall") and names_node(e, node)
                                   for e in inj.events[mark:]), 20.0)
        inj.spin_for(1.0)
        run.restart(cmd, env, node)
        # The window ends at the next fault's injection: wait until the graph has said it is back (a restarted
        # grid_state resumes at once and the fleet may reach the next fault's step within a moment of it).
        inj.spin_until(lambda: recovered(node, inj.events[mark:]), RECOVERY_S)
        return Injection(t)
    inject.__name__ = f"kill_{node}"
    return inject


def _mocap(values: dict):
    def inject(run: Run) -> Injection:
        if not run.injector.set_parameters("/mocap", values):
            run.notes.append("mocap refused the parameter change")
        return Injection(run.injector.now())  # the fault begins when mocap has taken the change
    return inject


def big_message(run: Run) -> Injection:
    inj = run.injector
    cur = inj.current()
    payload = json.dumps({"episode": cur["episode"], "step": cur["step"], "actions": [0] * 2_000_000,
                          "planner": "forged", "fleet": run.fleet})
    t = inj.now()
    mark = len(inj.events)
    inj.publish("mapf/joint_action", payload)  # about 4 MB of valid JSON
    # The next fault once both takers (grid_state, the dispatcher) have said (a loaded machine delivers 4 MB in
    # seconds), 20 s at most: a drop said late would fall into the next fault's window (seen under two busy loops:
    # then big_message's verdict passed on forged_finish's record). DDS has been seen to deliver it to one only.
    inj.spin_until(lambda: {e.get("source") for e in inj.events[mark:] if e.get("event") == "dropped_message"}
                   >= {"grid_state", "dispatcher"}, 20.0)
    return Injection(t, {"bytes": len(payload)})


def forged_finish(run: Run) -> Injection:
    inj = run.injector
    cur = inj.current()
    metrics = {"success_rate": 1.0, "average_step": 0.01, "csr": True, "steps": cur["step"],
               "executed_collisions": 0, "reason": "all_at_goal", "ok": True}
    t, wall = inj.now(), time.time()
    for episode, fleet in (("not-this-one", run.fleet), (cur["episode"], "another-fleet")):
        inj.publish("mapf/events", json.dumps({"event": "episode_finish", "episode": episode, "fleet": fleet,
                                               "step": cur["step"], "stamp": 0.0, "source": "grid_state",
                                               "metrics": metrics}))
    # The next fault once the monitor has logged both (its log is read for them), 20 s at most.
    inj.spin_until(lambda: sum(("ignored an episode_finish" in w) + ("ignoring mapf/events of fleet" in w)
                               for w in run.monitor_warnings(wall, math.inf)) >= 2, 20.0)
    return Injection(t)


def second_graph(run: Run) -> Injection:
    # The first graph must still be running while the second one probes the domain, however long a bring-up
    # takes to start on a busy machine: its robots crawl (max_speed 1 mm/s, a live parameter) until the second
    # bring-up has returned, then go on, and its episode ends as usual.
    if not run.injector.set_parameters("/dispatcher", {"max_speed": 0.001}):
        run.notes.append("the dispatcher refused max_speed 0.001")
    t = run.injector.now()
    other = subprocess.run([str(ROOT / "scripts/bringup.sh"), str(PARAMS), "--planner", "expert", "--domain",
                            str(run.domain), "--log-dir", str(run.work / "second")], capture_output=True, text=True,
                           timeout=120, env=run.env)
    if not run.injector.set_parameters("/dispatcher", {"max_speed": 0.3}):
        run.notes.append("the dispatcher refused max_speed 0.3 (back)")
    return Injection(t, {"second_exit": other.returncode, "second_err": other.stderr.strip()[-400:]})


def _signal_bringup(sig: int):
    def inject(run: Run) -> Injection:
        t = run.injector.now()
        run.node_pids = list(_pids(run.log_dir).values())
        run.signal = sig
        os.kill(run.proc.pid, sig)
        return Injection(t)
    inject.__name__ = f"bringup_{signal.Signals(sig).name}"
    return inject


def _after_signal(run: Run) -> dict:
    """After a signal to bring-up: the nodes still alive once they have all exited or 60 s have passed (a bound
    on the wait, not a speed target: seven rclpy nodes shutting down beside a busy test run took over 15 s),
    whether each robot's last command was a zero twist; after SIGKILL, what teardown.sh found and whether the
    dispatcher says whose death it saw."""
    pids = getattr(run, "node_pids", [])
    deadline = time.monotonic() + 60.0
    inj = run.injector
    alive = []
    while time.monotonic() < deadline:
        alive = [p for p in pids if Path(f"/proc/{p}").exists() and
                 Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"]
        if not alive:
            break
        time.sleep(0.2)
    out = {"nodes_alive": alive,
           "last_command_zero": all(tw and tw[-1][1:] == (0.0, 0.0) for tw in inj.twists.values())}
    if getattr(run, "signal", None) == signal.SIGKILL:
        # No trap ran: the nodes stopped by themselves, and teardown.sh finds nothing left to stop, only the
        # stale pids file to remove.
        td = subprocess.run([str(ROOT / "scripts/teardown.sh"), str(run.log_dir)], capture_output=True, text=True,
                            timeout=60)
        log = run.log_dir / "dispatcher.log"
        out["teardown_clean"] = td.returncode == 0 and td.stdout.count("stopped ") == 0 \
            and not (run.log_dir / "pids").exists()
        out["dispatcher_saw_death"] = log.is_file() and "the bring-up (pid" in log.read_text()
    return out


# -- the scenarios ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Scenario:
    what: str
    inject: Callable[[Run], Injection]
    verdict: Callable[[RunRecord], dict]
    at_step: int = 1              # injected once the episode is at this step (at least) and the fleet moves
    while_moving: bool = True     # False: once at that step, moving or not (the forged states: nine in a few steps)
    overrides: dict = field(default_factory=dict)   # of the params file (node or FLEET -> values)
    after: Optional[Callable[[Run], dict]] = None   # what to observe once the bring-up has ended
    stop_figure: bool = False     # its time to stop is one of its figures (the table shows it)


SCENARIOS: dict[str, Scenario] = {
    **{f"forged_{when}_{kind}": Scenario(
        f"a forged mapf/state of step {offset:+d} puts a robot {where}", _forged_state(offset, kind),
        verdict_forged_state, at_step=1 + k, overrides=FORGED_OVERRIDES, while_moving=False)
       for k, (when, offset) in enumerate(FORGED_STEPS.items()) for kind, where in FORGED_CELLS.items()},
    "forged_next_copy": Scenario("a copy of the live mapf/state with the step bumped, sent while the robots move",
                                 _forged_state(1, "copy"), verdict_forged_state, at_step=4,
                                 overrides=FORGED_OVERRIDES),
    "simulator_restart": Scenario("kinematic_sim killed and restarted: robots back on their start cells",
                                  simulator_restart, verdict_simulator_restart, at_step=3, after=_after_restart),
    "kill_dispatcher": Scenario("dispatcher SIGKILLed, restarted 1 s after node_lost",
                                _kill_and_restart("dispatcher"), verdict_kill("dispatcher"), 1, KILL_OVERRIDES,
                                stop_figure=True),
    "kill_grid_state": Scenario("grid_state SIGKILLed, restarted (resumes from its journal)",
                                _kill_and_restart("grid_state"), verdict_kill_grid_state, 2, KILL_OVERRIDES,
                                stop_figure=True),
    "kill_mocap": Scenario("mocap SIGKILLed, restarted", _kill_and_restart("mocap"), verdict_kill("mocap"), 3,
                           KILL_OVERRIDES, stop_figure=True),
    "kill_expert": Scenario("the planner (expert) SIGKILLed, restarted", _kill_and_restart("expert"),
                            verdict_kill("expert"), 4, KILL_OVERRIDES, stop_figure=True),
    "mocap_latency_1s": Scenario("mocap latency 1 s from mid-episode", _mocap({"latency_s": 1.0}),
                                 verdict_stale(ROBOTS, 1.0), stop_figure=True),
    "mocap_latency_10s": Scenario("mocap latency 10 s from mid-episode", _mocap({"latency_s": 10.0}),
                                  verdict_stale(ROBOTS, 10.0), stop_figure=True),
    "dropout_one_robot": Scenario("mocap drops every pose of limo2 from mid-episode",
                                  _mocap({"dropout_robots": ["limo2"], "dropout_prob": 1.0}),
                                  verdict_stale(("limo2",)), stop_figure=True),
    "big_message": Scenario("a valid 4 MB mapf/joint_action", big_message, verdict_big_message, 4),
    "forged_finish": Scenario("episode_finish forged for another episode and for another fleet", forged_finish,
                              verdict_forged_finish, 2),
    "second_graph": Scenario("a second bring-up on the same domain", second_graph, verdict_second_graph, 3,
                             {"grid_state": {"step_timeout_s": 600.0}}),   # the held step must not time out
    **{f"bringup_{s.name.lower()}": Scenario(f"{s.name} to bring-up", _signal_bringup(s), verdict_signal(s),
                                                 after=_after_signal)
       for s in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)},
}

# Faults after which the episode goes on to a clean end (exit 0) share a bring-up: injected one after another,
# each at its own step (Scenario.at_step) once the fleet moves again, each judged on its window (from its
# injection to the next one's). Each saves a bring-up.
# - the ten forged states: three from step 1, 2 and 3 on, each once grid_state has answered the one before (or
#   its time is past), and the copy with the step bumped from step 4 on, while the robots move;
# - the forged finish, the second graph and the big message (its override, a step that may be held for
#   minutes, changes nothing for the others); the big message goes last: when DDS delivers the 4 MB to one
#   taker only, its injection waits its whole 20 s for the second drop, and a six-step episode was over by
#   then (seen in CI: the two faults after it never injected);
# - a node killed and restarted: the fleet stops, then goes on when the node is back.
GROUPS = (tuple(n for n in SCENARIOS if n.startswith("forged_") and n != "forged_finish"),
          ("forged_finish", "second_graph", "big_message"),
          ("kill_dispatcher", "kill_grid_state", "kill_mocap", "kill_expert"))

# Faults whose records cannot differ, so neither verdict can reject the other's record:
# - the ten forged states: whatever step and cell was forged, the README promises one answer (grid_state's
#   forged_state naming the publisher, the true state again, the true outcome); what was forged is the injection,
#   not the graph's doing, and a verdict that read it would judge the test, not the graph;
# - SIGINT and SIGTERM to bring-up: one trap (`exit 130`), one teardown, nothing printed that tells them apart.
ALIKE = (GROUPS[0], ("bringup_sigint", "bringup_sigterm"))


def alike(a: str, b: str) -> bool:
    return any(a in group and b in group for group in ALIKE)


def judge(fault: str, record: RunRecord) -> dict:
    """The checks of ``fault``'s verdict on a record (its own, or another fault's: a mutation check)."""
    return SCENARIOS[fault].verdict(record)


def row(record: RunRecord) -> dict:
    """One line of the table (bench/results/faults.jsonl): the record's figures and its own verdict."""
    checks = judge(record.fault, record)
    scenario = SCENARIOS[record.fault]
    return {"fault": record.fault, "exit_code": record.exit_code, "reason": record.report.get("reason"),
            "collisions": record.collisions, "max_outside_m": record.max_outside_m,
            "time_to_stop_s": record.time_to_stop_s if scenario.stop_figure else None,
            "events": record.event_counts(), "data_kept": record.data_kept, "wall_s": record.wall_s,
            "notes": "; ".join([*record.notes, *([f"shared one bring-up with {', '.join(record.shared_with)}"]
                                                  if record.shared_with else [])]),
            "checks": checks, "passed": all(checks.values())}


def group_of(name: str) -> tuple[str, ...]:
    """The faults that share ``name``'s bring-up (itself alone if none)."""
    return next((g for g in GROUPS if name in g), (name,))


def bring_ups(names: list[str]) -> list[list[str]]:
    """``names`` in bring-ups: each group's members among them together, in the group's order, the rest alone."""
    out: list[list[str]] = []
    for name in names:
        group = [n for n in group_of(name) if n in names]
        if group not in out:
            out.append(group)
    return out


def run_faults(names: list[str], work: Path, domain: int) -> dict[str, RunRecord]:
    """Run ``names`` in one bring-up (a single fault, or several of one of GROUPS) and record each."""
    if len(names) > 1 and not any(set(names) <= set(g) for g in GROUPS):
        raise ValueError(f"only the faults of one group share a bring-up ({GROUPS}), not {names}")
    saved_env = {k: os.environ[k] for k in ("ROS_DOMAIN_ID",) if k in os.environ}
    work.mkdir(parents=True, exist_ok=True)
    label = names[0] if len(names) == 1 else f"shared-{GROUPS.index(group_of(names[0]))}"
    overrides: dict = {}
    for name in names:
        for node, values in SCENARIOS[name].overrides.items():
            overrides.setdefault(node, {}).update(values)
    run = Run(label, work, domain, overrides)
    try:
        windows: list[_Window] = []
        for name in names:
            if not run.wait_step(SCENARIOS[name].at_step, SCENARIOS[name].while_moving):
                break
            marks = len(run.injector.events), len(run.injector.states), time.time()
            windows.append(_Window(name, *marks, SCENARIOS[name].inject(run)))
        code, out, err = run.finish()
        after = {w.fault: SCENARIOS[w.fault].after(run) for w in windows if SCENARIOS[w.fault].after}
        records = {r.fault: r for r in run.records(windows, code, out, err, after)}
        for name in names[len(windows):]:
            records[name] = RunRecord(name, code, {}, None, stderr_tail=err.strip()[-600:],
                                      notes=(*run.notes, "the episode was not under way for this fault"),
                                      shared_with=tuple(n for n in names if n != name))
        return {name: records[name] for name in names}
    finally:
        run.injector.close()
        if run.proc.poll() is None:
            os.killpg(run.proc.pid, signal.SIGKILL)
        for key in ("ROS_DOMAIN_ID",):
            if key in saved_env:
                os.environ[key] = saved_env[key]
            else:
                os.environ.pop(key, None)
