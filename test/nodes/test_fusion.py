"""fusion node over real DDS, its inputs published by hand.

The node runs on the shipped weights (its defaults: llm_nar_ros/weights/fusion.pt and gnn_nar.pt), and every
joint action it decides is the offline ``planners.llm_nar.FusionDecider``'s on the same state, X_L and Theta
(the same weights, the params file's acting and seed), in the same order of decisions. Waits are judged on
the node's own ``waited_ms`` (from the state's arrival), as lower bounds only: how much later a decision
comes depends on the machine's load.
"""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from std_msgs.msg import Float32MultiArray, String

from llm_nar_ros.core.messages import validate
from llm_nar_ros.core.params_file import read_params
from llm_nar_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS
from llm_nar_ros.nodes.feature_array import decode, encode
from support.fleet_inputs import state_message

ROOT = Path(__file__).resolve().parents[2]
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"
ROOM_STARTS = [(0, 0), (4, 0), (0, 3), (4, 3)]
INSTALLED = (ROOT / "install/llm_nar_ros/lib" / f"python{sys.version_info.major}.{sys.version_info.minor}"
             / "site-packages/llm_nar_ros/weights")   # the node's default checkpoints
MOVED = [(0, 1), (3, 0), (1, 3), (4, 2)]
GOOD_ACTIONS = [1, 3, 4, 2]          # up, left, right, down: legal and conflict-free from ROOM_STARTS
NAR_DIM = 128
WAIT = 60.0                          # s: deadline of every wait, reached only when something is broken


@pytest.fixture(scope="module")
def weights():
    """The shipped (fusion, GNN-NAR) checkpoints, the node's defaults: onehot Theta 6 wide, X_L NAR_DIM wide."""
    from llm_nar_ros.fusion.checkpoint import DEFAULT_CHECKPOINT, load_fusion
    from llm_nar_ros.nar.checkpoint import DEFAULT_CHECKPOINT as NAR_CHECKPOINT

    model, _ = load_fusion(DEFAULT_CHECKPOINT)
    assert (model.cfg.theta_kind, model.cfg.theta_dim, model.cfg.nar_dim) == ("onehot", 6, NAR_DIM)
    return DEFAULT_CHECKPOINT, NAR_CHECKPOINT


class Offline:
    """The offline fusion on the shipped weights, fed the decisions the node made, in order: ``act`` gives the
    joint action the node must have published for the same state and inputs (the shield's priorities and the
    acting generator carry over from step to step, so every decision of the episode goes through here)."""

    def __init__(self, weights, mode="llm_nar"):
        from llm_nar_ros.fusion.checkpoint import load_fusion
        from llm_nar_ros.planners.llm_nar import FusionDecider
        from llm_nar_ros.planners.nar import NarPlanner

        doc, cfg = read_params(ROOM)
        opts = doc["/**/fusion"]["ros__parameters"]
        fusion, nar = weights
        model, _ = load_fusion(fusion)
        planner = NarPlanner(nar, acting=opts["acting"], seed=opts["seed"], threads=opts["threads"])
        self.decider = FusionDecider(model, planner, mode)
        self.decider.reset(cfg.instance)

    def act(self, positions, source, theta=None, x_l=None, llm=None) -> list[int]:
        """The decision on ``source`` from these inputs (Float32MultiArray / llm_actions messages), as the node's."""
        if source == "stay":
            return [0] * len(positions)
        got, used = self.decider.decide(positions, theta=decode(theta).x if theta is not None else None,
                                        x_l=decode(x_l).x if x_l is not None else None,
                                        llm_actions=json.loads(llm.data)["actions"] if llm is not None else None)
        assert used == source
        return got


def features(step, agents=4, width=NAR_DIM, episode="ep-1"):
    """Made-up X_L of a step (seeded by it): what the fusion does with any X_L of the right shape."""
    return encode(np.random.default_rng(step).normal(size=(agents, width)).astype(np.float32), episode, step)


def nar_features(step, positions, episode="ep-1"):
    """The X_L gnn_nar publishes for this state: the shipped GNN-NAR's, computed here."""
    from llm_nar_ros.nar.checkpoint import DEFAULT_CHECKPOINT
    from llm_nar_ros.planners.nar import NarPlanner

    if not _NAR:
        _NAR.append(NarPlanner(DEFAULT_CHECKPOINT, threads=1))
        _NAR[0].reset(read_params(ROOM)[1].instance)
    return encode(_NAR[0].infer(positions)[1], episode, step)


