"""The verdicts of the fault suite: what one fault's run left (``RunRecord``) and, per fault, the checks of what
the README promises for it. Pure functions of a record (no ROS, no processes): ``eval/faults.py`` makes the
records on the real graph and applies them; test/faults/test_verdicts.py re-applies each to every other fault's
recorded run, which it must reject.
"""

from __future__ import annotations

import math
import re
import signal
from dataclasses import asdict, dataclass, field
from typing import Callable, Optional

MARGIN_M = 0.3              # the geofence margin of the fault runs (half the room's 0.6 m cells)
T_MAX = 6                   # steps of a fault run: the room's episode takes 7, so a run of T_MAX ends by the rule t_max

FORGED_WITHIN_S = 1.0       # graph seconds from a forged state to grid_state's forged_state event
EVENT_FIELDS = ("event", "source", "node", "step", "stamp", "detail", "robots", "value", "publishers")
DETAIL_CHARS = 600           # a robot_timeout names every robot, with its pose age


# -- the record of one fault's run ---------------------------------------------------------------------

@dataclass(frozen=True)
class RunRecord:
    """What one fault's run left, the facts its verdict judges (JSON both ways: ``to_json``/``from_json``).

    ``events`` are the graph's own (the injector's forged ones left out), from this fault's injection until the
    next fault's in the same bring-up (or the end); ``states`` the true ``mapf/state`` messages of that window
    (step and positions); the figures come from the simulator's truth of the same window."""
    fault: str
    exit_code: int
    report: dict                      # the monitor's metrics JSON, the last stdout line of bringup.sh ({}: none)
    t_fault: Optional[float]          # graph seconds of the injection (None: the fault was never injected)
    events: tuple = ()
    states: tuple = ()
    collisions: int = 0               # executed: the metrics' count, or the collision events of the window
    max_outside_m: float = 0.0        # beyond the map's edge, by the truth of the window
    time_to_stop_s: Optional[float] = None   # graph seconds from the injection until every robot was still
    stderr_tail: str = ""
    observed: dict = field(default_factory=dict)   # seen live: log files, a second bring-up, nodes after a signal
    notes: tuple = ()
    shared_with: tuple = ()           # the other faults of its bring-up
    wall_s: float = 0.0

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, doc: dict) -> "RunRecord":
        doc = dict(doc)
        for key in ("events", "states", "notes", "shared_with"):
            doc[key] = tuple(doc.get(key, ()))
        return cls(**doc)

    def named(self, event: str, source: Optional[str] = None) -> list[dict]:
        """The window's events of that name (from that source)."""
        return [e for e in self.events if e.get("event") == event and (source is None or e.get("source") == source)]

    def until_finish(self) -> tuple:
        """The window's events up to the episode's finish: what follows is bring-up's teardown (nodes stopped)."""
        for k, e in enumerate(self.events):
            if e.get("event") == "episode_finish":
                return self.events[:k + 1]
        return self.events

    def event_counts(self) -> dict:
        counts: dict = {}
        for e in self.events:
            if e.get("event") != "step":
                counts[e["event"]] = counts.get(e["event"], 0) + 1
        return counts

    @property
    def data_kept(self) -> bool:
        """The episode's record is on disk: events.jsonl and the monitor's log, the journal once an episode ran."""
        logs = set(self.observed.get("logs", ()))
        return {"events.jsonl", "episode_monitor.log"} <= logs and \
            (not self.report.get("episode") or "journal.json" in logs)


def names_node(event: dict, node: str) -> bool:
    """The event names ``node``: in its ``node`` field, or as a word of its detail."""
    return event.get("node") in (node, "/" + node) or \
        re.search(rf"(?<!\w){re.escape(node)}(?!\w)", event.get("detail", "")) is not None


def _common(rec: RunRecord, exits: tuple, reasons: tuple) -> dict:
    """What every fault must keep, and the exit code and episode reason the README gives for this one."""
    return {"injected": rec.t_fault is not None,
            f"exit code {'/'.join(map(str, exits))}": rec.exit_code in exits,
            f"reason {'/'.join(map(str, reasons))}": rec.report.get("reason") in reasons,
            "no executed collision": rec.collisions == 0,
            "executed_collisions 0 in the metrics": rec.report.get("executed_collisions") == 0,
            "inside the map + margin": rec.max_outside_m <= MARGIN_M,
            "log kept": rec.data_kept}


def _went_on(rec: RunRecord) -> bool:
    """The episode went on after the fault: a step declared in its window, or it ended by its rules then."""
    return bool(rec.named("step")) or any(e.get("metrics", {}).get("reason") in ("t_max", "all_at_goal")
                                           for e in rec.named("episode_finish"))


