"""expert node: the CBS planner, LaCAM* where CBS gives up. mapf/state in, mapf/joint_action of the same step out.

With ``planner: cbs`` (the default) CBS plans optimally while it finds a plan within ``time_limit_s``; once it
does not (a large fleet), the node plans with LaCAM* for the rest of the episode (``fallback: lacam``, budget
``lacam_time_limit_s``: the first plan comes in well under a second, the rest of the budget refines it). With
``planner: lacam`` or ``lacam_nar`` (LaCAM* whose PIBT moves the GNN-NAR orders, weights ``checkpoint``) it
plans with the search from the start. Either way it plans once and follows the plan, replanning from the
robots' cells when they are not where the plan has them. An ``info`` event says which planner made the first
plan, every ``replan`` event says which made the new one.

Beside each joint action it publishes the rest of its whole plan on ``mapf/plan`` (latched), for
viewers: fleet_view draws each robot's planned path. Nothing acts on it. With the fleet's ``execution: tpg`` it
answers every state with a window on ``mapf/window`` instead (nodes/window_reply.py): the whole rest of its plan,
or a new search from the state's cells when the robots are off it (LaCAM*: its first plan, no refinement).
"""

from __future__ import annotations

from dataclasses import replace

from rclpy.node import Node
from std_msgs.msg import String

from ..core.cbs import CBSOptions
from ..core.lacam import LaCAMOptions
from ..core.messages import state_digest
from ..core.step_gate import StepGate
from ..planners.expert import ExpertPlanner
from ..planners.lacam import CbsThenLacamPlanner, LacamPlanner
from .common import (LATCHED_QOS, EVENTS_QOS, Throttled, declare, declare_fleet, parse_or_drop, run,
                     to_json_msg)
from .window_reply import WindowReply, mismatch, wants_window