_NAR: list = []


def theta(step, actions=GOOD_ACTIONS, width=6, episode="ep-1"):
    x = np.zeros((len(actions), width), np.float32)
    x[np.arange(len(actions)), actions] = 1.0
    x[:, 5 % width] = 1.0
    return encode(x, episode, step)


def llm_actions(step, actions=GOOD_ACTIONS, episode="ep-1", fallback=False):
    n = len(actions)
    payload = {"episode": episode, "step": step, "planner": "llm", "actions": [0] * n if fallback else list(actions),
               "valid": [not fallback] * n, "invalid": n if fallback else 0,
               "reasons": ["no answer" if fallback else None] * n,
               "reply": None if fallback else "\n".join(f"Agent {i + 1}: x" for i in range(n)),
               "reset_before": False, "round": 1, "fallback": fallback,
               "error": "no complete reply within 10 s" if fallback else "", "latency_ms": 5.0,
               "backend": "embedded", "stamp": 0.0}
    return String(data=json.dumps(validate("llm_actions", payload)))


class Graph:
    """The node under test and the probe's publishers and collected outputs."""

    def __init__(self, launch, probe, weights, *overrides):
        # No checkpoints given: the node's defaults, the shipped weights of the installed package.
        # Node-targeted overrides: the params file's fusion section would win over a plain -p.
        # The paper's sync timing unless a test asks for realtime (a later -p of the same name wins).
        self.node = launch("fusion", "-p", "fusion:timing:=sync", *overrides, params=ROOM)
        self.probe = probe
        self.actions = probe.collect(String, "mapf/joint_action", LATCHED_QOS)
        self.decisions = probe.collect(String, "mapf/fusion/decision", RELIABLE_QOS)
        self.events = probe.collect(String, "mapf/events", RELIABLE_QOS)
        self.pub = {"state": probe.node.create_publisher(String, "mapf/state", LATCHED_QOS),
                    "features": probe.node.create_publisher(Float32MultiArray, "mapf/nar/features", LATCHED_QOS),
                    "theta": probe.node.create_publisher(Float32MultiArray, "mapf/llm/theta", LATCHED_QOS),
                    "actions": probe.node.create_publisher(String, "mapf/llm/actions", LATCHED_QOS)}
        for pub in self.pub.values():       # the subscriptions exist once both checkpoints loaded and ran
            probe.wait_for_subscriber(pub, WAIT)
        for topic in ("mapf/joint_action", "mapf/fusion/decision", "mapf/events"):
            probe.wait_for_publisher(topic, WAIT)

    def send(self, **msgs) -> None:
        for topic in ("state", "features", "theta", "actions"):    # this order, whatever the call's
            if topic in msgs:
                self.pub[topic].publish(msgs[topic])

    def decision(self, count: int, timeout: float = WAIT, what: str = "a decision") -> dict:
        self.probe.spin_until(lambda: len(self.decisions) >= count and len(self.actions) >= count, timeout, what)
        return json.loads(self.decisions[count - 1].data)

    def no_decision(self, count: int, seconds: float) -> None:
        with pytest.raises(AssertionError):
            self.probe.spin_until(lambda: len(self.decisions) > count or len(self.actions) > count, seconds,
                                  "no decision yet")

    def joint_actions(self) -> list[dict]:
        return [validate("joint_action", json.loads(m.data)) for m in self.actions]

    def degraded(self) -> list[dict]:
        events = [validate("events", json.loads(m.data)) for m in self.events]
        return [e for e in events if e["event"] == "fusion_degraded"]


