"""episode_monitor as an installed process over real DDS: its live timeout."""

import time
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

    from llm_nar_ros.nodes.common import EVENTS_QOS, LATCHED_QOS

    node = launch("episode_monitor", "-p", "episode_monitor:timeout_s:=3600.0", params=ROOM)
    states = probe.node.create_publisher(String, "mapf/state", LATCHED_QOS)
    events = probe.node.create_publisher(String, "mapf/events", EVENTS_QOS)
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


def test_the_simulators_holds_are_counted_in_the_report_not_logged_one_by_one(launch, probe):
    """kinematic_sim's robot_delayed / robot_released (episode '', step 0) are incidents: the report's events
    count them; a fleet of 150 robots holds several a second, so none is logged by itself."""
    import json

    from std_msgs.msg import String

    from llm_nar_ros.nodes.common import EVENTS_QOS

    node = launch("episode_monitor", "-p", "episode_monitor:timeout_s:=3600.0", params=ROOM)
    events = probe.node.create_publisher(String, "mapf/events", EVENTS_QOS)
    probe.wait_for_subscriber(events, timeout=WAIT)
    hold = {"episode": "", "step": 0, "source": "kinematic_sim", "robot": "limo2", "robots": ["limo2"],
            "cause": "random", "duration_s": 2.5}
    sent = [{"event": "episode_start", "episode": "ep-d", "step": 0, "stamp": 0.0, "source": "grid_state"},
            {**hold, "event": "robot_delayed", "stamp": 1.0, "until": 3.5},
            {**hold, "event": "robot_delayed", "stamp": 1.5, "until": 4.0, "robot": "limo3", "cause": "hand"},
            {**hold, "event": "robot_released", "stamp": 3.5},
            {"event": "episode_finish", "episode": "ep-d", "step": 3, "stamp": 9.0, "source": "grid_state",
             "metrics": {"success_rate": 1.0, "average_step": 0.2, "csr": True, "steps": 3, "t_max": 15,
                         "executed_collisions": 0, "reason": "all_at_goal", "ok": True}}]
    for event in sent:   # one publisher, reliable: they arrive in this order
        events.publish(String(data=json.dumps(event)))
    assert node.proc.wait(timeout=WAIT) == 0, node.output()
    report = json.loads(node.output().strip().splitlines()[-1])
    assert report["events"].get("robot_delayed") == 2 and report["events"].get("robot_released") == 1, report
    assert "event robot_delayed" not in node.output() and "event robot_released" not in node.output()


def test_the_report_carries_executed_collisions_without_a_finish(launch, probe):
    """No finish within timeout_s: the report still says how many collisions were raised (0 here, no episode)."""
    import json

    node = launch("episode_monitor", "-p", "episode_monitor:timeout_s:=1.0", params=ROOM)
    assert node.proc.wait(timeout=WAIT) == 3, node.output()
    report = json.loads(node.output().strip().splitlines()[-1])
    assert report["reason"] == "no_episode" and report["executed_collisions"] == 0, report


def png_title(path) -> str:
    """The title a picture was saved with (its PNG text chunk: eval/plots.py writes the axes' title there)."""
    from PIL import Image

    with Image.open(path) as img:
        return img.info["Title"]


