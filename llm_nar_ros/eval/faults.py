"""Fault injection on the real graph: scripts/bringup.sh in its own processes, a fault, and what came of it.

Each scenario runs one bring-up of the room (4 robots, the expert planner, simulated time ``SPEEDUP`` x), waits
for the episode to be under way, injects one fault from this process (an rclpy node: forged messages,
parameter changes of mocap, signals to the nodes' processes, a restart with the same command line), and
measures from the simulator's truth and the graph's own records (the monitor's JSON, events.jsonl, the
journal): executed collisions, how far any robot got outside the map, the time (graph clock) from the fault
until every robot was still, the events raised, the exit status of the bring-up, whether the log was kept.

Used by test/faults/ (one test per fault) and bench/faults.py (the table). Needs the installed package
(``make build``) and ROS on localhost; nothing here is a stand-in: real processes over real DDS.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Optional

import yaml

from ..core.params_file import node_section, read_params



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
MARGIN_M = 0.3              # the geofence margin used here (half the room's 0.6 m cells)


@dataclass
class FaultResult:
    fault: str
    exit_code: int
    expected_exit: tuple
    collisions: int
    max_outside_m: float
    time_to_stop_s: Optional[float]      # graph seconds from the fault until every robot was still (None: n/a)
    events: dict
    named: bool                           # an event (or the bring-up's error line) names the fault
    data_kept: bool
    reason: Optional[str]
    wall_s: float
    notes: str = ""
    checks: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(self.checks.values())

    def row(self) -> dict:
        return {**asdict(self), "passed": self.passed}


class Injector:
    """An rclpy node in this process: the simulator's truth, every robot's cmd_vel, events; forged messages."""

    def __init__(self, robots: list[str], fleet: str = ""):
        import rclpy
        from geometry_msgs.msg import PoseStamped, Twist
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from std_msgs.msg import String

        from ..qos import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS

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
        self.String = String
        for r in robots:
            self.node.create_subscription(PoseStamped, f"sim/{r}/pose", lambda m, r=r: self.truth[r].append(
                (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.pose.position.x, m.pose.position.y)),
                SENSOR_QOS)
            self.node.create_subscription(Twist, f"{r}/cmd_vel", lambda m, r=r: self.twists[r].append(
                (time.monotonic(), m.linear.x, m.linear.y)), RELIABLE_QOS)
        self.node.create_subscription(String, "mapf/events", lambda m: self.events.append(json.loads(m.data)),
                                      RELIABLE_QOS)
        self.fleet = fleet
        self.node.create_subscription(String, "mapf/state", self.on_state, LATCHED_QOS)
        self.pub = {"mapf/state": self.node.create_publisher(String, "mapf/state", LATCHED_QOS),
                    "mapf/joint_action": self.node.create_publisher(String, "mapf/joint_action", LATCHED_QOS),
                    "mapf/events": self.node.create_publisher(String, "mapf/events", RELIABLE_QOS)}

    def on_state(self, msg) -> None:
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
        return max((tr[-1][0] for tr in self.truth.values() if tr), default=0.0)

    def current(self) -> Optional[dict]:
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


T_MAX = 6                  # steps: the room's episode takes 7; each fault is injected at step 1 (the restart at 3)


def write_params(path: Path, fleet: str, overrides: Optional[dict] = None) -> Path:
    doc = yaml.safe_load(PARAMS.read_text())
    doc["/**"]["ros__parameters"]["fleet_id"] = fleet
    # Ending at T_MAX (a clean end by the rules, exit 0) keeps each run short; what follows the fault is seen.
    doc["/**"]["ros__parameters"]["t_max"] = T_MAX
    doc["/**"]["ros__parameters"]["geofence_margin"] = MARGIN_M
    for node, values in (overrides or {}).items():
        doc.setdefault(node_section(node), {"ros__parameters": {}})["ros__parameters"].update(values)
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


class Run:
    """One bring-up under test: its process, its log directory, the injector."""

    def __init__(self, name: str, work: Path, domain: int, overrides: Optional[dict] = None,
                 timeout_s: float = 150.0):
        self.name, self.work, self.domain = name, work, domain
        self.log_dir = work / "logs"
        self.fleet = f"faults-{name}"
        self.params = write_params(work / "params.yaml", self.fleet, overrides)
        self.env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        self.cfg = yaml.safe_load(PARAMS.read_text())["/**"]["ros__parameters"]
        self.injector = Injector(list(self.cfg["robots"]), self.fleet)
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

    def wait_step(self, step: int, timeout: float = 90.0) -> bool:
        inj = self.injector
        return inj.spin_until(lambda: inj.current() is not None and inj.current()["step"] >= step
                              and self.moving(), timeout)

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

    def finish(self, timeout: float = 200.0) -> tuple[int, str, str]:
        inj = self.injector
        inj.spin_until(lambda: self.proc.poll() is not None, timeout)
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

    def result(self, fault: str, code: int, out: str, err: str, t_fault: Optional[float], expected_exit: tuple,
               must_stop: bool, names: tuple[str, ...], named_text: str = "", report_stop: bool = False,
               since_event: int = 0) -> FaultResult:
        """The checks of one fault; ``since_event``: only events from this index on are this fault's."""
        inj = self.injector
        try:
            report = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
        except ValueError:
            report = {}
        events: dict = {}
        for e in inj.events[since_event:]:
            if e.get("event") not in ("step",):
                events[e["event"]] = events.get(e["event"], 0) + 1
        named = any(e.get("event") in names for e in inj.events[since_event:]) or \
            bool(named_text and named_text in err)
        collisions = max(int(report.get("executed_collisions", 0)), events.get("collision", 0))
        fleet = read_params(self.params)[1]
        outside = max((fleet.outside_map(x, y) for tr in inj.truth.values() for _, x, y in tr), default=0.0)
        stop = time_to_stop(inj.truth, t_fault) if t_fault is not None and (must_stop or report_stop) else None
        kept = (self.log_dir / "events.jsonl").is_file() and (self.log_dir / "episode_monitor.log").is_file()
        if report.get("episode"):
            kept = kept and (self.log_dir / "journal.json").is_file()
        checks = {"exit code": code in expected_exit, "no executed collision": collisions == 0,
                  "inside the map + margin": outside <= MARGIN_M, "named in an event": named, "log kept": kept}
        if must_stop:
            checks["stopped within 1 s"] = stop is not None and stop <= 1.0
        return FaultResult(fault, code, expected_exit, collisions, round(outside, 3),
                           None if stop is None else round(stop, 3), events, named, kept, report.get("reason"),
                           round(time.monotonic() - self.t0, 1), "; ".join(self.notes), checks)


