"""fleet_probe as an installed process over real DDS: malformed heartbeats are not nodes, and never a crash."""

from __future__ import annotations

import json

from std_msgs.msg import String

from llm_nar_ros.nodes.common import HEARTBEAT_TOPIC, RELIABLE_QOS

WAIT = 60.0  # s: deadline of every wait, reached only when something is broken


def test_malformed_heartbeats_are_not_nodes_and_a_real_one_of_another_fleet_is(probe, launch):
    """A kilobyte of brackets (inside every size bound, deeper than Python's JSON parser goes) and a beat without
    its fields: the probe neither crashes nor takes them for a node; a well-formed beat of another fleet's
    /dispatcher is then found: exit 2 naming it."""
    node = launch("fleet_probe", "-p", "probe_s:=60.0", "-p", "names:=[dispatcher]")
    pub = probe.node.create_publisher(String, HEARTBEAT_TOPIC, RELIABLE_QOS)
    probe.wait_for_subscriber(pub, timeout=WAIT)
    for text in ("[" * 1100, json.dumps({"node": "/dispatcher"}), "not json"):
        pub.publish(String(data=text))
    beat = {"fleet": "rival", "node": "/dispatcher", "pid": 1, "host": "", "seq": 0, "stamp": 0.0, "dropped": 0}
    # The bad ones first: the probe ends at its first find, so a crash on them shows as exit 1 before this one.
    sent = []

    def found() -> bool:
        if node.proc.poll() is not None:
            return True
        if not sent or len(sent) < 50:
            sent.append(pub.publish(String(data=json.dumps(beat))))
        return False

    probe.spin_until(found, WAIT, "fleet_probe to end")
    code = node.proc.wait(timeout=WAIT)
    out = node.output()
    assert code == 2 and "Traceback" not in out and "RecursionError" not in out, out
    assert "/dispatcher" in out and "rival" in out, out
