"""fusion node: LLM-NAR. The LLM's Theta and actions and the GNN-NAR's X_L of one step -> mapf/joint_action.

Subscribes ``mapf/state`` (the step clock), ``mapf/nar/features`` (X_L, from gnn_nar), ``mapf/llm/theta`` and
``mapf/llm/actions`` (from llm_prompter). For every new (episode, step) that is not done it collects the
inputs tagged with exactly that episode and step (inputs of different steps are never paired) and decides
with ``planners.llm_nar.FusionDecider`` as soon as what ``mode`` needs is there (``core.source_choice`` picks
the inputs; ``core.step_gate`` filters the states):

- ``llm_nar`` (default): Theta and X_L fused by the fusion network, then acting (``shielded`` by default: the
  PIBT shield of the NAR planner) makes the joint action executable;
- ``nar``: the NAR's own head over X_L, then acting; ``llm``: the LLM's parsed actions under the conflict rules.

Timing (``timing``, llm_nar mode). ``realtime`` (default): the fleet never waits for the LLM. A step acts
once X_L is there: with this step's own LLM answer if it comes within ``step_budget_s`` of the state
(``fresh``), else with the newest answer to an earlier state of the episode at most ``llm_max_age_steps``
old (``stale``: its Theta fused with this step's X_L), else on the NAR alone (``none``, with the event
below). llm_prompter answers the newest state at its own pace, so a slow LLM costs freshness, not time.
``sync`` (the paper's, as the offline tables run): wait up to ``llm_timeout_s`` for this step's answer.

Degrading, never hanging. Waits are measured on the wall clock from the state's arrival. Without a usable
LLM answer ``llm_timeout_s`` after the state (none, a ``fallback`` answer, or a Theta that does not fit the
checkpoint) the step acts on the NAR alone; without X_L ``nar_timeout_s`` after the state it acts on the
LLM's actions alone; with neither every robot stays. Each degraded step publishes a ``fusion_degraded``
event on ``mapf/events`` naming what was missing and what it acted on.

Out: ``mapf/joint_action`` (latched, as the expert and ``gnn_nar drive:=true`` publish it, planner
``fusion``), the events, and ``mapf/fusion/decision`` (JSON: episode, step, mode, source, actions, missing,
waited_ms, stamp, timing, llm = fresh | stale | none, llm_age in steps, llm_use_counts so far) for bags and
tests.

Input checks. An input whose agent count is not the fleet's, whose layout is broken, or that names an
episode/step other than the current state's is dropped with a throttled warning; an X_L or Theta with NaN or
inf values (or a broken layout) is also counted (heartbeats, ``dropped_message``), and the step acts without
it. One exception: an input of the NEXT step (or of step 0 of another episode) may overtake its state on DDS;
it is held until that state arrives and dropped (with the warning) if another state comes first.

Start-up: the fusion checkpoint (``checkpoint``) and the GNN-NAR (``nar_checkpoint``, for the acting shield
and the NAR head) are loaded and checked against each other (X_L width), then run once on the start state;
a file that is missing, unreadable or does not fit stops the node with ``error: <params file>: parameter
'<name>': ...`` (exit 2).

Everything runs on the executor thread: callbacks only store inputs, a 20 Hz steady-clock timer checks the
deadlines, and one decision is a few milliseconds of torch.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float32MultiArray, String

from ..core.errors import ConfigError
from ..core.fleet_config import DEFAULT_FLEET_ID
from ..core.messages import MessageError, max_bytes, parse, state_digest
from ..core.source_choice import Limits, choose_source
from ..core.step_gate import DONE, GO, StepGate
from ..fusion.checkpoint import (DEFAULT_CHECKPOINT, FusionCheckpointError, check_fits_nar, check_fits_theta,
                                load_fusion)
from ..nar.acting import ACTING_MODES
from ..nar.checkpoint import DEFAULT_CHECKPOINT as NAR_CHECKPOINT
from ..nar.checkpoint import CheckpointError
from ..planners.llm_nar import FUSION_MODES, FusionDecider, fused_logits
from ..planners.nar import NarPlanner
from .common import (LATCHED_QOS, EVENTS_QOS, RELIABLE_QOS, Throttled, count_drop, declare, declare_fleet, fleet_id,
                     params_source, parse_or_drop, run, to_json_msg)
from .feature_array import FeatureLayoutError, decode

FEATURES_TOPIC = "mapf/nar/features"
THETA_TOPIC = "mapf/llm/theta"
ACTIONS_TOPIC = "mapf/llm/actions"
DECISION_TOPIC = "mapf/fusion/decision"
CHECK_HZ = 20.0
MAX_HELD = 4          # inputs held for states not seen yet (the next step, step 0 of a new episode)
TIMINGS = ("realtime", "sync")

Key = tuple[str, int]
_KIND = {"x_l": "features", "theta": "theta", "theta_bad": "theta", "llm": "actions"}   # input -> its warning


@dataclass
class _Step:
    """The state being decided and the inputs of the same (episode, step) that arrived so far."""

    episode: str
    step: int
    positions: list
    t0: float                       # monotonic time of the state's arrival
    stamp: float                    # node clock at the state's arrival (sim time under use_sim_time)
    inputs: dict = field(default_factory=dict)   # x_l, theta, theta_bad (why), llm (the actions payload)
    decided: bool = False

    @property
    def key(self) -> Key:
        return (self.episode, self.step)


class FusionNode(Node):
    def __init__(self):
        super().__init__("fusion")
        self.config = declare_fleet(self, own=("mode",))   # its `mode` is the fusion mode; it serves episodes
        checkpoint = declare(self, "checkpoint", str(DEFAULT_CHECKPOINT),
                             "fusion checkpoint (llm-nar train-fusion writes one); default: the shipped weights")
        nar_checkpoint = declare(self, "nar_checkpoint", str(NAR_CHECKPOINT),
                                 "the GNN-NAR the fusion was trained against (its shield and head act here; "
                                 "use gnn_nar's checkpoint); default: the shipped weights")
        self.mode = declare(self, "mode", "llm_nar", "what the joint action comes from: llm_nar (Theta fused "
                            "with X_L), nar (the NAR alone) or llm (the LLM alone)", choices=FUSION_MODES)
        acting = declare(self, "acting", "shielded", "how actions come from the logits: greedy, sample (seeded "
                         "softmax) or shielded (PIBT collision shielding)", choices=ACTING_MODES)
        self.llm_timeout_s = declare(self, "llm_timeout_s", 12.0, "wait this long (wall clock, from the state's "
                                     "arrival) for the LLM's Theta and actions, then act on the NAR alone for "
                                     "that step; keep it above llm_prompter's timeout_s", low=0.0, high=3600.0,
                                     live=True)
        self.nar_timeout_s = declare(self, "nar_timeout_s", 3.0, "wait this long (wall clock, from the state's "
                                     "arrival) for X_L, then act on the LLM alone for that step",
                                     low=0.0, high=3600.0, live=True)
        self.timing = declare(self, "timing", "realtime", "llm_nar mode: realtime (act once X_L is there, with the "
                              "newest LLM answer at most llm_max_age_steps old; never wait longer than "
                              "step_budget_s for the LLM) or sync (the paper's: wait up to llm_timeout_s for the "
                              "LLM's answer to this very step)", choices=TIMINGS)
        self.llm_max_age_steps = declare(self, "llm_max_age_steps", 2, "realtime: fuse an LLM answer to a state "
                                         "at most this many steps older than the current one", low=0, high=1000,
                                         live=True)
        self.step_budget_s = declare(self, "step_budget_s", 0.5, "realtime: the longest a step waits (wall clock, "
                                     "from the state's arrival) for the LLM's answer to that step before fusing "
                                     "an older answer or acting on the NAR alone", low=0.0, high=3600.0, live=True)
        seed = declare(self, "seed", 0, "seed of the acting generator (reset each episode)", low=0, high=2**31 - 1)
        threads = declare(self, "threads", 1, "torch CPU threads (0: torch's default)", low=0, high=256)
        for name, path in (("checkpoint", checkpoint), ("nar_checkpoint", nar_checkpoint)):
            if not path:
                raise self._bad(name, "empty path")
        try:
            nar = NarPlanner(nar_checkpoint, acting=acting, seed=seed, threads=threads)
        except CheckpointError as exc:
            raise self._bad("nar_checkpoint", str(exc)) from None
        try:
            model, _ = load_fusion(checkpoint)
            check_fits_nar(model, nar.model.cfg.feature_dim, str(checkpoint))
        except FusionCheckpointError as exc:
            raise self._bad("checkpoint", str(exc)) from None
        self.decider = FusionDecider(model, nar, self.mode)
        self.nar_dim = nar.model.cfg.feature_dim
        self.theta_kind, self.theta_dim = model.cfg.theta_kind, model.cfg.theta_dim
        self._warm_up(checkpoint)

        self.n = len(self.config.robots)
        self.current: Optional[_Step] = None
        # The same step with other cells is decided again: a forged state of the next step must not leave the
        # true one unanswered (its key is then a repeat of the step only).
        self.gate = StepGate(self.config.robots, self.config.grid, by_cells=True)
        self.held: dict[Key, dict] = {}              # inputs that overtook their state
        self.answers: dict[int, dict] = {}           # realtime: this episode's LLM inputs by step (theta, llm)
        self.llm_use: dict[str, int] = {"fresh": 0, "stale": 0, "none": 0}   # steps by the LLM answer they used
        self.throttled = {k: Throttled(self) for k in ("state", "features", "theta", "actions", "degraded")}
        self.pub_action = self.create_publisher(String, "mapf/joint_action", LATCHED_QOS)
        self.pub_events = self.create_publisher(String, "mapf/events", EVENTS_QOS)
        self.pub_decision = self.create_publisher(String, DECISION_TOPIC, RELIABLE_QOS)
        # The state first: when a state and an input of its step are ready together, the state is taken first.
        self.create_subscription(String, "mapf/state", self.on_state, LATCHED_QOS)
        self.create_subscription(Float32MultiArray, FEATURES_TOPIC, self.on_features, LATCHED_QOS)
        self.create_subscription(Float32MultiArray, THETA_TOPIC, self.on_theta, LATCHED_QOS)
        self.create_subscription(String, ACTIONS_TOPIC, self.on_actions, LATCHED_QOS)
        # Steady clock: under use_sim_time a ROS timer would stop with the simulator; the waits are wall time.
        self.create_timer(1.0 / CHECK_HZ, self.check, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"fusion ready: {self.n} robots, mode {self.mode}, acting {acting}, checkpoint {checkpoint} "
            f"(Theta {self.theta_kind} {self.theta_dim} wide, X_L {self.nar_dim} wide), NAR {nar_checkpoint}, "
            f"LLM timeout {self.llm_timeout_s:g} s, NAR timeout {self.nar_timeout_s:g} s, timing {self.timing}"
            + (f" (step budget {self.step_budget_s:g} s, LLM answers up to {self.llm_max_age_steps} steps old)"
               if self.realtime else ""))

    @property
    def current_key(self) -> Optional[Key]:
        """The (episode, step) of the last state seen (decided, pending or done): inputs are filed against it."""
        return None if self.gate.last is None else self.gate.last[:2]

    @property
    def realtime(self) -> bool:
        """Real-time fusion applies to the llm_nar mode (the LLM alone would execute stale moves)."""
        return self.timing == "realtime" and self.mode == "llm_nar"

    # ------------------------------------------------------------------------------------------ set-up

    def _bad(self, name: str, why: str) -> ConfigError:
        return ConfigError(f"{params_source(self)}: parameter '{name}': {why}")

    def _warm_up(self, checkpoint: str) -> None:
        """One fused pass and one NAR-head pass on the start state: a checkpoint that cannot run fails here,
        and the first real step does not pay torch's warm-up."""
        inst = self.config.instance
        n = len(inst.starts)
        try:
            self.decider.reset(inst)
            fused_logits(self.decider.fusion, np.zeros((n, self.theta_dim), np.float32),
                         np.zeros((n, self.nar_dim), np.float32), np.ones((n, n), np.float32))
            self.decider.decide(inst.starts, x_l=np.zeros((n, self.nar_dim), np.float32))
        except (RuntimeError, ValueError) as exc:
            raise self._bad("checkpoint", f"{checkpoint}: does not run on this fleet's "
                            f"{inst.grid.width}x{inst.grid.height} map ({type(exc).__name__}: {exc})") from None
        self.decider.reset(inst)   # the warm-up's visit left no trace in the shield

    # ------------------------------------------------------------------------------------------ inputs

    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def on_state(self, msg: String) -> None:
        state = parse_or_drop(self.throttled["state"], "state", msg)
        if state is None:
            return
        gate = self.gate.admit(state)
        if gate.reason:
            self.throttled["state"].warn(gate.reason)
        if gate.kind not in (GO, DONE):   # dropped or a repeat
            return
        key = gate.key[:2]   # (episode, step): the inputs carry no cells
        if self.current is not None and not self.current.decided:
            self.get_logger().warning(f"step {self.current.step} of episode {self.current.episode!r} was never "
                                      f"decided: state {key[1]} came first")
        self.gate.record(gate)
        held = self.held.pop(key, {})
        for (episode, step), inputs in self.held.items():
            self.throttled[_KIND[next(iter(inputs))]].warn(
                f"dropped {', '.join(inputs)} of episode {episode!r} step {step}: its state never came "
                f"(the current one is episode {key[0]!r} step {key[1]})")
        self.held.clear()
        if gate.kind == DONE:
            self.current = None
            return
        if gate.new_episode:
            self.answers.clear()
            self.decider.reset(self.config.instance)
        # Realtime: the held LLM inputs of the new step count as its answers too; answers too old to use go.
        for name in ("theta", "llm"):
            if name in held:
                self._keep_answer(key[1], name, held[name])
        for old_step in [k for k in self.answers if k < key[1] - self.llm_max_age_steps]:
            del self.answers[old_step]
        self.current = _Step(key[0], key[1], [tuple(p) for p in state["positions"]], time.monotonic(),
                             self.now(), dict(held))
        self.check()

    def on_features(self, msg: Float32MultiArray) -> None:
        x = self._decode(msg, "features", FEATURES_TOPIC)
        if x is None:
            return
        if x.feature_dim != self.nar_dim:
            self.throttled["features"].warn(f"dropped {FEATURES_TOPIC} of episode {x.episode!r} step {x.step}: "
                                            f"X_L is {x.feature_dim} wide, the NAR's is {self.nar_dim}")
            return
        self._offer((x.episode, x.step), "x_l", x.x, FEATURES_TOPIC)

    def on_theta(self, msg: Float32MultiArray) -> None:
        t = self._decode(msg, "theta", THETA_TOPIC)
        if t is None:
            return
        try:
            check_fits_theta(self.decider.fusion, self.theta_kind, t.feature_dim, "the fusion checkpoint")
        except FusionCheckpointError as exc:
            self.throttled["theta"].warn(f"{THETA_TOPIC} of episode {t.episode!r} step {t.step} does not fit: "
                                         f"{exc}; acting on the NAR alone")
            self._offer((t.episode, t.step), "theta_bad", f"Theta is {t.feature_dim} wide, the fusion expects "
                        f"{self.theta_dim}", THETA_TOPIC)
            return
        self._offer((t.episode, t.step), "theta", t.x, THETA_TOPIC)

    def on_actions(self, msg: String) -> None:
        try:
            payload = parse("llm_actions", msg.data, max_bytes("llm_actions", self.n))
        except MessageError as exc:
            self.throttled["actions"].warn(f"dropped {ACTIONS_TOPIC}: {exc}")
            return
        if payload.get("fleet", DEFAULT_FLEET_ID) != fleet_id():
            self.throttled["actions"].warn(f"dropped {ACTIONS_TOPIC} of fleet {payload.get('fleet')!r}: this graph "
                                           f"is fleet {fleet_id()!r}")
            return
        n_actions, n_valid = len(payload["actions"]), len(payload["valid"])
        if n_actions != self.n or n_valid != self.n:
            self.throttled["actions"].warn(f"dropped {ACTIONS_TOPIC} of episode {payload['episode']!r} step "
                                           f"{payload['step']}: {n_actions} actions and {n_valid} valid flags "
                                           f"for {self.n} robots")
            return
        self._offer((payload["episode"], payload["step"]), "llm", payload, ACTIONS_TOPIC)

    def _decode(self, msg: Float32MultiArray, kind: str, topic: str):
        try:
            x = decode(msg)
        except FeatureLayoutError as exc:
            # A broken layout, NaN or inf: counted like every dropped message (heartbeats, dropped_message). The
            # step then acts without it, on the other input once its wait runs out.
            count_drop(self.throttled[kind], topic, str(exc))
            return None
        if x.agents != self.n:
            self.throttled[kind].warn(f"dropped {topic} of episode {x.episode!r} step {x.step}: {x.agents} "
                                      f"agents for {self.n} robots")
            return None
        return x

    def _offer(self, key: Key, name: str, value, topic: str) -> None:
        """File one input under its (episode, step): the current step's, held for the next, or dropped."""
        kind = _KIND[name]
        cur = self.current_key
        if self.realtime and name in ("theta", "llm") and cur is not None and key[0] == cur[0] and key[1] <= cur[1]:
            # Realtime: an answer to this or an earlier state of the episode may still be fused (stale).
            self._keep_answer(key[1], name, value)
            if key[1] < cur[1]:
                self.check()
                return
        if cur is not None and key == cur:
            if self.current is None or self.current.decided:
                self.get_logger().debug(f"{topic} of episode {key[0]!r} step {key[1]} came after the decision")
                return
            self.current.inputs[name] = value
            self.check()
            return
        next_state = cur is None or (key[0] == cur[0] and key[1] == cur[1] + 1) or (key[0] != cur[0] and key[1] == 0)
        if not next_state:
            where = f"episode {cur[0]!r} step {cur[1]}"
            self.throttled[kind].warn(f"dropped {topic} of episode {key[0]!r} step {key[1]}: the current state "
                                      f"is {where}")
            return
        self.held.setdefault(key, {})[name] = value
        while len(self.held) > MAX_HELD:
            old = next(iter(self.held))
            self.throttled[kind].warn(f"dropped {', '.join(self.held.pop(old))} of episode {old[0]!r} step "
                                      f"{old[1]}: no state of that step")

    def _keep_answer(self, step: int, name: str, value) -> None:
        if self.current_key is not None and step >= self.current_key[1] - self.llm_max_age_steps:
            self.answers.setdefault(step, {})[name] = value

    # ------------------------------------------------------------------------------------------ deciding

    def check(self) -> None:
        """Decide the current step once what the mode needs is there, or its waits have run out."""
        s = self.current
        if s is None or s.decided:
            return
        limits = Limits(self.llm_timeout_s, self.nar_timeout_s, self.step_budget_s, self.llm_max_age_steps)
        c = choose_source(self.mode, s.inputs, time.monotonic() - s.t0, limits, realtime=self.realtime,
                          step=s.step, answers=self.answers)
        if c is not None:
            self._decide(s, c.source, theta=c.theta, x_l=c.x_l, llm=c.llm, missing=c.missing, why=c.why,
                         llm_use=c.llm_use, llm_age=c.llm_age)

    def _decide(self, s: _Step, source: str, *, theta=None, x_l=None, llm=None, missing: str = "",
                why: str = "", llm_use: Optional[str] = None, llm_age: Optional[int] = None) -> None:
        s.decided = True
        waited_ms = round((time.monotonic() - s.t0) * 1e3, 1)
        actions = [0] * self.n
        if source != "stay":
            try:
                actions, got = self.decider.decide(s.positions, theta=theta, x_l=x_l,
                                                   llm_actions=llm["actions"] if llm is not None else None)
                if got != source:   # cannot happen with the inputs passed; say so rather than hide it
                    self.get_logger().warning(f"step {s.step}: the decider acted on {got}, expected {source}")
                    source = got
            except (ValueError, RuntimeError) as exc:
                self.throttled["degraded"].warn(f"step {s.step} of episode {s.episode!r}: deciding on {source} "
                                                f"failed ({type(exc).__name__}: {exc}); every robot stays")
                missing = missing or source
                why = f"{why + '; ' if why else ''}deciding on {source} failed: {exc}"
                actions, source = [0] * self.n, "stay"
        actions = [int(a) for a in actions]
        if llm_use is None:   # sync: this step's own answer, or none
            llm_use = "fresh" if source in ("llm_nar", "llm") else "none"
            llm_age = 0 if llm_use == "fresh" else None
        if source == "stay":
            llm_use, llm_age = "none", None
        self.llm_use[llm_use] += 1
        self.pub_action.publish(to_json_msg({"episode": s.episode, "step": s.step, "actions": actions,
                                             "planner": "fusion", "stamp": s.stamp,
                                             "state": state_digest(s.positions)}))
        self.pub_decision.publish(to_json_msg({
            "episode": s.episode, "step": s.step, "mode": self.mode, "source": source, "actions": actions,
            "missing": missing.split("+") if missing else [], "waited_ms": waited_ms, "stamp": s.stamp,
            "timing": "realtime" if self.realtime else "sync", "llm": llm_use, "llm_age": llm_age,
            "llm_use_counts": dict(self.llm_use)}))
        age = f", {llm_age} step{'s' if llm_age != 1 else ''} old" if llm_use == "stale" else ""
        self.get_logger().info(f"step {s.step}: acted on {source} after {waited_ms:g} ms (LLM answer {llm_use}"
                               f"{age}): {actions}")
        if missing:
            self.pub_events.publish(to_json_msg({
                "event": "fusion_degraded", "episode": s.episode, "step": s.step, "stamp": self.now(),
                "source": self.get_name(), "missing": missing, "acted_on": source, "detail": why}))
            self.throttled["degraded"].warn(f"step {s.step} of episode {s.episode!r}: {why}; acted on "
                                            f"{'the ' + source.upper() + ' alone' if source != 'stay' else 'stay'}")


def main(args=None) -> int:
    return run(FusionNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
