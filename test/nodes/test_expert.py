"""expert node over real DDS, fed states by hand; its answers are the offline planner's on the same states."""

import json
from pathlib import Path

from std_msgs.msg import String

from llm_nar_ros.core.messages import validate
from llm_nar_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS
from support.fleet_inputs import state_message

ROOT = Path(__file__).resolve().parents[2]
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"

WAIT = 60.0  # s: deadline of every wait, reached only when something is broken, not on a busy machine


def of_step(msgs, step):
    """The first of the JSON messages ``msgs`` that is of ``step`` (None while there is none)."""
    return next((m for m in (json.loads(x.data) for x in msgs) if m["step"] == step), None)


def test_expert_answers_each_state_with_that_steps_joint_action(launch, probe):
    """Every joint action and plan the node publishes equals what the offline expert (``make_planner("expert")``,
    the params file's CBS budget) answers on the same states, through an episode to the goals with one drift
    (a robot left behind, so both replan from the same cells); garbage states are dropped on the way."""
    from llm_nar_ros.core.env import resolve_joint_action
    from llm_nar_ros.core.params_file import read_params
    from llm_nar_ros.planners import make_planner

    node = launch("expert", params=ROOM)
    actions = probe.collect(String, "mapf/joint_action", RELIABLE_QOS)
    plans = probe.collect(String, "mapf/plan", LATCHED_QOS)
    pub = probe.node.create_publisher(String, "mapf/state", LATCHED_QOS)
    probe.wait_for_subscriber(pub, WAIT)
    probe.wait_for_publisher("mapf/joint_action", WAIT)
    # Garbage first: dropped with a warning, the node keeps running. (Publish until the warning shows:
    # the writer may match before the reader does, and a message sent in between is not delivered.)
    def garbage_seen():
        pub.publish(String(data="{not json"))
        return "dropped mapf/state" in node.output()

    probe.spin_until(garbage_seen, WAIT, "the warning about a garbage state")
    pub.publish(String(data=json.dumps({"episode": "ep-1", "step": 0})))

    doc, cfg = read_params(ROOM)
    offline = make_planner("expert", time_limit_s=doc["/**/expert"]["ros__parameters"]["time_limit_s"])
    offline.reset(cfg.instance)
    positions = [tuple(p) for p in cfg.instance.starts]
    assert positions == [(0, 0), (4, 0), (0, 3), (4, 3)]
    for step in range(cfg.t_max):
        pub.publish(state_message(ROOM, step, positions))
        probe.spin_until(lambda step=step: of_step(actions, step), WAIT, f"the joint action of step {step}")
        got = validate("joint_action", of_step(actions, step))
        assert (got["episode"], got["step"], got["planner"]) == ("ep-1", step, "expert")
        expected = offline.act(positions, step)
        assert got["actions"] == expected, (step, positions)
        probe.spin_until(lambda step=step: of_step(plans, step), WAIT, f"the plan of step {step}")
        plan = of_step(plans, step)
        assert plan["paths"] == [[list(c) for c in p] for p in offline.remaining_paths(step)], step
        before = positions
        positions, _, invalid, reverted = resolve_joint_action(cfg.instance.grid, positions, expected)
        assert not invalid and not reverted, step
        if step == 1:   # a drift: the first robot that moved did not; the node and the planner replan from here
            lagging = next(i for i, (a, b) in enumerate(zip(before, positions)) if a != b and a not in positions)
            positions[lagging] = before[lagging]
        if positions == list(cfg.instance.goals):
            break
    assert positions == list(cfg.instance.goals) and offline.replans >= 1
    assert node.proc.poll() is None