class ExpertNode(Node):
    def __init__(self):
        super().__init__("expert")
        self.config = declare_fleet(self)
        time_limit = declare(self, "time_limit_s", 5.0, "CBS time budget per (re)plan, seconds (live: from the "
                             "next plan on)", low=0.01, high=600.0, live=self._set_time_limit)
        self.fallback = declare(self, "fallback", "lacam", "planner once CBS finds no plan within its budget: "
                                "lacam (complete, any fleet size) or none (the robots stay)",
                                choices=("lacam", "none"))
        lacam_limit = declare(self, "lacam_time_limit_s", 2.0, "LaCAM* budget per (re)plan, seconds: its first "
                              "plan, then refinement (live: from the next plan on)", low=0.05, high=600.0,
                              live=self._set_lacam_time_limit)
        self.search = declare(self, "planner", "cbs", "cbs (optimal; `fallback` where it finds no plan), lacam "
                              "or lacam_nar (LaCAM*, with the GNN-NAR ordering its moves) from the first plan on",
                              choices=("cbs", "lacam", "lacam_nar"))
        checkpoint = declare(self, "checkpoint", "", "planner lacam_nar: GNN-NAR weights ('' = the shipped ones)")
        threads = declare(self, "threads", 1, "planner lacam_nar: torch threads", low=1, high=64)
        cbs = CBSOptions(time_limit_s=time_limit)
        # execution tpg: no robot starts a move while a window is asked for, so a new search (a robot held on its
        # way, a stalled plan) answers with LaCAM*'s first plan, not after refining for its whole budget.
        lacam = LaCAMOptions(time_limit_s=lacam_limit, anytime=self.config.execution != "tpg")
        if self.search != "cbs":
            self.planner = LacamPlanner(lacam, guided=self.search == "lacam_nar", checkpoint=checkpoint or None,
                                        threads=threads)
        elif self.fallback == "lacam":
            self.planner = CbsThenLacamPlanner(cbs, lacam)
        else:
            self.planner = ExpertPlanner(cbs)
        # The same step with other cells is answered again (a forged state of this step must not leave the
        # real one unanswered); the same step with the same cells is a repeat (latched, or a restart).
        self.gate = StepGate(self.config.robots, self.config.grid, by_cells=True)
        self.throttled = Throttled(self)
        self.pub_action = self.create_publisher(String, "mapf/joint_action", LATCHED_QOS)
        self.pub_events = self.create_publisher(String, "mapf/events", EVENTS_QOS)
        self.pub_plan = self.create_publisher(String, "mapf/plan", LATCHED_QOS)
        self.windows = WindowReply(self) if self.config.execution == "tpg" else None
        self.create_subscription(String, "mapf/state", self.on_state, LATCHED_QOS)
        if self.search == "cbs":
            self.get_logger().info(f"expert ready: {len(self.config.robots)} robots, CBS budget {time_limit} s, "
                                   f"fallback {self.fallback}"
                                   + (f" ({lacam_limit} s)" if self.fallback == "lacam" else ""))
        else:
            self.get_logger().info(f"expert ready: {len(self.config.robots)} robots, planner {self.search}, "
                                   f"LaCAM* budget {lacam_limit} s")

    def _set_time_limit(self, seconds: float) -> None:
        if not isinstance(self.planner, LacamPlanner):  # a CBS budget; LaCAM* alone has none
            self.planner.options = replace(self.planner.options, time_limit_s=seconds)

    def _set_lacam_time_limit(self, seconds: float) -> None:
        if isinstance(self.planner, CbsThenLacamPlanner):
            self.planner.lacam_options = replace(self.planner.lacam_options, time_limit_s=seconds)
        elif isinstance(self.planner, LacamPlanner):
            self.planner.options = replace(self.planner.options, time_limit_s=seconds)

    def _which(self) -> str:
        """Which planner made the current plan, with its figures, for events."""
        r = self.planner.last_result
        if r is None or not r.solved:
            return "no plan"
        if isinstance(self.planner, LacamPlanner):
            what = "LaCAM* guided by the GNN-NAR" if self.planner.guided else "LaCAM*"
            return (f"{what}: first plan after {r.first_solution_s:.2f} s, sum of costs {r.first_soc} -> {r.soc} "
                    f"in {r.runtime_s:.2f} s")
        if getattr(self.planner, "used", "cbs") == "lacam":
            return (f"LaCAM* (CBS found none within {self.planner.options.time_limit_s} s): first plan after "
                    f"{r.first_solution_s:.2f} s, sum of costs {r.first_soc} -> {r.soc} in {r.runtime_s:.2f} s")
        return f"CBS (optimal): sum of costs {r.soc} in {r.runtime_s:.2f} s"

    def on_state(self, msg: String) -> None:
        state = parse_or_drop(self.throttled, "state", msg)
        if state is None:
            return
        gate = self.gate.admit(state)
        if gate.reason:
            self.throttled.warn(gate.reason)
        if not gate.go:   # dropped, a repeat, or done
            return
        stamp = self.get_clock().now().nanoseconds * 1e-9
        if gate.new_episode:
            self.planner.reset(self.config.instance)
            self.pub_events.publish(to_json_msg({"event": "info", "episode": state["episode"],
                                                 "step": state["step"], "stamp": stamp, "source": "expert",
                                                 "detail": f"planned with {self._which()}"}))
        replans = self.planner.replans
        if wants_window(state) or self.windows is not None:
            if not self.windows or not wants_window(state):
                self.throttled.warn(mismatch(state, self.config.execution))
                return
            self.windows.answer(self.planner, state, self.config.grid, "expert", whole_plan=True)
            self.gate.record(gate)
            self._report_replan(state, stamp, replans)
            return
        actions = self.planner.act([tuple(p) for p in state["positions"]], state["step"])
        self.gate.record(gate)
        self.pub_action.publish(to_json_msg({"episode": state["episode"], "step": state["step"],
                                             "actions": actions, "planner": "expert", "stamp": stamp,
                                             "state": state_digest(state["positions"])}))
        paths = self.planner.remaining_paths(state["step"])
        if paths is not None:
            self.pub_plan.publish(to_json_msg({"episode": state["episode"], "step": state["step"],
                                               "planner": "expert", "paths": [[list(c) for c in p] for p in paths],
                                               "stamp": stamp, "state": state_digest(state["positions"])}))
        self._report_replan(state, stamp, replans)

    def _report_replan(self, state: dict, stamp: float, replans: int) -> None:
        if self.planner.replans > replans:
            detail = (f"replanned from the current cells with {self._which()}" if self.planner.paths is not None
                      else "no plan within the budget: all robots stay")
            self.pub_events.publish(to_json_msg({"event": "replan", "episode": state["episode"],
                                                 "step": state["step"], "stamp": stamp, "source": "expert",
                                                 "detail": detail}))


def main(args=None) -> int:
    return run(ExpertNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