# -- the scenarios ------------------------------------------------------------------------------------

def _forged_state(run: Run, far: bool) -> tuple[float, dict]:
    inj = run.injector
    cur = dict(inj.current())
    forged = {**cur, "step": cur["step"] + (1 if far else 0)}
    forged["positions"] = [list(p) for p in cur["positions"]]
    forged["positions"][0] = [3, 2] if far else [99, 99]
    t = inj.now()
    inj.publish("mapf/state", json.dumps(forged))
    return t, {"expected_exit": (0,), "must_stop": False, "names": ("refused",)}


def forged_offmap_state(run: Run):
    return _forged_state(run, far=False)


def forged_far_state(run: Run):
    return _forged_state(run, far=True)


def simulator_restart(run: Run):
    t = run.injector.now()
    cmd, env = run.kill_node("kinematic_sim")
    run.injector.spin_until(lambda: any(e.get("event") == "node_lost" for e in run.injector.events), 20.0)
    run.restart(cmd, env, "kinematic_sim")
    return t, {"expected_exit": (1,), "must_stop": False, "names": ("node_lost", "robot_displaced")}


def _kill_and_restart(node: str, expected_exit=(0,), must_stop: bool = True):
    def scenario(run: Run):
        inj = run.injector
        t = inj.now()
        mark = len(inj.events)   # an earlier kill's events name another node, but only this one's count here
        cmd, env = run.kill_node(node)
        inj.spin_until(lambda: any(e.get("event") in ("node_lost", "stall") and node in e.get("detail", "")
                                   for e in inj.events[mark:]), 20.0)
        inj.spin_for(1.0)
        run.restart(cmd, env, node)
        return t, {"expected_exit": expected_exit, "must_stop": must_stop, "report_stop": True,
                   "names": ("node_lost", "stall")}
    scenario.__name__ = f"kill_{node}"
    return scenario


def _mocap(values: dict, expected_exit=(1,)):
    def scenario(run: Run):
        if not run.injector.set_parameters("/mocap", values):
            run.notes.append("mocap refused the parameter change")
        t = run.injector.now()  # the fault begins when mocap has taken the change
        return t, {"expected_exit": expected_exit, "must_stop": True, "names": ("stale", "stall", "robot_timeout")}
    return scenario


def big_message(run: Run):
    inj = run.injector
    cur = inj.current()
    payload = json.dumps({"episode": cur["episode"], "step": cur["step"], "actions": [0] * 2_000_000,
                          "planner": "forged", "fleet": run.fleet})
    t = inj.now()
    inj.publish("mapf/joint_action", payload)  # about 4 MB of valid JSON
    return t, {"expected_exit": (0,), "must_stop": False, "names": ("dropped_message",)}


