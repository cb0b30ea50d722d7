"""common.run's signal handling in a real process: a SIGTERM that lands inside a finalizer still ends the node.

The regression: the handler used to raise KeyboardInterrupt, and when the signal arrived while Python ran a
``__del__`` (rclpy's Future.__del__ in CI) the exception was printed as "Exception ignored" and lost; the
dispatcher then never exited. Here a node's timer drops an object whose finalizer signals its own process and
keeps running Python code, so the handler runs inside the finalizer every time.
"""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap

from llm_nar_ros.domains import BLOCKS, domain

NODE = textwrap.dedent("""
    import os, signal, sys, time
    from rclpy.node import Node
    from llm_nar_ros.nodes.common import run

    class SignalsInFinalizer:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGTERM)
            end = time.monotonic() + 0.2
            while time.monotonic() < end:   # Python code runs: the handler is called in here
                pass

    class Victim(Node):
        def __init__(self):
            super().__init__("signals_in_finalizer")
            print(f"on domain {self.context.get_domain_id()}, discovery "
                  f"{os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')}", flush=True)
            self.ticks = 0
            self.create_timer(0.05, self.tick)

        def tick(self):
            self.ticks += 1
            if self.ticks == 3:
                SignalsInFinalizer()   # dropped at once: its __del__ runs inside this callback

        def on_shutdown(self):
            print("on_shutdown ran", flush=True)

    sys.exit(run(Victim, heartbeat=False))
""")


def test_sigterm_inside_a_finalizer_still_stops_the_node(tmp_path, ros_env):
    script = tmp_path / "victim.py"
    script.write_text(NODE)
    # Generous: only a node that never exits (the bug) takes anywhere near this long. The node runs on this
    # test's domain (ros_env: the per-run tests-nodes block, localhost discovery), like every node of a test.
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, env=ros_env,
                          cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    # The per-run block of node tests (llm_nar_ros.domains), never the default domain 0 of a user's fleet.
    block = {domain("tests-nodes", i) for i in range(BLOCKS["tests-nodes"][1])}
    [(on, discovery)] = re.findall(r"^on domain (\d+), discovery (\S+)$", done.stdout, re.M)
    assert int(on) == int(ros_env["ROS_DOMAIN_ID"]) and int(on) in block and discovery == "LOCALHOST", done.stdout
    assert "on_shutdown ran" in done.stdout
    assert "Exception ignored" not in done.stderr, done.stderr
