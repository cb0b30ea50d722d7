"""gnn_nar node: GNN-NAR inference. mapf/state in; X_L and the NAR's actions of the same step out.

Publishes, for every new (episode, step) that is not done:

- ``mapf/nar/features`` (std_msgs/Float32MultiArray, latched): X_L, agents x feature_dim, in the layout of
  ``nodes.feature_array`` (the episode and step ride in the label of a trailing size-1 dimension);
- ``mapf/nar/proposal`` (std_msgs/String JSON, latched, ``msg_schemas/mapf_nar_proposal.schema.json``):
  the actions proposed by the acting mode and those left after the conflict rules, with the inference time;
- with ``drive:=true`` also ``mapf/joint_action`` (exactly as the expert node does), so the fleet runs on
  the NAR alone.

A checkpoint that is missing, unreadable or does not fit (its weights, or this fleet's map) stops the node at
start-up with ``error: <file>: ...`` (exit 2). A state with a robot off the map or on an obstacle is dropped
with a throttled warning naming the robot.
"""

from __future__ import annotations

from rclpy.node import Node
from std_msgs.msg import Float32MultiArray, String

from ..core.errors import ConfigError, MapError
from ..core.messages import state_digest
from ..core.step_gate import StepGate
from ..nar.acting import ACTING_MODES
from ..nar.checkpoint import DEFAULT_CHECKPOINT, CheckpointError
from ..planners.nar import NarPlanner
from .common import LATCHED_QOS, Throttled, declare, declare_fleet, params_source, parse_or_drop, run, to_json_msg
from .feature_array import encode
from .window_reply import WindowReply, mismatch, wants_window

FEATURES_TOPIC = "mapf/nar/features"
PROPOSAL_TOPIC = "mapf/nar/proposal"


class GnnNarNode(Node):
    def __init__(self):
        super().__init__("gnn_nar")
        self.config = declare_fleet(self)
        checkpoint = declare(self, "checkpoint", str(DEFAULT_CHECKPOINT),
                             "GNN-NAR checkpoint file (llm-nar train-nar writes one); default: the shipped weights")
        acting = declare(self, "acting", "shielded", "how actions come from the network's scores: greedy, "
                         "sample (seeded softmax) or shielded (PIBT collision shielding)", choices=ACTING_MODES)
        seed = declare(self, "seed", 0, "seed of the sampling generator (reset each episode)", low=0, high=2**31 - 1)
        threads = declare(self, "threads", 1, "torch CPU threads for inference (0: torch's default)",
                          low=0, high=256)
        self.drive = declare(self, "drive", False, "also publish mapf/joint_action: the fleet runs on the NAR alone")
        if not checkpoint:
            raise ConfigError(f"{params_source(self)}: parameter 'checkpoint': empty path")
        try:
            self.planner = NarPlanner(checkpoint, acting=acting, seed=seed, threads=threads)
        except CheckpointError as exc:
            raise ConfigError(f"parameter 'checkpoint': {exc}") from None
        # One forward pass on the start state: a checkpoint that cannot run on this fleet fails here, not at
        # step 0, and the first real step does not pay torch's warm-up.
        try:
            self.planner.reset(self.config.instance)
            _, x_l = self.planner.infer(self.config.instance.starts)
        except (RuntimeError, ValueError) as exc:
            raise ConfigError(f"parameter 'checkpoint': {checkpoint}: does not run on this fleet's "
                              f"{self.config.instance.grid.width}x{self.config.instance.grid.height} map "
                              f"({type(exc).__name__}: {exc})") from None
        self.acting = acting
        # The same step with other cells is answered again (a forged state of this step must not leave the
        # real one unanswered); the same step with the same cells is a repeat (latched, or a restart). The
        # cells are checked by the planner (MapError), which names what is wrong with them.
        self.gate = StepGate(self.config.robots, self.config.grid, by_cells=True)
        self.throttled = Throttled(self)
        self.pub_features = self.create_publisher(Float32MultiArray, FEATURES_TOPIC, LATCHED_QOS)
        self.pub_proposal = self.create_publisher(String, PROPOSAL_TOPIC, LATCHED_QOS)
        self.pub_action = (self.create_publisher(String, "mapf/joint_action", LATCHED_QOS) if self.drive
                           else None)
        self.windows = WindowReply(self) if self.config.execution == "tpg" and self.drive else None
        self.create_subscription(String, "mapf/state", self.on_state, LATCHED_QOS)
        self.get_logger().info(f"gnn_nar ready: {len(self.config.robots)} robots, checkpoint {checkpoint}, "
                               f"acting {acting}, X_L {x_l.shape[1]} wide, "
                               f"{'driving the fleet' if self.drive else 'not driving'}")

    def on_state(self, msg: String) -> None:
        state = parse_or_drop(self.throttled, "state", msg)
        if state is None:
            return
        gate = self.gate.admit(state)
        if gate.reason:
            self.throttled.warn(gate.reason)
        if not gate.go:   # dropped, a repeat, or done
            return
        episode, step = state["episode"], state["step"]
        stamp = self.get_clock().now().nanoseconds * 1e-9
        if gate.new_episode:
            self.planner.reset(self.config.instance)
        if wants_window(state) or self.windows is not None:
            # execution tpg: the NAR rolled out for a window (nodes/window_reply.py), when it drives the fleet.
            if not self.windows or not wants_window(state):
                self.throttled.warn(mismatch(state, self.config.execution) if self.drive or not wants_window(state)
                                    else "a state asks for a window: only a driving gnn_nar (drive: true) answers")
                return
            try:
                self.windows.answer(self.planner, state, self.config.grid, "nar")
            except MapError as exc:
                self.throttled.warn(f"dropped mapf/state of episode {episode!r} step {step}: {exc}")
                return
            self.gate.record(gate)
            return
        try:
            actions = self.planner.act([tuple(p) for p in state["positions"]], step)
        except MapError as exc:
            robot = (f"robot '{self.config.robots[exc.agent]}'" if exc.agent is not None
                     and 0 <= exc.agent < len(self.config.robots) else "a robot")
            self.throttled.warn(f"dropped mapf/state of episode {episode!r} step {step}: {robot}: {exc}")
            return
        self.gate.record(gate)   # only once answered: after a MapError the same state is tried again
        actions = [int(a) for a in actions]
        self.pub_features.publish(encode(self.planner.last_features, episode, step))
        self.pub_proposal.publish(to_json_msg({
            "episode": episode, "step": step, "planner": "nar", "acting": self.acting, "actions": actions,
            "proposed": [int(a) for a in self.planner.last_proposal],
            "inference_ms": round(self.planner.last_inference_s * 1e3, 3), "stamp": stamp}))
        if self.pub_action is not None:
            self.pub_action.publish(to_json_msg({"episode": episode, "step": step, "actions": actions,
                                                 "planner": "nar", "stamp": stamp,
                                                 "state": state_digest(state["positions"])}))


def main(args=None) -> int:
    return run(GnnNarNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