def test_inputs_are_paired_by_episode_and_step(launch, probe, weights):
    """Each step is decided on the inputs of exactly its (episode, step), once all three are in, and the
    joint action is the offline fusion's on the same state, X_L (the shipped GNN-NAR's) and Theta."""
    g = Graph(launch, probe, weights, "-p", "fusion:llm_timeout_s:=3600.0", "-p", "fusion:nar_timeout_s:=3600.0")
    offline = Offline(weights)
    # Step 0: no decision until all three inputs of that step are in.
    x0, t0 = nar_features(0, ROOM_STARTS), theta(0)
    g.send(state=state_message(ROOM, 0), features=x0, theta=t0)
    g.no_decision(0, 1.5)
    g.send(actions=llm_actions(0))
    d = g.decision(1, what="the decision of step 0")
    assert (d["episode"], d["step"], d["mode"], d["source"], d["missing"]) == ("ep-1", 0, "llm_nar", "llm_nar", [])
    [a] = g.joint_actions()
    assert (a["episode"], a["step"], a["planner"]) == ("ep-1", 0, "fusion")
    assert a["actions"] == d["actions"] == offline.act(ROOM_STARTS, "llm_nar", theta=t0, x_l=x0)
    # The LLM's inputs of step 1 overtake their state: held, then paired with it. X_L of step 0 (a repeat)
    # and of step 5 (not the current or next step) never pair with step 1.
    t1 = theta(1, [0, 0, 0, 0])
    g.send(theta=t1, actions=llm_actions(1, [0, 0, 0, 0]))
    g.send(features=features(0))
    g.send(features=features(5))
    g.send(state=state_message(ROOM, 1, MOVED))
    g.no_decision(1, 1.5)
    assert "dropped mapf/nar/features of episode 'ep-1' step 5" in g.node.output(), g.node.output()
    x1 = nar_features(1, MOVED)
    g.send(features=x1)
    d = g.decision(2, what="the decision of step 1")
    assert (d["step"], d["source"]) == (1, "llm_nar")
    assert [(a["episode"], a["step"]) for a in g.joint_actions()] == [("ep-1", 0), ("ep-1", 1)]
    assert g.joint_actions()[1]["actions"] == d["actions"] == offline.act(MOVED, "llm_nar", theta=t1, x_l=x1)
    # A repeated state is not decided again; a done state is not decided at all.
    g.send(state=state_message(ROOM, 1, MOVED))
    g.send(state=state_message(ROOM, 2, MOVED, done=True), features=features(2), theta=theta(2), actions=llm_actions(2))
    g.no_decision(2, 1.0)
    assert not g.degraded() and g.node.proc.poll() is None
    assert "fusion ready" in g.node.output()
    assert f"checkpoint {INSTALLED / 'fusion.pt'} " in g.node.output() and f"NAR {INSTALLED / 'gnn_nar.pt'}," \
        in g.node.output(), g.node.output()


def test_inputs_with_the_wrong_agent_count_or_step_are_dropped(launch, probe, weights):
    g = Graph(launch, probe, weights, "-p", "fusion:llm_timeout_s:=3600.0", "-p", "fusion:nar_timeout_s:=3600.0")
    g.send(state=state_message(ROOM, 0), features=features(0, agents=3), theta=theta(0, [1, 3, 4]),
           actions=llm_actions(0, [1, 3, 4]))
    # The three inputs come on three topics, in any order: wait for all three warnings, not for one of them.
    warnings = ("dropped mapf/nar/features of", "dropped mapf/llm/theta of", "dropped mapf/llm/actions of")
    probe.spin_until(lambda: all(w in g.node.output() for w in warnings), WAIT, "the three warnings")
    out = g.node.output()
    assert "dropped mapf/nar/features of episode 'ep-1' step 0: 3 agents for 4 robots" in out, out
    assert "dropped mapf/llm/theta of episode 'ep-1' step 0: 3 agents for 4 robots" in out, out
    assert "3 actions and 3 valid flags for 4 robots" in out, out
    g.no_decision(0, 2.2)    # and past the 2 s throttle of those warnings
    # Inputs of another episode's step 3 and of an earlier step than the current are refused too.
    g.send(features=features(3, episode="ep-other"))
    probe.spin_until(lambda: "episode 'ep-other' step 3: the current state is episode 'ep-1' step 0"
                     in g.node.output(), WAIT, "the warning about another episode")
    g.send(features=features(0), theta=theta(0), actions=llm_actions(0))
    d = g.decision(1, what="the decision once the inputs fit")
    assert (d["step"], d["source"]) == (0, "llm_nar") and g.node.proc.poll() is None
    g.send(theta=theta(0), actions=llm_actions(0))   # inputs of the step already decided: ignored quietly
    g.send(state=state_message(ROOM, 1, MOVED))
    g.no_decision(1, 1.0)
    assert g.node.proc.poll() is None and not g.degraded()


