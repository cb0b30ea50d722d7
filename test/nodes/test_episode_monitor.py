"""episode_monitor as an installed process over real DDS: its live timeout."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"
WAIT = 60.0  # s: deadline of every wait, reached only when something is broken


def test_timeout_s_changes_while_running_and_fixed_parameters_are_refused(launch, probe):
    """`ros2 param set /episode_monitor timeout_s 1.0` (the SetParameters service) ends a monitor started with
    an hour's timeout and no episode at once (exit 3, naming the new value): the change took effect. A bad
    value and the read-only picture and log_dir are refused and change nothing."""
    node = launch("episode_monitor", "-p", "episode_monitor:timeout_s:=3600.0", params=ROOM)
    for bad in ({"timeout_s": 0.5}, {"timeout_s": 5}):   # below the 1 s floor; an integer for a double
        [result] = probe.set_parameters("/episode_monitor", **bad)
        assert not result.successful and result.reason, bad
    for fixed in ({"picture": "/tmp/tracks.png"}, {"log_dir": "/tmp"}, {"t_max": 3}):
        [result] = probe.set_parameters("/episode_monitor", **fixed)
        assert not result.successful and "read-only" in result.reason, (fixed, result.reason)
    assert node.proc.poll() is None
    [result] = probe.set_parameters("/episode_monitor", timeout_s=1.0)
    assert result.successful, result.reason
    assert node.proc.wait(timeout=WAIT) == 3, node.output()
    out = node.output()
    assert "/episode_monitor: parameter timeout_s: 3600.0 -> 1.0" in out
    assert "no finished episode within timeout_s 1.0 s" in out


def test_a_forged_state_of_the_next_step_does_not_make_the_true_finish_look_forged(launch, probe, tmp_path):
    """The wedge of issue 25: a forged latched state of step 2 (limo1 off the map) after the true step 1 made the
    monitor ignore grid_state's finish at step 1 ("the last state is step 2") and time out. It fails the map
    check now: the true finish is taken, exit 0, with its metrics."""
    import json

    from std_msgs.msg import String

    from llm_nar_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS

    node = launch("episode_monitor", "-p", "episode_monitor:timeout_s:=3600.0", params=ROOM)
    states = probe.node.create_publisher(String, "mapf/state", LATCHED_QOS)
    events = probe.node.create_publisher(String, "mapf/events", RELIABLE_QOS)
    probe.wait_for_subscriber(states, timeout=WAIT)
    probe.wait_for_subscriber(events, timeout=WAIT)
    starts, goals = [[0, 0], [4, 0], [0, 3], [4, 3]], [[4, 3], [0, 3], [4, 0], [0, 0]]
    base = {"episode": "ep-forged", "stamp": 1.0, "robots": ["limo1", "limo2", "limo3", "limo4"], "goals": goals,
            "t_max": 15, "done": False}
    events.publish(String(data=json.dumps({"event": "episode_start", "episode": "ep-forged", "step": 0,
                                           "stamp": 0.0, "source": "grid_state"})))
    states.publish(String(data=json.dumps({**base, "step": 0, "positions": starts})))
    probe.spin_until(lambda: "event episode_start (episode ep-forged" in node.output(), WAIT, "the start")
    step1 = [[1, 0], [3, 0], [1, 3], [3, 3]]
    states.publish(String(data=json.dumps({**base, "step": 1, "positions": step1})))
    metrics = {"success_rate": 0.0, "average_step": 1.0, "csr": False, "steps": 99, "t_max": 15,
               "executed_collisions": 0, "reason": "t_max", "ok": True}
    # A finish of the wrong step is ignored naming the last state's step: once it names step 1, the monitor has
    # taken step 1 (state and events travel on two topics: a finish may overtake the state).
    wrong = String(data=json.dumps({"event": "episode_finish", "episode": "ep-forged", "step": 1, "stamp": 2.0,
                                    "source": "grid_state", "metrics": metrics}))
    sent = []

    def step_1_taken() -> bool:
        if "the last state is step 1" in node.output():
            return True
        if len(sent) == node.output().count("ignored an episode_finish"):   # the last one was answered
            sent.append(events.publish(wrong))
        return False

    probe.spin_until(step_1_taken, WAIT, "step 1 taken")
    states.publish(String(data=json.dumps({**base, "step": 2, "positions": [[99, 99]] + step1[1:]})))
    probe.spin_until(lambda: "step 2: robot 'limo1' at (99, 99) is off the map" in node.output(), WAIT,
                     "the forged state dropped")
    metrics["steps"] = 1
    events.publish(String(data=json.dumps({"event": "episode_finish", "episode": "ep-forged", "step": 1,
                                           "stamp": 2.0, "source": "grid_state", "metrics": metrics})))
    assert node.proc.wait(timeout=WAIT) == 0, node.output()
    report = json.loads(node.output().strip().splitlines()[-1])
    assert report["finished"] and report["steps"] == 1 and report["ignored_finishes"] == len(sent), report
    assert report["executed_collisions"] == 0 and report["reason"] == "t_max"


def test_the_report_carries_executed_collisions_without_a_finish(launch, probe):
    """No finish within timeout_s: the report still says how many collisions were raised (0 here, no episode)."""
    import json

    node = launch("episode_monitor", "-p", "episode_monitor:timeout_s:=1.0", params=ROOM)
    assert node.proc.wait(timeout=WAIT) == 3, node.output()
    report = json.loads(node.output().strip().splitlines()[-1])
    assert report["reason"] == "no_episode" and report["executed_collisions"] == 0, report