def forged_finish(run: Run):
    inj = run.injector
    cur = inj.current()
    metrics = {"success_rate": 1.0, "average_step": 0.01, "csr": True, "steps": cur["step"],
               "executed_collisions": 0, "reason": "all_at_goal", "ok": True}
    t = inj.now()
    for episode, fleet in (("not-this-one", run.fleet), (cur["episode"], "another-fleet")):
        inj.publish("mapf/events", json.dumps({"event": "episode_finish", "episode": episode, "fleet": fleet,
                                               "step": cur["step"], "stamp": 0.0, "source": "grid_state",
                                               "metrics": metrics}))
    return t, {"expected_exit": (0,), "must_stop": False, "names": ()}


def second_graph(run: Run):
    # The first graph must still be running while the second one probes the domain, however long a bring-up
    # takes to start on a busy machine: its robots crawl (max_speed 1 mm/s, a live parameter) until the second
    # bring-up has returned, then go on, and its episode ends as usual.
    if not run.injector.set_parameters("/dispatcher", {"max_speed": 0.001}):
        run.notes.append("the dispatcher refused max_speed 0.001")
    t = run.injector.now()
    other = subprocess.run([str(ROOT / "scripts/bringup.sh"), str(PARAMS), "--planner", "expert", "--domain",
                            str(run.domain), "--log-dir", str(run.work / "second")], capture_output=True, text=True,
                           timeout=120, env=run.env)
    run.notes.append(f"second bring-up exit {other.returncode}: " + other.stderr.strip().splitlines()[-1][:160]
                     if other.stderr.strip() else f"second bring-up exit {other.returncode}")
    run.second_exit = other.returncode
    run.second_err = other.stderr
    if not run.injector.set_parameters("/dispatcher", {"max_speed": 0.3}):
        run.notes.append("the dispatcher refused max_speed 0.3 (back)")
    return t, {"expected_exit": (0,), "must_stop": False, "names": (),
               "named_text": "another graph runs on this ROS domain"}


def _signal_bringup(sig: int):
    def scenario(run: Run):
        t = run.injector.now()
        run.node_pids = list(_pids(run.log_dir).values())
        run.signal = sig
        os.kill(run.proc.pid, sig)
        return t, {"expected_exit": {signal.SIGINT: (130,), signal.SIGTERM: (130,)}.get(sig, (-9,)),
                   "must_stop": False, "names": ()}
    scenario.__name__ = f"bringup_{signal.Signals(sig).name}"
    return scenario


SCENARIOS: dict[str, tuple[str, Callable, dict]] = {
    # name: (what, injection, overrides of the params file)
    "forged_offmap_state": ("a forged mapf/state puts limo1 on [99, 99]", forged_offmap_state, {}),
    "forged_far_state": ("a forged mapf/state of the next step puts limo1 three cells away", forged_far_state, {}),
    "simulator_restart": ("kinematic_sim killed and restarted: robots back on their start cells",
                          simulator_restart, {}),
    "kill_dispatcher": ("dispatcher SIGKILLed, restarted 1 s after node_lost", _kill_and_restart("dispatcher"), {}),
    "kill_grid_state": ("grid_state SIGKILLed, restarted (resumes from its journal)",
                        _kill_and_restart("grid_state"), {}),
    "kill_mocap": ("mocap SIGKILLed, restarted", _kill_and_restart("mocap"), {}),
    "kill_expert": ("the planner (expert) SIGKILLed, restarted", _kill_and_restart("expert"), {}),
    "mocap_latency_1s": ("mocap latency 1 s from mid-episode", _mocap({"latency_s": 1.0}), {}),
    "mocap_latency_10s": ("mocap latency 10 s from mid-episode", _mocap({"latency_s": 10.0}), {}),
    "dropout_one_robot": ("mocap drops every pose of limo2 from mid-episode",
                          _mocap({"dropout_robots": ["limo2"], "dropout_prob": 1.0}), {}),
    "big_message": ("a valid 4 MB mapf/joint_action", big_message, {}),
    "second_graph": ("a second bring-up on the same domain", second_graph,
                     {"grid_state": {"step_timeout_s": 600.0}}),   # the held step must not time out
    "forged_finish": ("episode_finish forged for another episode and for another fleet", forged_finish, {}),
    "bringup_sigint": ("SIGINT to bring-up", _signal_bringup(signal.SIGINT), {}),
    "bringup_sigterm": ("SIGTERM to bring-up", _signal_bringup(signal.SIGTERM), {}),
    "bringup_sigkill": ("SIGKILL to bring-up", _signal_bringup(signal.SIGKILL), {}),
}


