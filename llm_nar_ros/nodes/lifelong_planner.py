"""lifelong_planner node: one lifelong planner (planners/lifelong.py) on the fleet's states. mapf/state in,
mapf/joint_action of the same step out.

The planner (parameter ``planner``: pibt, pibt_lns, nar, llm_nar, lacam, lacam_nar, cbs) is the one
``llm-nar lifelong`` runs offline, built by ``make_lifelong_planner``: the same code plans in both, and only the
execution differs. Each state's goals are its robots' current errands (a robot without a task, or offline, has
none: it holds its cell). Offline robots stay and no robot is sent into a blocked cell (core/offline.py), whatever
the planner proposes; a ``replan``-free answer is checked by the environment's rules like every other planner's.

llm_nar here runs the LLM, the GNN-NAR and the fusion in this one process (the embedded SmolLM2 by default); the
three-node pipeline (llm_prompter, gnn_nar, fusion) remains the episode mode's.

With the fleet's ``execution: tpg`` every state asks for a window, answered on ``mapf/window``
(nodes/window_reply.py): the windowed planners' search, the step policies rolled out in the pure rules.
"""

from __future__ import annotations

import time

from rclpy.node import Node
from std_msgs.msg import String

from ..core.errors import ConfigError
from ..core.messages import state_digest
from ..core.offline import lifelong_view, shield_actions
from ..core.step_gate import StepGate
from ..planners.lifelong import CBS_MAX_ROBOTS, LIFELONG_PLANNERS, make_lifelong_planner
from .common import (EVENTS_QOS, LATCHED_QOS, Throttled, declare, declare_fleet, parse_or_drop, run,
                     to_json_msg)
from .window_reply import WindowReply, mismatch, wants_window

WINDOWED = ("lacam", "lacam_nar", "cbs")


class LifelongPlannerNode(Node):
    def __init__(self):
        super().__init__("lifelong_planner")
        self.config = declare_fleet(self)
        self.name = declare(self, "planner", "pibt", "the lifelong planner: " + ", ".join(LIFELONG_PLANNERS),
                            choices=LIFELONG_PLANNERS)
        seed = declare(self, "seed", 0, "seed of the planner's tie-breaks and sampling", low=0, high=2**31 - 1)
        commit = declare(self, "commit", 5, "lacam, lacam_nar, cbs: steps of each window's plan committed before "
                         "replanning", low=1, high=10000)
        time_limit = declare(self, "time_limit_s", 0.0, "lacam, lacam_nar, cbs: search budget per window; pibt_lns: "
                             "LNS budget per step; seconds (0: the planner's default)", low=0.0, high=600.0)
        checkpoint = declare(self, "checkpoint", "", "nar, lacam_nar, llm_nar: GNN-NAR weights ('' = the shipped "
                             "ones)")
        if self.name == "cbs" and len(self.config.robots) > CBS_MAX_ROBOTS:
            raise ConfigError(f"parameter 'planner': cbs serves at most {CBS_MAX_ROBOTS} robots, this fleet has "
                              f"{len(self.config.robots)} (use pibt_lns, pibt or lacam)")
        options: dict = {}
        if self.name in WINDOWED:
            options["commit"] = commit
            if time_limit:
                options["time_limit_s"] = time_limit
        elif self.name == "pibt_lns" and time_limit:
            options["budget_s"] = time_limit
        if checkpoint and self.name in ("nar", "lacam_nar"):
            options["checkpoint"] = checkpoint
        if checkpoint and self.name == "llm_nar":
            options["nar_checkpoint"] = checkpoint
        try:
            self.planner = make_lifelong_planner(self.name, seed=seed, **options)
            # Built on the start cells now: weights that do not fit this map stop the node here, not at step 0.
            self.planner.reset(self.config.grid, self.config.starts)
        except (OSError, RuntimeError, ValueError) as exc:
            raise ConfigError(f"parameter 'planner': {self.name} cannot run on this fleet: {exc}") from None
        self.gate = StepGate(self.config.robots, self.config.grid, by_cells=True)
        self.throttled = Throttled(self)
        self.pub_action = self.create_publisher(String, "mapf/joint_action", LATCHED_QOS)
        self.pub_events = self.create_publisher(String, "mapf/events", EVENTS_QOS)
        self.windows = WindowReply(self) if self.config.execution == "tpg" else None
        self.create_subscription(String, "mapf/state", self.on_state, LATCHED_QOS)
        self.plan_seconds: list[float] = []
        self.get_logger().info(f"lifelong_planner ready: {len(self.config.robots)} robots, planner {self.name}, "
                               f"seed {seed}" + (f", commit {commit}" if self.name in WINDOWED else ""))

    def on_state(self, msg: String) -> None:
        state = parse_or_drop(self.throttled, "state", msg)
        if state is None:
            return
        gate = self.gate.admit(state)
        if gate.reason:
            self.throttled.warn(gate.reason)
        if not gate.go:
            return
        view = lifelong_view(state)
        if gate.new_episode:
            # From the state's cells, not the params' starts: a restarted planner joins a run where it is.
            self.planner.reset(self.config.grid, view.positions)
            self.pub_events.publish(to_json_msg({
                "event": "info", "episode": state["episode"], "step": state["step"], "source": "lifelong_planner",
                "stamp": self.get_clock().now().nanoseconds * 1e-9,
                "detail": f"lifelong planner {self.name} takes the run at step {state['step']}"}))
        why: dict = {}
        t0 = time.perf_counter()
        if wants_window(state) or self.windows is not None:
            if not self.windows or not wants_window(state):
                self.throttled.warn(mismatch(state, self.config.execution))
                return
            # execution tpg: a window (the windowed planners' search, the step policies rolled out), shielded.
            self.windows.answer(self.planner, state, self.config.grid, self.name)
            took = time.perf_counter() - t0
            self.gate.record(gate)
        else:
            proposed = self.planner.act(list(view.positions), list(view.goals), state["step"])
            took = time.perf_counter() - t0
            actions, why = shield_actions(self.config.grid, view.positions, proposed, view.offline, view.blocked)
            self.gate.record(gate)
            stamp = self.get_clock().now().nanoseconds * 1e-9
            self.pub_action.publish(to_json_msg({"episode": state["episode"], "step": state["step"],
                                                 "actions": actions, "planner": self.name, "stamp": stamp,
                                                 "state": state_digest(state["positions"])}))
        self.plan_seconds.append(took)
        if len(self.plan_seconds) % 100 == 0:
            recent = sorted(self.plan_seconds[-100:])
            self.get_logger().info(f"{self.name}: step {state['step']}, planning p50 {1e3 * recent[49]:.1f} ms, "
                                   f"p95 {1e3 * recent[94]:.1f} ms over the last 100 steps")
        if why:
            names = self.config.robots
            self.throttled.warn(f"step {state['step']}: kept off offline robots' cells: "
                                + "; ".join(f"{names[i]}: {w}" for i, w in sorted(why.items())))


def main(args=None) -> int:
    return run(LifelongPlannerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
