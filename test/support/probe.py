"""An rclpy node inside a test, with waits that poll its executor (never a fixed sleep): the ``probe`` fixture of
test/nodes, and the whole-graph tests' hands on a running graph."""

from __future__ import annotations

import time


class Probe:
    """An rclpy node inside the test, with waits that poll the executor instead of sleeping."""

    def __init__(self, name: str):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.rclpy = rclpy
        rclpy.init()
        self.node = Node(name)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout: float = 20.0, what: str = "condition") -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.02)

    def collect(self, msg_type, topic: str, qos=10) -> list:
        box: list = []
        self.node.create_subscription(msg_type, topic, box.append, qos)
        return box

    def wait_for_publisher(self, topic: str, timeout: float = 20.0) -> None:
        self.spin_until(lambda: self.node.count_publishers(topic) > 0, timeout, f"a publisher on {topic}")

    def wait_for_subscriber(self, publisher, timeout: float = 20.0) -> None:
        self.spin_until(lambda: publisher.get_subscription_count() > 0, timeout,
                        f"a subscriber on {publisher.topic_name}")

    def get_parameters(self, node: str, *names: str, timeout: float = 60.0) -> list:
        """The values of ``names`` of ``node`` (fully qualified) through its get_parameters service, as
        ``ros2 param get`` reads them (rclpy Parameter values; None for a parameter the node does not have)."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        client = self.node.create_client(GetParameters, f"{node}/get_parameters")
        try:
            self.spin_until(client.service_is_ready, timeout, f"the service {node}/get_parameters")
            future = self._call(client, GetParameters.Request(names=list(names)), timeout, f"{node}/get_parameters")
            return [parameter_value_to_python(v) for v in future.result().values]
        finally:
            self.node.destroy_client(client)

    def _call(self, client, request, timeout: float, what: str):
        """The first answered of ``request``, sent again every 5 s until one is answered: a ready service only
        means this client has found the server, which may not have found the client's reply reader yet (Fast
        DDS then drops the reply). The requests used here change nothing more when repeated."""
        futures: list = []
        last = [-1e9]

        def answered() -> bool:
            if time.monotonic() - last[0] >= 5.0:
                last[0] = time.monotonic()
                futures.append(client.call_async(request))
            return any(f.done() for f in futures)

        self.spin_until(answered, timeout, f"the answer of {what}")
        return next(f for f in futures if f.done())

    def set_parameters(self, node: str, timeout: float = 60.0, **values) -> list:
        """Set parameters of ``node`` (fully qualified) through its set_parameters service, as
        ``ros2 param set`` does; the results (``successful``, ``reason``), one per parameter."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        client = self.node.create_client(SetParameters, f"{node}/set_parameters")
        try:
            self.spin_until(client.service_is_ready, timeout, f"the service {node}/set_parameters")
            request = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                        for k, v in values.items()])
            return list(self._call(client, request, timeout, f"{node}/set_parameters").result().results)
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()