def test_expert_rejects_an_undeclared_parameter(launch, probe, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(ROOM.read_text().replace("time_limit_s: 5.0", "time_limit_s: 5.0, time_limt: 3.0"))
    node = launch("expert", params=bad)
    assert node.proc.wait(timeout=WAIT) == 2
    assert "parameter 'time_limt' in section '/**/expert' is not a parameter of node 'expert'" in node.output()
    assert str(bad) in node.output()


def test_expert_rejects_a_bad_value(launch, probe, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(ROOM.read_text().replace("time_limit_s: 5.0", "time_limit_s: -5.0"))
    node = launch("expert", params=bad)
    assert node.proc.wait(timeout=WAIT) == 2
    assert "parameter 'time_limit_s'" in node.output() and str(bad) in node.output()


def test_where_cbs_gives_up_the_expert_plans_with_lacam_and_says_so(launch, probe, tmp_path):
    """24 robots on an 8x8 map with a 10 ms CBS budget: CBS cannot plan that in time on any machine, so the
    node plans with LaCAM*; the info event names it, and the joint actions follow a valid plan."""
    from llm_nar_ros.core.env import resolve_joint_action
    from llm_nar_ros.core.instance import generate_instance
    from llm_nar_ros.core.params_file import node_section, params_document, write_params

    inst = generate_instance(8, 0.1, 24, seed=5)
    robots = [f"limo{i + 1}" for i in range(24)]
    doc = params_document(inst, robots, 0.5)
    doc[node_section("expert")] = {"ros__parameters": {"time_limit_s": 0.01, "lacam_time_limit_s": 0.5}}
    params = write_params(tmp_path / "big.yaml", doc)
    node = launch("expert", params=params)
    actions = probe.collect(String, "mapf/joint_action", RELIABLE_QOS)
    events = probe.collect(String, "mapf/events", RELIABLE_QOS)
    pub = probe.node.create_publisher(String, "mapf/state", LATCHED_QOS)
    probe.wait_for_subscriber(pub, WAIT)
    probe.wait_for_publisher("mapf/joint_action", WAIT)
    positions = list(inst.starts)

    def send(step):
        pub.publish(state_message(params, step, positions, episode="big", t_max=200))

    for step in range(60):
        send(step)
        probe.spin_until(lambda step=step: any(json.loads(a.data)["step"] == step for a in actions), WAIT,
                         f"the joint action of step {step}")
        act = next(json.loads(a.data) for a in actions if json.loads(a.data)["step"] == step)
        positions, _, invalid, reverted = resolve_joint_action(inst.grid, positions, act["actions"])
        assert not invalid and not reverted, (step, invalid, reverted)   # a plan, followed: nothing to fix
        if positions == list(inst.goals):
            break
    assert positions == list(inst.goals), "the fleet did not get home on the LaCAM* plan"
    infos = [json.loads(e.data)["detail"] for e in events if json.loads(e.data)["event"] == "info"]
    probe.spin_until(lambda: any("planned with LaCAM*" in json.loads(e.data).get("detail", "") for e in events),
                     WAIT, "the info event naming LaCAM*")
    assert "fallback lacam (0.5 s)" in node.output() and node.proc.poll() is None, infos


def test_planner_lacam_nar_plans_with_the_guided_search_from_the_start(launch, probe, tmp_path):
    """planner: lacam_nar (what `bringup.sh --planner lacam_nar` sets): no CBS at all, the first plan is the
    GNN-NAR-guided LaCAM*; the info event says so and the fleet gets home on the plan."""
    from llm_nar_ros.core.env import resolve_joint_action
    from llm_nar_ros.core.instance import generate_instance
    from llm_nar_ros.core.params_file import node_section, params_document, write_params

    inst = generate_instance(8, 0.1, 12, seed=2)
    robots = [f"limo{i + 1}" for i in range(12)]
    doc = params_document(inst, robots, 0.5)
    doc[node_section("expert")] = {"ros__parameters": {"planner": "lacam_nar", "lacam_time_limit_s": 0.5}}
    params = write_params(tmp_path / "guided.yaml", doc)
    node = launch("expert", params=params)
    actions = probe.collect(String, "mapf/joint_action", RELIABLE_QOS)
    events = probe.collect(String, "mapf/events", RELIABLE_QOS)
    pub = probe.node.create_publisher(String, "mapf/state", LATCHED_QOS)
    probe.wait_for_subscriber(pub, WAIT)
    probe.wait_for_publisher("mapf/joint_action", WAIT)
    positions = list(inst.starts)
    for step in range(40):
        pub.publish(state_message(params, step, positions, episode="guided", t_max=100))
        probe.spin_until(lambda step=step: any(json.loads(a.data)["step"] == step for a in actions), WAIT,
                         f"the joint action of step {step}")
        act = next(json.loads(a.data) for a in actions if json.loads(a.data)["step"] == step)
        positions, _, invalid, reverted = resolve_joint_action(inst.grid, positions, act["actions"])
        assert not invalid and not reverted, (step, invalid, reverted)
        if positions == list(inst.goals):
            break
    assert positions == list(inst.goals), "the fleet did not get home on the guided plan"
    probe.spin_until(lambda: any("planned with LaCAM* guided by the GNN-NAR" in json.loads(e.data).get("detail", "")
                                 for e in events), WAIT, "the info event naming the guided search")
    assert "planner lacam_nar, LaCAM* budget 0.5 s" in node.output() and node.proc.poll() is None