def _stepper(g, probe):
    def step(k, **msgs):
        g.send(**msgs)
        d = g.decision(k + 1, WAIT, f"the decision of step {k}")
        probe.spin_until(lambda: len(g.degraded()) >= k + 1, WAIT, f"the event of step {k}")
        return d, g.degraded()[-1]
    return step


def test_a_missing_input_degrades_to_the_other_planner_with_an_event(launch, probe, weights):
    """Without an LLM answer the NAR alone, without X_L the LLM's actions alone, without both every robot
    stays, each with its event, and never before its timeout by the node's own ``waited_ms`` (counted from
    the state's arrival: a lower bound on any machine; how much later the decision comes depends on the load).
    Each joint action is the offline fusion's on the same inputs."""
    # Timeouts well above how late an input may come on a busy machine: X_L must be there when the LLM's wait
    # runs out (step 0), and the LLM's actions while both waits run (step 1).
    llm_timeout, nar_timeout = 3.0, 1.0
    g = Graph(launch, probe, weights, "-p", f"fusion:llm_timeout_s:={llm_timeout}",
              "-p", f"fusion:nar_timeout_s:={nar_timeout}")
    offline = Offline(weights)
    step = _stepper(g, probe)

    # No LLM answer in time: the NAR alone, after llm_timeout_s, never sooner.
    x0 = nar_features(0, ROOM_STARTS)
    d, e = step(0, state=state_message(ROOM, 0), features=x0)
    assert d["waited_ms"] >= llm_timeout * 1e3, d
    assert (d["step"], d["source"], d["missing"]) == (0, "nar", ["llm"])
    assert d["actions"] == offline.act(ROOM_STARTS, "nar", x_l=x0)
    assert (e["episode"], e["step"], e["missing"], e["acted_on"], e["source"]) == ("ep-1", 0, "llm", "nar", "fusion")
    assert "llm_timeout_s" in e["detail"] and isinstance(e["stamp"], float)
    # No X_L in time: the LLM's actions alone (under the conflict rules), after nar_timeout_s.
    answer = llm_actions(1)
    d, e = step(1, state=state_message(ROOM, 1), theta=theta(1), actions=answer)
    assert d["waited_ms"] >= nar_timeout * 1e3, d
    assert (d["source"], d["actions"], e["missing"], e["acted_on"]) == ("llm", GOOD_ACTIONS, "nar", "llm")
    assert d["actions"] == offline.act(ROOM_STARTS, "llm", llm=answer)
    assert "nar_timeout_s" in e["detail"]
    # Nothing at all: every robot stays once both waits are over.
    d, e = step(2, state=state_message(ROOM, 2))
    assert d["waited_ms"] >= llm_timeout * 1e3, d
    assert (d["source"], d["actions"], e["missing"], e["acted_on"]) == ("stay", [0] * 4, "llm+nar", "stay")
    assert [a["step"] for a in g.joint_actions()] == [0, 1, 2]
    assert all(len(a["actions"]) == 4 for a in g.joint_actions()) and g.node.proc.poll() is None


def test_a_failed_llm_input_degrades_at_once(launch, probe, weights):
    """A fallback answer or a Theta that does not fit the checkpoint: the NAR alone at once, as offline."""
    # Waits of an hour: a decision at all (the deadline of the wait for it is a minute) means the node did not
    # wait for a timeout, on any machine.
    g = Graph(launch, probe, weights, "-p", "fusion:llm_timeout_s:=3600.0", "-p", "fusion:nar_timeout_s:=3600.0")
    offline = Offline(weights)
    step = _stepper(g, probe)
    # The LLM fell back (its own timeout): the NAR alone at once.
    d, e = step(0, state=state_message(ROOM, 0), features=features(0), theta=theta(0, [0] * 4),
                actions=llm_actions(0, fallback=True))
    assert (d["step"], d["source"], e["missing"], e["acted_on"]) == (0, "nar", "llm", "nar")
    assert d["actions"] == offline.act(ROOM_STARTS, "nar", x_l=features(0))
    assert "fell back" in e["detail"]
    # A Theta that does not fit the checkpoint (7 wide for 6): a warning and the NAR alone, not a crash.
    d, e = step(1, state=state_message(ROOM, 1), features=features(1), theta=theta(1, width=7), actions=llm_actions(1))
    assert (d["step"], d["source"], e["missing"], e["acted_on"]) == (1, "nar", "llm", "nar")
    assert d["actions"] == offline.act(ROOM_STARTS, "nar", x_l=features(1))
    assert "Theta is 7 wide" in e["detail"] and "does not fit" in g.node.output()
    assert [a["step"] for a in g.joint_actions()] == [0, 1]
    assert all(len(a["actions"]) == 4 for a in g.joint_actions()) and g.node.proc.poll() is None