# Faults after which the episode goes on to a clean end (exit 0) share a bring-up: injected one after another,
# each one step after the last and once the fleet moves again, each judged on what came after its own
# injection (events from then on, the time to stop from its own fault time). Each saves a bring-up.
# - the forged messages and the second graph: nothing to stop; second_graph goes last, its override (a step
#   that may be held for minutes) changes nothing for the others;
# - a node killed and restarted: the fleet stops, then goes on when the node is back.
GROUPS = (("forged_offmap_state", "forged_far_state", "big_message", "forged_finish", "second_graph"),
          ("kill_dispatcher", "kill_grid_state", "kill_mocap", "kill_expert"))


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


def run_faults(names: list[str], work: Path, domain: int) -> dict[str, FaultResult]:
    """Run ``names`` in one bring-up: a single fault, or several of one of GROUPS one step apart."""
    if len(names) > 1 and not any(set(names) <= set(g) for g in GROUPS):
        raise ValueError(f"only the faults of one group share a bring-up ({GROUPS}), not {names}")
    saved_env = {k: os.environ[k] for k in ("ROS_DOMAIN_ID",) if k in os.environ}
    work.mkdir(parents=True, exist_ok=True)
    label = names[0] if len(names) == 1 else f"shared-{GROUPS.index(group_of(names[0]))}"
    overrides: dict = {}
    for name in names:
        for node, values in SCENARIOS[name][2].items():
            overrides.setdefault(node, {}).update(values)
    run = Run(label, work, domain, overrides)
    results: dict[str, FaultResult] = {}
    try:
        injected = []
        for k, name in enumerate(names):
            first = 3 if name == "simulator_restart" else 1
            if not run.wait_step(first + k):
                break
            mark = len(run.injector.events)
            t_fault, expect = SCENARIOS[name][1](run)
            injected.append((name, mark, t_fault, expect))
        code, out, err = run.finish()
        if len(injected) < len(names):
            for name in names[len(injected):]:
                res = run.result(name, code, out, err, None, (0,), False, ())
                res.notes = "the episode was not under way for this fault: " + err.strip()[-300:]
                res.checks["episode under way"] = False
                results[name] = res
        for name, mark, t_fault, expect in injected:
            res = run.result(name, code, out, err, t_fault, expect["expected_exit"], expect["must_stop"],
                             expect["names"], expect.get("named_text", ""), expect.get("report_stop", False),
                             since_event=mark)
            if len(names) > 1:
                others = ", ".join(n for n in names if n != name)
                res.notes = "; ".join(filter(None, [res.notes, f"shared one bring-up with {others}"]))
            if name == "second_graph":
                res.checks["second bring-up refused (exit 2)"] = getattr(run, "second_exit", None) == 2
                res.named = "another graph runs on this ROS domain" in getattr(run, "second_err", "")
                res.checks["named in an event"] = res.named
            if name == "forged_finish":
                report = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
                res.named = report.get("ignored_finishes", 0) >= 1
                res.checks["named in an event"] = res.named
                res.checks["finished honestly"] = report.get("reason") in ("all_at_goal", "t_max") and \
                    report.get("steps") == run.injector.current()["step"]
            if name.startswith("bringup_"):
                res.checks.update(_after_signal(run))
                res.named = res.checks.get("last command zero", False)
                res.checks["named in an event"] = True  # a signal is the operator's own act: nothing to name
            results[name] = res
        return results
    finally:
        run.injector.close()
        if run.proc.poll() is None:
            os.killpg(run.proc.pid, signal.SIGKILL)
        for key in ("ROS_DOMAIN_ID",):
            if key in saved_env:
                os.environ[key] = saved_env[key]
            else:
                os.environ.pop(key, None)


def _after_signal(run: Run) -> dict:
    """After a signal to bring-up: every node gone within 15 s, each robot's last command a zero twist."""
    pids = getattr(run, "node_pids", [])
    deadline = time.monotonic() + 15.0
    inj = run.injector
    alive = []
    while time.monotonic() < deadline:
        alive = [p for p in pids if Path(f"/proc/{p}").exists() and
                 Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"]
        if not alive:
            break
        time.sleep(0.2)
    last_zero = all(tw and tw[-1][1:] == (0.0, 0.0) for tw in inj.twists.values())
    checks = {"every node stopped": not alive, "last command zero": last_zero}
    if getattr(run, "signal", None) == signal.SIGKILL:
        # No trap ran: the nodes stopped by themselves (the dispatcher says whose death it saw), and
        # teardown.sh finds nothing left to stop, only the stale pids file to remove.
        out = subprocess.run([str(ROOT / "scripts/teardown.sh"), str(run.log_dir)], capture_output=True, text=True,
                             timeout=60)
        log = run.log_dir / "dispatcher.log"
        checks["teardown found nothing to stop"] = out.returncode == 0 and out.stdout.count("stopped ") == 0 \
            and not (run.log_dir / "pids").exists()
        checks["the dispatcher saw the bring-up die"] = log.is_file() and "the bring-up (pid" in log.read_text()
    return checks
