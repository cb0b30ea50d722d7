"""NaN or inf in X_L (mapf/nar/features) or Theta (mapf/llm/theta) at the real fusion node: the message is
dropped and counted (a ``dropped_message`` event naming the topic, the node's heartbeats), the step acts on
the other input once its wait runs out, exactly as the offline fusion decides on that input alone, and the
node goes on. Inputs and the node come from test_fusion.py (the shipped weights, the room's params).
"""

from __future__ import annotations

import json

import numpy as np
from std_msgs.msg import String

from llm_nar_ros.nodes.common import RELIABLE_QOS
from llm_nar_ros.nodes.feature_array import decode, encode
from test_fusion import (GOOD_ACTIONS, ROOM_STARTS, WAIT, Graph, Offline, features, llm_actions, state, theta,
                         weights)  # noqa: F401 (weights: the fixture)


def _spoilt(msg, value, row=1, column=3):
    """The same features message with one entry set to ``value``."""
    x = decode(msg)
    bad = x.x.copy()
    bad[row, column] = value
    return encode(bad, x.episode, x.step)


def _dropped(g, probe, topic: str) -> dict:
    """The fusion's first dropped_message event."""
    def drops():
        return [e for e in (json.loads(m.data) for m in g.events)
                if e["event"] == "dropped_message" and e["source"] == "fusion"]
    probe.spin_until(drops, WAIT, f"the fusion's dropped_message event for {topic}")
    return drops()[0]


def _counted_in_heartbeat(probe, beats) -> None:
    probe.spin_until(lambda: any(json.loads(b.data)["node"] == "/fusion" and json.loads(b.data)["dropped"] >= 1
                                 for b in beats), WAIT, "a heartbeat of the fusion counting the drop")


def test_an_x_l_with_nan_is_dropped_counted_and_the_step_acts_on_the_llm(launch, probe, weights):  # noqa: F811
    """The LLM may wait an hour, X_L one second: the NaN X_L must not count as X_L, so after nar_timeout_s the
    step acts on the LLM's actions alone (never on fused logits the NaN reached)."""
    nar_timeout = 1.0
    g = Graph(launch, probe, weights, "-p", "fusion:llm_timeout_s:=3600.0",
              "-p", f"fusion:nar_timeout_s:={nar_timeout}")
    beats = probe.collect(String, "mapf/heartbeat", RELIABLE_QOS)
    offline = Offline(weights)
    answer = llm_actions(0)
    g.send(state=state(0), features=_spoilt(features(0), np.nan), theta=theta(0), actions=answer)
    d = g.decision(1, what="the decision of step 0")
    assert (d["step"], d["source"], d["missing"]) == (0, "llm", ["nar"]), d
    assert d["waited_ms"] >= nar_timeout * 1e3, d
    assert d["actions"] == GOOD_ACTIONS == offline.act(ROOM_STARTS, "llm", llm=answer)
    drop = _dropped(g, probe, "mapf/nar/features")
    assert drop["detail"].startswith("mapf/nar/features: features: data has 1 non-finite values (NaN or inf)"), drop
    _counted_in_heartbeat(probe, beats)
    probe.spin_until(g.degraded, WAIT, "the fusion_degraded event")
    [degraded] = g.degraded()
    assert (degraded["missing"], degraded["acted_on"]) == ("nar", "llm") and "nar_timeout_s" in degraded["detail"]
    assert g.node.proc.poll() is None


def test_a_theta_with_inf_is_dropped_counted_and_the_step_acts_on_the_nar(launch, probe, weights):  # noqa: F811
    """X_L may wait an hour, the LLM one second: the Theta with inf is not fused, the step acts on the NAR alone
    (the same joint action as offline on this X_L alone)."""
    llm_timeout = 1.0
    g = Graph(launch, probe, weights, "-p", f"fusion:llm_timeout_s:={llm_timeout}",
              "-p", "fusion:nar_timeout_s:=3600.0")
    beats = probe.collect(String, "mapf/heartbeat", RELIABLE_QOS)
    offline = Offline(weights)
    x0 = features(0)
    g.send(state=state(0), features=x0, theta=_spoilt(theta(0), np.inf, row=2, column=0), actions=llm_actions(0))
    d = g.decision(1, what="the decision of step 0")
    assert (d["step"], d["source"], d["missing"]) == (0, "nar", ["llm"]), d
    assert d["waited_ms"] >= llm_timeout * 1e3, d
    assert d["actions"] == offline.act(ROOM_STARTS, "nar", x_l=x0)
    drop = _dropped(g, probe, "mapf/llm/theta")
    assert drop["detail"].startswith("mapf/llm/theta: features: data has 1 non-finite values (NaN or inf)"), drop
    _counted_in_heartbeat(probe, beats)
    assert g.node.proc.poll() is None
