"""expert node over real DDS, fed states by hand."""

import json
from pathlib import Path

from std_msgs.msg import String

from llm_nar_ros.core.messages import validate
from llm_nar_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS

ROOT = Path(__file__).resolve().parents[2]
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"

WAIT = 60.0  # s: deadline of every wait, reached only when something is broken, not on a busy machine


def state(step, positions, episode="ep-1", done=False):
    payload = {"episode": episode, "step": step, "stamp": 0.0, "robots": ["limo1", "limo2", "limo3", "limo4"],
               "positions": [list(p) for p in positions], "goals": [[4, 3], [0, 3], [4, 0], [0, 0]],
               "t_max": 15, "done": done}
    return String(data=json.dumps(validate("state", payload)))


def test_expert_answers_each_state_with_that_steps_joint_action(launch, probe):
    node = launch("expert", params=ROOM)
    actions = probe.collect(String, "mapf/joint_action", RELIABLE_QOS)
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
    starts = [(0, 0), (4, 0), (0, 3), (4, 3)]
    pub.publish(state(0, starts))
    probe.spin_until(lambda: actions, WAIT, "the joint action of step 0")
    first = json.loads(actions[0].data)
    validate("joint_action", first)
    assert first["episode"] == "ep-1" and first["step"] == 0 and first["planner"] == "expert"
    assert len(first["actions"]) == 4 and any(first["actions"])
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
        pub.publish(String(data=json.dumps(validate("state", {
            "episode": "big", "step": step, "stamp": 0.0, "robots": robots,
            "positions": [list(p) for p in positions], "goals": [list(g) for g in inst.goals],
            "t_max": 200, "done": False}))))

    for step in range(60):
        send(step)
        probe.spin_until(lambda: any(json.loads(a.data)["step"] == step for a in actions), WAIT,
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
    node = launch("expert", params=write_params(tmp_path / "guided.yaml", doc))
    actions = probe.collect(String, "mapf/joint_action", RELIABLE_QOS)
    events = probe.collect(String, "mapf/events", RELIABLE_QOS)
    pub = probe.node.create_publisher(String, "mapf/state", LATCHED_QOS)
    probe.wait_for_subscriber(pub, WAIT)
    probe.wait_for_publisher("mapf/joint_action", WAIT)
    positions = list(inst.starts)
    for step in range(40):
        pub.publish(String(data=json.dumps(validate("state", {
            "episode": "guided", "step": step, "stamp": 0.0, "robots": robots,
            "positions": [list(p) for p in positions], "goals": [list(g) for g in inst.goals],
            "t_max": 100, "done": False}))))
        probe.spin_until(lambda: any(json.loads(a.data)["step"] == step for a in actions), WAIT,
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