def test_the_tracks_picture_is_titled_with_the_map_the_planner_and_the_fleet(launch, probe, tmp_path):
    """Started as bringup.sh starts it - the params file, then its generated DIR/params/episode_monitor.yaml -
    the tracks picture names the map, the planner and the fleet, not the generated file (the title read
    "episode_monitor.yaml" before). Episode mode: grid_state's ok still decides the exit status."""
    import json

    from std_msgs.msg import String

    from llm_nar_ros.nodes.common import EVENTS_QOS, LATCHED_QOS
    from support.fleet_inputs import PoseFeeder, state_payload

    overrides = tmp_path / "params" / "episode_monitor.yaml"
    overrides.parent.mkdir()
    picture = tmp_path / "tracks.png"
    overrides.write_text(f"episode_monitor:\n  ros__parameters:\n    picture: '{picture}'\n    planner: lacam\n"
                         "    timeout_s: 3600.0\n")
    node = launch("episode_monitor", "--params-file", str(overrides), "-p", "fleet_id:=room-4-77", params=ROOM)
    feeder = PoseFeeder(probe, ["limo1", "limo2", "limo3", "limo4"])
    feeder.set((0.3, 0.3), (2.7, 0.3), (0.3, 2.1), (2.7, 2.1))
    states = probe.node.create_publisher(String, "mapf/state", LATCHED_QOS)
    events = probe.node.create_publisher(String, "mapf/events", EVENTS_QOS)
    probe.wait_for_subscriber(events, timeout=WAIT)
    feeder.wait_matched(WAIT)
    states.publish(String(data=json.dumps({**state_payload(ROOM, 0, episode="ep-title"), "fleet": "room-4-77"})))
    events.publish(String(data=json.dumps({"event": "episode_start", "episode": "ep-title", "step": 0, "stamp": 0.0,
                                           "source": "grid_state", "fleet": "room-4-77"})))
    probe.spin_until(lambda: "event episode_start (episode ep-title" in node.output(), WAIT, "the start")
    metrics = {"success_rate": 0.0, "average_step": 0.0, "csr": False, "steps": 0, "t_max": 15,
               "executed_collisions": 0, "reason": "t_max", "ok": True}
    events.publish(String(data=json.dumps({"event": "episode_finish", "episode": "ep-title", "step": 0,
                                           "stamp": 1.0, "source": "grid_state", "metrics": metrics,
                                           "fleet": "room-4-77"})))
    probe.spin_until(lambda: node.proc.poll() is not None, WAIT, "the monitor's exit")
    assert node.proc.returncode == 0, node.output()
    report = json.loads(node.output().strip().splitlines()[-1])
    assert report["picture"] == str(picture) and report["ok"] and "tasks_done" not in report, report
    assert png_title(picture) == "mocap tracks: room-5x4_agents-4, planner lacam, fleet room-4-77 (4 robots)"