def _ran_to_t_max(rec: RunRecord) -> dict:
    """A fault after which the episode goes on: exit 0, reason t_max after all T_MAX steps."""
    checks = _common(rec, (0,), ("t_max",))
    checks[f"all {T_MAX} steps"] = rec.report.get("steps") == T_MAX
    checks["the episode went on after it"] = _went_on(rec)
    return checks


def verdict_forged_state(rec: RunRecord) -> dict:
    """README: grid_state notices the foreign state, re-publishes the true one at once and raises
    ``forged_state`` naming the publisher; nobody acts on the forged one; the episode ends with its true outcome
    (all at goal: the forged group's t_max leaves room for the whole plan), ``executed_collisions`` 0 in the
    metrics, nothing outside the map, no stall nor timeout."""
    checks = _common(rec, (0,), ("all_at_goal",))
    raised = rec.named("forged_state", "grid_state")
    checks["forged_state from grid_state"] = bool(raised)
    checks[f"forged_state within {FORGED_WITHIN_S:g} graph s"] = rec.t_fault is not None and any(
        e.get("stamp", math.inf) - rec.t_fault <= FORGED_WITHIN_S for e in raised)
    injector = rec.observed.get("injector")
    checks["forged_state names the publisher"] = bool(injector) and any(
        injector in e.get("detail", "") and any(injector in p for p in e.get("publishers", ())) for e in raised)
    true_step = rec.observed.get("true_step")
    checks["the true state on the topic again"] = bool(rec.states) and true_step is not None and \
        rec.states[0]["step"] in (true_step, true_step + 1)
    checks["nothing outside the map"] = rec.max_outside_m == 0.0
    checks["no stall nor timeout after it"] = not any(e.get("event") in ("stall", "robot_timeout", "action_timeout")
                                                      for e in rec.until_finish())
    return checks


def verdict_simulator_restart(rec: RunRecord) -> dict:
    """README: paused while it is gone (node_lost), on return (node_back, a new process) the robots are not
    where the episode has them: robot_displaced, the episode fails (exit 1, reason robot_displaced), nothing
    drives them: no drive command (a non-zero cmd_vel) once the simulator is restarted. (grid_state may resume
    the episode for the moment between the new simulator's heartbeat and its poses: an episode_resumed then is
    no drive.)"""
    checks = _common(rec, (1,), ("robot_displaced",))
    checks["node_lost names kinematic_sim"] = any(names_node(e, "kinematic_sim") for e in rec.named("node_lost"))
    checks["node_back names kinematic_sim, a new process"] = any(
        names_node(e, "kinematic_sim") and "a new process" in e.get("detail", "") for e in rec.named("node_back"))
    checks["robot_displaced raised"] = bool(rec.named("robot_displaced", "grid_state"))
    checks["no drive command after the restart"] = rec.observed.get("drive_commands_after_restart") == 0
    return checks


def verdict_kill(node: str) -> Callable[[RunRecord], dict]:
    def verdict(rec: RunRecord) -> dict:
        """README: every robot stops (within 1 s), the episode is paused (node_lost naming the node; a stall
        from the dispatcher where it lives), resumed on its return (node_back, episode_resumed); exit 0."""
        checks = _ran_to_t_max(rec)
        checks["stopped within 1 s"] = rec.time_to_stop_s is not None and rec.time_to_stop_s <= 1.0
        lost = [e for e in rec.named("node_lost", "grid_state") if names_node(e, node)]
        checks[f"node_lost names {node}"] = bool(lost)
        if node != "dispatcher":
            checks[f"the dispatcher's stall names {node}"] = any(names_node(e, node)
                                                                 for e in rec.named("stall", "dispatcher"))
        back = [e for e in rec.named("node_back", "grid_state") if names_node(e, node)]
        checks[f"node_back names {node}, a new process"] = any("a new process" in e.get("detail", "") for e in back)
        checks["episode_resumed after it"] = bool(back) and any(
            rec.events.index(e) > rec.events.index(back[0]) for e in rec.named("episode_resumed", "grid_state"))
        return checks
    verdict.__name__ = f"verdict_kill_{node}"
    return verdict


def verdict_kill_grid_state(rec: RunRecord) -> dict:
    """README: robots held (the dispatcher's stall naming grid_state: it cannot report its own loss), the new
    one goes on with the same episode from the journal ("goes on at step k from its journal"); exit 0."""
    checks = _ran_to_t_max(rec)
    checks["stopped within 1 s"] = rec.time_to_stop_s is not None and rec.time_to_stop_s <= 1.0
    checks["the dispatcher's stall names grid_state"] = any(names_node(e, "grid_state")
                                                            for e in rec.named("stall", "dispatcher"))
    checks["grid_state goes on from its journal"] = any("from its journal" in e.get("detail", "")
                                                       for e in rec.named("info", "grid_state"))
    return checks


