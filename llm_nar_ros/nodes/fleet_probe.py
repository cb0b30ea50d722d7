"""fleet_probe: is another graph already running on this ROS domain? (scripts/bringup.sh asks before it starts)

Listens for ``probe_s`` wall seconds (DDS discovery takes up to a few seconds) for heartbeats on
mapf/heartbeat and for nodes in the ROS graph, and exits 2 with one ``error:`` line naming them when a node
of ``names`` (in this namespace) is found, or any heartbeat of another fleet whose node has one of those
names; 0 when the domain is free of them. It ends early as soon as it finds one.
"""

from __future__ import annotations

import sys
import time

from rclpy.node import Node
from std_msgs.msg import String

from ..core.errors import ConfigError
from ..core.messages import MessageError, max_bytes, parse
from .common import HEARTBEAT_TOPIC, RELIABLE_QOS, declare, params_source, run, stop_requested


class FleetProbe(Node):
    def __init__(self):
        super().__init__("fleet_probe")
        self.names = [n for n in declare(self, "names", [""], "node names a new graph will use") if n]
        if not self.names:
            raise ConfigError(f"{params_source(self)}: parameter 'names': must name at least one node "
                              "(e.g. -p 'names:=[dispatcher,grid_state]')")
        # 5 s: DDS discovery took 1 to 3 s in a good share of joins here, and a graph heard too late is a second
        # graph on the same topics (a 2 s probe missed a running one in a CI run). It ends at the first find.
        self.probe_s = declare(self, "probe_s", 5.0, "how long to listen, wall seconds", low=0.0, high=60.0)
        self.fleet = declare(self, "fleet_id", "", "fleet id of the graph about to start")
        self.found: dict[str, str] = {}
        self.create_subscription(String, HEARTBEAT_TOPIC, self.on_beat, RELIABLE_QOS)

    def on_beat(self, msg: String) -> None:
        try:
            # The heartbeat schema and size bound, as every watcher reads them: a malformed beat (deep nesting
            # included) is not a node.
            beat = parse("heartbeat", msg.data, max_bytes("heartbeat", 1))
        except MessageError:
            return
        name = str(beat["node"]).rsplit("/", 1)[-1]
        if name in self.names:
            self.found[str(beat["node"])] = f"fleet {beat.get('fleet')!r}, pid {beat.get('pid')}"

    def graph_nodes(self) -> None:
        ns = self.get_namespace().rstrip("/")
        for name, namespace in self.get_node_names_and_namespaces():
            if name in self.names and namespace.rstrip("/") == ns:
                self.found.setdefault(f"{ns}/{name}", "no heartbeat")

    def probe(self) -> None:
        from rclpy.executors import SingleThreadedExecutor

        executor = SingleThreadedExecutor()
        executor.add_node(self)
        deadline = time.monotonic() + self.probe_s
        while time.monotonic() < deadline and not self.found and not stop_requested():
            executor.spin_once(timeout_sec=0.05)
            self.graph_nodes()
        if self.found:
            where = "; ".join(f"{n} ({why})" for n, why in sorted(self.found.items()))
            print(f"error: another graph runs on this ROS domain with the same node names: {where}. Stop it, or "
                  "use another ROS_DOMAIN_ID (--domain) or namespace", file=sys.stderr, flush=True)
            raise SystemExit(2)
        self.get_logger().info(f"no other graph of {', '.join(self.names)} on this domain ({self.probe_s} s)")


def main(args=None) -> int:
    try:
        return run(FleetProbe, args, body=lambda node: node.probe(), heartbeat=False)
    except SystemExit as exc:
        import rclpy

        rclpy.try_shutdown()
        return int(exc.code or 0)


if __name__ == "__main__":
    raise SystemExit(main())