def test_realtime_fuses_the_newest_llm_answer_at_most_max_age_old(launch, probe, weights):
    """Realtime timing: a step acts once X_L is there; this step's own LLM answer if it comes within
    step_budget_s (fresh), else the newest answer to an earlier state at most llm_max_age_steps old (stale),
    else the NAR alone with an event. The budget is only a lower bound on the stale steps' waits (the node's
    own ``waited_ms``). Each joint action is the offline fusion's on the same X_L and the Theta it used."""
    # Step 0 with an hour's budget: fresh however late its inputs come; then a budget of 1 s (`ros2 param set`).
    g = Graph(launch, probe, weights, "-p", "fusion:timing:=realtime", "-p", "fusion:step_budget_s:=3600.0",
              "-p", "fusion:llm_max_age_steps:=2", "-p", "fusion:nar_timeout_s:=3600.0")
    offline = Offline(weights)
    g.send(state=state_message(ROOM, 0), features=features(0), theta=theta(0), actions=llm_actions(0))
    d = g.decision(1, what="the fresh decision of step 0")
    assert (d["timing"], d["source"], d["llm"], d["llm_age"], d["missing"]) == ("realtime", "llm_nar", "fresh", 0, [])
    assert d["actions"] == offline.act(ROOM_STARTS, "llm_nar", theta=theta(0), x_l=features(0))
    budget = 1.0
    [result] = probe.set_parameters("/fusion", step_budget_s=budget)
    assert result.successful, result.reason
    for k, (use, age) in enumerate([("stale", 1), ("stale", 2), ("none", None)], start=1):
        positions = MOVED if k % 2 else ROOM_STARTS
        g.send(state=state_message(ROOM, k, positions), features=features(k))
        d = g.decision(k + 1, what=f"the decision of step {k}")
        assert d["waited_ms"] >= budget * 1e3, ("decided before the budget ran out", d)
        assert (d["step"], d["llm"], d["llm_age"]) == (k, use, age), d
        assert d["source"] == ("llm_nar" if use == "stale" else "nar")
        # A stale step fuses step 0's Theta (the only answer) with this step's X_L.
        expected = offline.act(positions, d["source"], theta=theta(0) if use == "stale" else None, x_l=features(k))
        assert d["actions"] == expected, k
    probe.spin_until(lambda: g.degraded(), WAIT, "the event of the step without an LLM answer")
    [e] = g.degraded()
    assert (e["step"], e["missing"], e["acted_on"]) == (3, "llm", "nar") and "step_budget_s" in e["detail"]
    assert d["llm_use_counts"] == {"fresh": 1, "stale": 2, "none": 1}
    assert "(LLM answer stale, 2 steps old)" in g.node.output()