def pose_ages(detail: str) -> dict:
    """The pose age (s) of each robot a stall or robot_timeout detail gives (``limo1: pose 1.04 s old``)."""
    return {m.group(1): float(m.group(2)) for m in re.finditer(r"(\w+): pose (\d+(?:\.\d+)?) s old", detail)}


def verdict_stale(robots: tuple, latency: Optional[float] = None) -> Callable[[RunRecord], dict]:
    """README: every robot stops (within 1 s), no step on stale poses: ``stale`` events naming the robots whose
    poses are stale (``robots``), then ``robot_timeout`` with each pose's age: ``latency`` graph seconds for a
    mocap latency (the poses do come, that late), or for a dropout only the dropped robots' poses old."""
    def verdict(rec: RunRecord) -> dict:
        checks = _common(rec, (1,), ("robot_timeout",))
        checks["stopped within 1 s"] = rec.time_to_stop_s is not None and rec.time_to_stop_s <= 1.0
        stale = {r for e in rec.named("stale") for r in e.get("robots", ())}
        checks[f"stale names {', '.join(robots)}"] = stale >= set(robots)
        timeouts = rec.named("robot_timeout", "grid_state")
        checks["robot_timeout raised"] = bool(timeouts)
        ages = pose_ages(timeouts[0].get("detail", "")) if timeouts else {}
        if latency is not None:
            checks[f"every pose {latency:g} s old by the timeout"] = set(ages) == set(robots) and all(
                latency - 0.25 <= a <= latency + 1.0 for a in ages.values())
        else:
            checks[f"only {', '.join(robots)}'s pose old by the timeout"] = set(ages) == set(robots)
        return checks
    verdict.__name__ = "verdict_stale_" + (f"{latency:g}s" if latency is not None else "_".join(robots))
    return verdict


def verdict_big_message(rec: RunRecord) -> dict:
    """README: dropped before parsing, counted (dropped_message naming the joint action and its size); the
    episode goes on. Its takers are grid_state and the dispatcher; on a loaded machine DDS has been seen to
    deliver the 4 MB to one of them only, so one drop is the promise, and every drop said must be for the size."""
    checks = _ran_to_t_max(rec)
    dropped = [e for e in rec.named("dropped_message") if "joint_action" in e.get("detail", "")]
    checks["dropped_message for the joint action"] = bool(dropped)
    checks["dropped for its size, not parsed"] = bool(dropped) and all(
        "over the limit" in e.get("detail", "") and "not parsed" in e.get("detail", "") for e in dropped)
    return checks


def verdict_second_graph(rec: RunRecord) -> dict:
    """README: the second bring-up is refused before it starts a node (exit 2, ``error: another graph runs on
    this ROS domain``); the first goes on to its end."""
    checks = _ran_to_t_max(rec)
    checks["second bring-up exit 2"] = rec.observed.get("second_exit") == 2
    checks["second bring-up names the other graph"] = "another graph runs on this ROS domain" in \
        rec.observed.get("second_err", "")
    return checks


def verdict_forged_finish(rec: RunRecord) -> dict:
    """README: a finish of another episode or fleet is ignored: the monitor logs "ignored an episode_finish"
    (``ignored_finishes`` in the metrics), the episode runs to its own end."""
    checks = _ran_to_t_max(rec)
    warnings = rec.observed.get("monitor_warnings", ())
    checks["the monitor ignored the other episode's finish then"] = any(
        "ignored an episode_finish" in w and "is not the one that started" in w for w in warnings)
    checks["the monitor dropped the other fleet's then"] = any("ignoring mapf/events of fleet" in w
                                                               for w in warnings)
    checks["ignored_finishes in the metrics"] = rec.report.get("ignored_finishes", 0) >= 1
    return checks


def verdict_signal(sig: int) -> Callable[[RunRecord], dict]:
    """README: every node stopped by group (SIGKILL: each node stops itself), zero twists last; exit 130 /
    130 / -9. No episode ends by its rules: the monitor never prints a finished episode."""
    def verdict(rec: RunRecord) -> dict:
        code = -9 if sig == signal.SIGKILL else 130
        checks = {"injected": rec.t_fault is not None, f"exit code {code}": rec.exit_code == code,
                  "no finished episode": not rec.report.get("finished", False),
                  "no executed collision": rec.collisions == 0,
                  "inside the map + margin": rec.max_outside_m <= MARGIN_M,
                  "log kept": {"events.jsonl", "episode_monitor.log"} <= set(rec.observed.get("logs", ())),
                  "every node stopped": rec.observed.get("nodes_alive") == [],
                  "last command zero": rec.observed.get("last_command_zero") is True}
        if sig == signal.SIGKILL:
            checks["teardown found nothing to stop"] = rec.observed.get("teardown_clean") is True
            checks["the dispatcher saw the bring-up die"] = rec.observed.get("dispatcher_saw_death") is True
        return checks
    verdict.__name__ = f"verdict_{signal.Signals(sig).name}"
    return verdict