def test_lifelong_throughput_once_a_graph_minute_and_the_final_figures(launch, probe, tmp_path):
    """Lifelong mode on sim time (the probe's /clock): the task events, goals and states of a run; each graph
    minute a `throughput` line and event with the minute's figures; grid_state's finish by --steps (its own ok
    false, as an episode's rules would say) is a clean end: exit 0, ok true, the lifelong figures in the last
    line, lorr_output.json, throughput.png and the tracks picture titled with map, planner and fleet."""
    import json

    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    from llm_nar_ros.core.messages import parse
    from llm_nar_ros.nodes.common import EVENTS_QOS, LATCHED_QOS, RELIABLE_QOS
    from support.fleet_inputs import PoseFeeder, state_payload

    node = launch("episode_monitor", "-p", "mode:=lifelong", "-p", "use_sim_time:=true", "-p", "fleet_id:=life",
                  "-p", "timeout_s:=3600.0", "-p", "planner:=pibt", "-p", f"log_dir:={tmp_path / 'logs'}",
                  "-p", f"picture:={tmp_path / 'logs' / 'tracks.png'}", params=ROOM)
    clock = probe.node.create_publisher(Clock, "/clock", 10)
    states = probe.node.create_publisher(String, "mapf/state", LATCHED_QOS)
    goals = probe.node.create_publisher(String, "mapf/goals", LATCHED_QOS)
    events = probe.node.create_publisher(String, "mapf/events", EVENTS_QOS)
    heard = probe.collect(String, "mapf/events", RELIABLE_QOS)
    feeder = PoseFeeder(probe, ["limo1", "limo2", "limo3", "limo4"])
    feeder.set((0.3, 0.3), (2.7, 0.3), (0.3, 2.1), (2.7, 2.1))
    for pub in (clock, states, goals, events):
        probe.wait_for_subscriber(pub, timeout=WAIT)
    feeder.wait_matched(WAIT)
    robots = ["limo1", "limo2", "limo3", "limo4"]

    def at(seconds: float) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = int(seconds), int(round(seconds % 1 * 1e9))
        clock.publish(msg)

    def send(pub, payload: dict) -> None:
        pub.publish(String(data=json.dumps({**payload, "fleet": "life"})))

    def task(name: str, tid: str, step: int, robot=None, **extra) -> None:
        send(events, {"event": name, "episode": "ep-l", "step": step, "stamp": 10.0 + step, "source": "task_manager",
                      "task": {"id": tid, "robot": robot, "source": "topic", **extra}})

    def lifelong_state(step: int, tasks, offline=()) -> None:
        send(states, {**state_payload(ROOM, step, episode="ep-l"), "stamp": 10.0 + step, "mode": "lifelong",
                      "tasks": tasks, "offline": list(offline)})

    at(10.0)
    send(events, {"event": "episode_start", "episode": "ep-l", "step": 0, "stamp": 10.0, "source": "grid_state"})
    probe.spin_until(lambda: "event episode_start (episode ep-l" in node.output(), WAIT, "the start")
    lifelong_state(0, [None] * 4)
    task("task_added", "t1", 0, errands=[[4, 3]])
    task("task_added", "t2", 0, errands=[[1, 1]])
    task("task_assigned", "t1", 0, "limo1", errand=0)
    task("task_assigned", "t2", 0, "limo4", errand=0)
    task("errand_done", "t1", 3, "limo1", errand=0)
    task("task_done", "t1", 3, "limo1")
    task("task_refused", "", 3, reason="not JSON")
    send(events, {"event": "robot_offline", "episode": "ep-l", "step": 4, "stamp": 14.0, "source": "grid_state",
                  "robot": "limo4", "cause": "command", "cells": [[4, 3]], "detail": "limo4 offline (mapf/fleet)"})
    task("task_reassigned", "t2", 4, "limo2", reason="limo4 offline")
    lifelong_state(1, [None, "t2", None, None], offline=["limo4"])   # the gate takes one step at a time
    send(goals, {"seq": 1, "step": 1, "stamp": 14.0, "robots": robots, "goals": [None, [1, 1], None, None],
                 "tasks": [None, "t2", None, None], "episode": "ep-l"})
    # The last event logged in order on mapf/events: every task event before it has been heard.
    probe.spin_until(lambda: "event task_reassigned" in node.output(), WAIT, "the task events")
    at(70.5)   # the first graph minute ends at 10 + 60
    probe.spin_until(lambda: "throughput minute 1 (graph 60 s)" in node.output(), WAIT, "minute 1")
    assert "1 tasks done in the last minute, 1.00 per minute overall (1 done)" in node.output()
    assert "event task_done" not in node.output() and "event task_refused" in node.output()
    # The state and the goals travel on their own topics: a later minute shows them once they are in.
    minute, reports = [1], []

    def settled() -> bool:
        reports[:] = [parse("events", m.data) for m in heard if '"throughput"' in m.data]
        if reports and reports[-1]["throughput"]["in_flight"] == 1 and reports[-1]["throughput"]["idle_robots"] == 2:
            return True
        if len(reports) >= minute[0]:
            minute[0] += 1
            at(10.0 + 60.0 * minute[0] + 0.5)
        return False

    probe.spin_until(settled, WAIT, "a minute with the goals and the state in")
    last = reports[-1]
    assert last["source"] == "episode_monitor" and last["episode"] == "ep-l" and last["fleet"] == "life"
    assert last["throughput"]["offline_robots"] == ["limo4"] and last["throughput"]["refused"] == 1
    assert reports[0]["value"] == 1 and reports[0]["throughput"]["tasks_done_last_minute"] == 1
    assert [r["throughput"]["minute"] for r in reports] == list(range(1, len(reports) + 1))
    # grid_state ends the run by --steps: the state of step 2, then the finish (resent if it overtook the state).
    lifelong_state(2, [None, "t2", None, None], offline=["limo4"])
    metrics = {"success_rate": 0.0, "average_step": 0.0, "csr": False, "steps": 2, "t_max": 2,
               "executed_collisions": 0, "reason": "steps", "ok": False}
    sent = []

    def finished() -> bool:
        if "event episode_finish (episode ep-l" in node.output():
            return True
        if len(sent) == node.output().count("ignored an episode_finish"):
            sent.append(send(events, {"event": "episode_finish", "episode": "ep-l", "step": 2, "stamp": 130.0,
                                      "source": "grid_state", "metrics": metrics}))
        return False

    probe.spin_until(finished, WAIT, "the finish")
    # task_manager's answer to the final state comes after the finish: its goals of step 2 count 2 tasks done,
    # one of them (t2) not heard yet. The monitor waits for that task_done; it would count 1 had it ended on
    # the finish or on the goals.
    send(goals, {"seq": 2, "step": 2, "stamp": 130.0, "robots": robots, "goals": [None] * 4, "tasks": [None] * 4,
                 "episode": "ep-l", "done": 2})
    task("task_cancelled", "t9", 2)   # logged: the goals sent before it are most likely in
    probe.spin_until(lambda: "event task_cancelled" in node.output(), WAIT, "the cancellation")
    # A negative check needs some time: still listening 3 s on (a fixed linger of 2 s would have ended it).
    waited = time.monotonic() + 3.0
    probe.spin_until(lambda: node.proc.poll() is not None or time.monotonic() > waited, WAIT, "3 s")
    assert node.proc.poll() is None, node.output()
    task("errand_done", "t2", 2, "limo2", errand=0)
    task("task_done", "t2", 2, "limo2")
    probe.spin_until(lambda: node.proc.poll() is not None, WAIT, "the monitor's exit")
    assert node.proc.returncode == 0, node.output()
    assert "not all heard" not in node.output()
    report = json.loads(node.output().strip().splitlines()[-1])
    assert report["ok"] is True and report["reason"] == "steps"
    figures = {k: report[k] for k in ("tasks_done", "throughput", "tasks_per_minute", "in_flight", "queued",
                                      "refused", "cancelled", "reassigned", "offline_events", "tasks_done_twice",
                                      "graph_seconds")}
    assert figures == {"tasks_done": 2, "throughput": 1.0, "tasks_per_minute": 1.0, "in_flight": 0,
                       "queued": 0, "refused": 1, "cancelled": 1, "reassigned": 1, "offline_events": 1,
                       "tasks_done_twice": 0, "graph_seconds": 120.0}, report
    lorr = json.loads((tmp_path / "logs" / "lorr_output.json").read_text())
    assert lorr["numTaskFinished"] == 2 and lorr["makespan"] == 2
    assert lorr["events"] == [[3, 0, "t1", 1], [2, 1, "t2", 1]], lorr["events"]
    assert lorr["tasks"] == [["t1", 0, [0, 4]], ["t2", 0, [2, 1]]] and lorr["planner"] == "pibt"
    title = "map room-5x4_agents-4, planner pibt, fleet life (4 robots)"
    assert png_title(tmp_path / "logs" / "throughput.png").endswith(title.replace("map ", ""))
    assert png_title(tmp_path / "logs" / "tracks.png") == "mocap tracks: " + title.replace("map ", "")
    assert report["throughput_picture"] == str(tmp_path / "logs" / "throughput.png")
    # Hours of mocap are kept thinned: a robot standing still is one sample, however many came.
    tracks = json.loads((tmp_path / "logs" / "tracks.json").read_text())
    assert [len(tracks[r]) for r in robots] == [1, 1, 1, 1] and len(feeder.sent) > 4 * 4
    assert report["max_outside_map_m"] == 0.0
