"""The planner side of ``execution: tpg``: a state that asks for a window (``"execution": "tpg"``) is answered on
``mapf/window`` with the planner's window (planners/window.py: a search planner's own paths, a step policy
rolled out in the pure rules; with ``pinned`` robots the others routed round them: planners/window.plan_around),
shielded (core/offline.shield_window) for the robots a lifelong state lists offline (they stay), the cells it
blocks (nobody enters them) and rotations (robots moving round a cycle in one step wait: each would enter an
occupied cell). The message is mapf/plan's (msg_schemas/mapf_plan.schema.json); grid_state executes it as a
temporal plan graph (core/tpg_clock.py)."""

from __future__ import annotations

from rclpy.node import Node
from std_msgs.msg import String

from ..core.messages import state_digest
from ..core.offline import lifelong_view, shield_window
from ..core.tpg_clock import WINDOW_TOPIC
from ..planners.window import plan_around, plan_window
from .common import LATCHED_QOS, to_json_msg

DEFAULT_WINDOW = 16   # plan steps, when a tpg state does not say
WHOLE_PLAN = 100_000  # plan steps: longer than any one-shot plan (t_max is 3 x the map side)


def wants_window(state: dict) -> bool:
    """The state asks for a window rather than a joint action."""
    return state.get("execution") == "tpg"


def mismatch(state: dict, execution: str) -> str:
    """The warning for a state of the other execution (another graph's, or a params file that differs)."""
    return (f"dropped mapf/state of episode {state['episode']!r} step {state['step']}: its execution is "
            f"{state.get('execution', 'lockstep')!r}, this node's (the fleet's `execution`) is {execution!r}")


def window_payload(planner, state: dict, grid, name: str, stamp: float, whole_plan: bool = False) -> dict:
    """The mapf/window payload of ``planner`` for ``state`` (a validated mapf/state asking for a window).
    ``whole_plan``: a one-shot search hands over its whole plan, however long the window asked for (the graph
    then needs no next window unless a robot is held or the plan stalls)."""
    view = lifelong_view(state)
    goals = view.goals if state.get("mode") == "lifelong" else None
    length = WHOLE_PLAN if whole_plan else int(state.get("window", DEFAULT_WINDOW))
    paths = None
    if state.get("pinned"):
        # Robots held on their way: the others routed round them (None: no such window, the plain one then).
        robots = list(state["robots"])
        pinned = {robots.index(p["robot"]): [tuple(c) for c in p["cells"]] for p in state["pinned"]
                  if p["robot"] in robots}
        paths = plan_around(planner, view.positions, goals if goals is not None else view.goals, state["step"],
                            length, grid, pinned)
    if paths is None:
        paths = plan_window(planner, view.positions, goals, state["step"], length, grid)
    # No rotation either: the robots of a cycle would each drive into an occupied cell (they wait instead).
    paths = shield_window(grid, paths, view.offline, view.blocked, no_rotations=True)
    return {"episode": state["episode"], "step": state["step"], "planner": name,
            "paths": [[list(c) for c in p] for p in paths], "stamp": stamp, "state": state_digest(state["positions"])}


class WindowReply:
    """A planner node's mapf/window publisher (made only when the fleet's execution is tpg)."""

    def __init__(self, node: Node):
        self.node = node
        self.pub = node.create_publisher(String, WINDOW_TOPIC, LATCHED_QOS)

    def answer(self, planner, state: dict, grid, name: str, whole_plan: bool = False) -> dict:
        stamp = self.node.get_clock().now().nanoseconds * 1e-9
        payload = window_payload(planner, state, grid, name, stamp, whole_plan)
        self.pub.publish(to_json_msg(payload))
        return payload