def test_realtime_waits_for_this_steps_answer_within_the_budget(launch, probe, weights):
    """Realtime with an hour's budget: a step waits for its own LLM answer; a fallback answer to it ends the
    wait at once, and the step fuses the newest earlier answer (stale) or, where the episode has none, acts
    on the NAR alone."""
    g = Graph(launch, probe, weights, "-p", "fusion:timing:=realtime", "-p", "fusion:step_budget_s:=3600.0")
    offline = Offline(weights)
    g.send(state=state_message(ROOM, 0), features=features(0))
    g.no_decision(0, 1.5)
    g.send(theta=theta(0), actions=llm_actions(0))
    d = g.decision(1, what="the decision once the answer came")
    assert (d["source"], d["llm"], d["llm_age"]) == ("llm_nar", "fresh", 0)
    assert d["actions"] == offline.act(ROOM_STARTS, "llm_nar", theta=theta(0), x_l=features(0))
    # Step 1's answer is a fallback: step 0's answer (1 step old, within llm_max_age_steps 2) is fused with
    # step 1's X_L. Step 0's answer was filed before step 1's state came, whatever order DDS delivers in.
    g.send(state=state_message(ROOM, 1, MOVED), features=features(1), theta=theta(1, [0] * 4),
           actions=llm_actions(1, fallback=True))
    d = g.decision(2, what="the decision after the fallback")
    assert (d["step"], d["source"], d["llm"], d["llm_age"], d["missing"]) == (1, "llm_nar", "stale", 1, []), d
    assert d["actions"] == offline.act(MOVED, "llm_nar", theta=theta(0), x_l=features(1))
    # The first step of another episode has no earlier answer: a fallback to it leaves the NAR alone.
    g.send(state=state_message(ROOM, 0, episode="ep-2"), features=features(0, episode="ep-2"),
           theta=theta(0, episode="ep-2"), actions=llm_actions(0, episode="ep-2", fallback=True))
    d = g.decision(3, what="the decision of the new episode's fallback")
    assert (d["episode"], d["step"], d["source"], d["llm"], d["missing"]) == ("ep-2", 0, "nar", "none", ["llm"]), d
    probe.spin_until(lambda: g.degraded(), WAIT, "the event of the step without an LLM answer")
    [e] = g.degraded()
    assert (e["episode"], e["step"], e["acted_on"]) == ("ep-2", 0, "nar") and "the LLM fell back" in e["detail"]
    assert g.node.proc.poll() is None


def _bad_fusion(kind, tmp_path):
    path = tmp_path / f"{kind}-fusion.pt"
    if kind == "corrupt":
        path.write_bytes(b"this is not a torch file")
    elif kind == "other-nar":   # a real (untrained) fusion made for a 64-wide X_L, the NAR gives 128
        from llm_nar_ros.fusion.checkpoint import save_fusion
        from llm_nar_ros.fusion.model import FusionConfig, FusionNet

        save_fusion(path, FusionNet(FusionConfig(nar_dim=64)))
    return path


@pytest.mark.parametrize("kind,why", [("missing", "no such fusion checkpoint"),
                                      ("corrupt", "not a readable checkpoint"),
                                      ("other-nar", "made for a GNN-NAR with 64-wide features")])
def test_a_bad_checkpoint_stops_the_node_at_start_up(launch, tmp_path, kind, why):
    path = _bad_fusion(kind, tmp_path)
    node = launch("fusion", "-p", f"fusion:checkpoint:={path}", params=ROOM)   # the shipped GNN-NAR beside it
    assert node.proc.wait(timeout=WAIT) == 2
    out = node.output()
    assert f"error: {ROOM}: parameter 'checkpoint': {path}" in out and why in out, out
    assert "Traceback" not in out, out


def test_llm_timeout_s_changes_while_waiting(launch, probe, weights):
    """`ros2 param set /fusion llm_timeout_s 0.5` (the SetParameters service) while a step waits for an LLM that
    never answers: started with an hour, the step is decided on the NAR alone soon after, naming the new value.
    A bad value and a read-only parameter are refused."""
    g = Graph(launch, probe, weights, "-p", "fusion:llm_timeout_s:=3600.0")
    g.send(state=state_message(ROOM, 0), features=features(0))
    g.no_decision(0, 1.0)
    for bad in ({"llm_timeout_s": -1.0}, {"nar_timeout_s": "never"}):
        [result] = probe.set_parameters("/fusion", **bad)
        assert not result.successful and result.reason, bad
    for fixed in ({"mode": "nar"}, {"acting": "greedy"}, {"checkpoint": "/tmp/other.pt"}):
        [result] = probe.set_parameters("/fusion", **fixed)
        assert not result.successful and "read-only" in result.reason, (fixed, result.reason)
    [result] = probe.set_parameters("/fusion", llm_timeout_s=0.5)
    assert result.successful, result.reason
    d = g.decision(1, what="the step decided on the NAR alone")
    assert (d["step"], d["source"], d["missing"]) == (0, "nar", ["llm"])
    probe.spin_until(lambda: any("llm_timeout_s 0.5" in e["detail"] for e in g.degraded()), WAIT,
                     "the fusion_degraded event naming llm_timeout_s 0.5")
    assert "/fusion: parameter llm_timeout_s: 3600.0 -> 0.5" in g.node.output()
