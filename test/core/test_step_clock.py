"""StepClock: hand-made pose sequences on a 5x4 room with 0.5 m cells; payloads validate against the schemas."""

import math

import pytest

from llm_nar_ros.core.env import MAPFEnv
from llm_nar_ros.core.fleet_config import FleetConfig
from llm_nar_ros.core.messages import validate
from llm_nar_ros.core.step_clock import MOVING, WAITING_ACTION, StepClock


def config(starts=(0, 0, 4, 3), goals=(4, 3, 0, 0), t_max=0, rows=(".....", ".....", ".....", ".....")):
    return FleetConfig.from_parameters({"map_rows": list(rows), "cell_size": 0.5, "map_origin": [0.0, 0.0],
                                        "robots": ["limo1", "limo2"], "starts": list(starts),
                                        "goals": list(goals), "t_max": t_max}, "test")


def make(**kw):
    clock_kw = {k: kw.pop(k) for k in ("step_timeout_s", "stop_on_collision", "collision_dist") if k in kw}
    return StepClock(config(**kw), "ep-1", **clock_kw)


def feed(clock, cells, t, offset=(0.0, 0.0)):
    for i, c in enumerate(cells):
        cx, cy = clock.config.grid.cell_centre(c)
        clock.update_pose(i, cx + offset[0], cy + offset[1], t)


def check(states, events):
    for s in states:
        validate("state", s)
    for e in events:
        validate("events", e)
    return states, events


def names(events):
    return [e["event"] for e in events]


def start(clock, cells=((0, 0), (4, 3)), t0=0.0):
    """Two samples 0.1 s apart (speed 0 from the second on), settled 0.2 s later: state 0 at t0 + 0.3."""
    feed(clock, cells, t0)
    feed(clock, cells, t0 + 0.1)
    assert check(*clock.tick(t0 + 0.29)) == ([], [])
    return check(*clock.tick(t0 + 0.3))


def test_state_0_once_settled_on_the_start_cells():
    clock = make()
    assert clock.tick(0.0) == ([], [])          # nothing seen yet
    states, events = start(clock)
    assert names(events) == ["episode_start"]
    assert states == [{"episode": "ep-1", "step": 0, "stamp": 0.3, "robots": ["limo1", "limo2"],
                       "positions": [[0, 0], [4, 3]], "goals": [[4, 3], [0, 0]], "t_max": 15, "done": False}]
    assert clock.phase == WAITING_ACTION
    assert clock.tick(0.5) == ([], [])          # state 0 only once


def test_settling_needs_distance_speed_and_time():
    clock = make()
    # 0.06 m from the centre (> settle_dist 0.05): never settled
    feed(clock, [(0, 0), (4, 3)], 0.0, offset=(0.06, 0.0))
    feed(clock, [(0, 0), (4, 3)], 0.1, offset=(0.06, 0.0))
    assert clock.tick(1.0) == ([], []) and not clock.settled(1.0)
    # 0.04 m/s (> settle_speed 0.03) while within 0.05 m: never settled
    clock = make()
    for k in range(6):
        feed(clock, [(0, 0), (4, 3)], 0.1 * k, offset=(-0.01 + 0.004 * k, 0.0))
    assert clock.tracks[0].speed == pytest.approx(0.04)
    assert not clock.settled(0.5)
    # speed is only measured over >= 0.1 s: a sample 0.05 s later does not change it
    clock = make()
    feed(clock, [(0, 0), (4, 3)], 0.0)
    feed(clock, [(0, 0), (4, 3)], 0.05, offset=(0.01, 0.0))
    assert clock.tracks[0].speed is None
    feed(clock, [(0, 0), (4, 3)], 0.1, offset=(0.02, 0.0))
    assert clock.tracks[0].speed == pytest.approx(0.2)


def test_not_on_the_start_cell_is_said_once_and_waited_for():
    clock = make()
    feed(clock, [(1, 0), (4, 3)], 0.0)
    feed(clock, [(1, 0), (4, 3)], 0.1)
    states, events = check(*clock.tick(0.3))
    assert states == [] and names(events) == ["info"]
    assert "limo1 is on [1, 0], not its start [0, 0]" in events[0]["detail"]
    assert clock.tick(0.4) == ([], [])
    states, events = start(clock, t0=1.0)
    assert names(events) == ["episode_start"] and states[0]["step"] == 0


def test_state_1_after_the_joint_action_and_the_new_cells():
    clock = make()
    start(clock)
    states, events, why = clock.on_joint_action({"episode": "ep-1", "step": 0, "actions": [4, 0],
                                                 "planner": "t"}, 0.5)
    assert (states, events, why) == ([], [], None) and clock.phase == MOVING
    # still settled on the old cell: no new state yet
    feed(clock, [(0, 0), (4, 3)], 0.6)
    assert clock.tick(0.9) == ([], [])
    feed(clock, [(1, 0), (4, 3)], 1.0)   # moved 0.5 m in 0.4 s: not still
    assert not clock.settled_robot(0, 1.0)
    feed(clock, [(1, 0), (4, 3)], 1.1)   # speed 0 from here: settled at 1.3
    assert clock.tick(1.29) == ([], [])
    states, events = check(*clock.tick(1.3))
    assert states[0]["step"] == 1 and states[0]["positions"] == [[1, 0], [4, 3]] and not states[0]["done"]
    assert names(events) == ["step"]
    assert clock.step == 1 and clock.phase == WAITING_ACTION


def test_wrong_step_or_episode_is_dropped():
    clock = make()
    start(clock)
    for bad in ({"episode": "ep-1", "step": 3, "actions": [4, 0], "planner": "t"},
                {"episode": "other", "step": 0, "actions": [4, 0], "planner": "t"},
                {"episode": "ep-1", "step": 0, "actions": [4], "planner": "t"}):
        states, events, why = clock.on_joint_action(bad, 0.5)
        assert (states, events) == ([], []) and why
    assert clock.phase == WAITING_ACTION


def test_all_stay_declares_the_next_state_at_once():
    clock = make()
    start(clock)
    states, events, why = clock.on_joint_action({"episode": "ep-1", "step": 0, "actions": [0, 0],
                                                 "planner": "t"}, 0.5)
    check(states, events)
    assert why is None and states[0]["step"] == 1 and states[0]["positions"] == [[0, 0], [4, 3]]
    assert states[0]["stamp"] == 0.5


def test_two_robots_in_one_cell_is_one_executed_collision():
    clock = make(starts=(3, 3, 4, 3), goals=(0, 0, 1, 0))
    start(clock, cells=((3, 3), (4, 3)))
    clock.on_joint_action({"episode": "ep-1", "step": 0, "actions": [4, 0], "planner": "t"}, 0.5)
    clock.update_pose(0, 2.25, 1.75, 0.6)                           # limo1 into limo2's cell (4, 3)
    states, events = check(*clock.tick(0.6))
    assert names(events) == ["collision"] and "0.000 m apart in one cell [4, 3]" in events[0]["detail"]
    assert clock.tick(0.7) == ([], []) and clock.executed_collisions == 1   # counted once while it lasts
    clock.update_pose(0, 1.9, 1.75, 0.8)                            # 0.35 m apart, other cells: over
    assert clock.tick(0.8) == ([], [])
    clock.update_pose(1, 2.05, 1.75, 0.9)                           # 0.15 m < collision_dist 0.2, cells differ
    states, events = check(*clock.tick(0.9))
    assert names(events) == ["collision"] and events[0]["detail"].endswith("0.150 m apart")
    assert clock.executed_collisions == 2


def test_following_into_a_cell_being_left_is_no_collision_but_settling_in_one_cell_is():
    clock = make(starts=(0, 0, 1, 0), goals=(4, 3, 0, 3), collision_dist=0.2)
    start(clock, cells=((0, 0), (1, 0)))
    clock.on_joint_action({"episode": "ep-1", "step": 0, "actions": [4, 4], "planner": "t"}, 0.5)
    clock.update_pose(0, 0.55, 0.25, 0.6)     # limo1's centre already in (1, 0) ...
    clock.update_pose(1, 0.95, 0.25, 0.6)     # ... which limo2, 0.4 m ahead, is still leaving
    assert clock.tick(0.6) == ([], [])
    # with collision_dist 0 only the settled cells can tell: both settle in (1, 0)
    clock = make(starts=(0, 0, 1, 0), goals=(4, 3, 0, 3), collision_dist=0.0)
    start(clock, cells=((0, 0), (1, 0)))
    clock.on_joint_action({"episode": "ep-1", "step": 0, "actions": [4, 0], "planner": "t"}, 0.5)
    feed(clock, [(1, 0), (1, 0)], 1.0)
    feed(clock, [(1, 0), (1, 0)], 1.1)
    states, events = check(*clock.tick(1.3))
    assert states[0]["positions"] == [[1, 0], [1, 0]]
    assert names(events) == ["collision", "info", "step"] and "settled in one cell [1, 0]" in events[0]["detail"]
    assert clock.executed_collisions == 1


def test_a_swap_between_states_is_an_executed_collision():
    clock = make(starts=(0, 0, 1, 0), goals=(4, 3, 0, 3))
    start(clock, cells=((0, 0), (1, 0)))
    # swap moves are reverted by the rules, so both are expected to stay; the robots swap anyway
    clock.on_joint_action({"episode": "ep-1", "step": 0, "actions": [4, 3], "planner": "t"}, 0.5)
    assert clock.expected == ((0, 0), (1, 0))
    feed(clock, [(1, 0), (0, 0)], 1.0)
    feed(clock, [(1, 0), (0, 0)], 1.1)
    states, events = check(*clock.tick(1.3))
    assert states[0]["positions"] == [[1, 0], [0, 0]]
    assert names(events) == ["collision", "info", "step"] and "swapped" in events[0]["detail"]
    assert clock.executed_collisions == 1


def test_obstacle_and_off_map_are_reported():
    clock = make(rows=(".....", ".....", ".....", ".@..."))   # obstacle at (1, 0)
    start(clock)
    clock.on_joint_action({"episode": "ep-1", "step": 0, "actions": [1, 0], "planner": "t"}, 0.5)
    clock.update_pose(0, 0.75, 0.25, 0.6)
    _, events = check(*clock.tick(0.6))
    assert names(events) == ["collision"] and "obstacle cell [1, 0]" in events[0]["detail"]
    clock.update_pose(0, -0.2, 0.25, 0.7)
    _, events = check(*clock.tick(0.7))
    assert names(events) == ["info"] and "off the map" in events[0]["detail"]
    with pytest.raises(ValueError, match="limo1"):
        clock.update_pose(0, math.nan, 0.25, 0.8)


def test_robot_timeout_finishes_the_episode():
    clock = make(step_timeout_s=2.0)
    start(clock)
    clock.on_joint_action({"episode": "ep-1", "step": 0, "actions": [4, 0], "planner": "t"}, 0.5)
    feed(clock, [(0, 0), (4, 3)], 1.0)
    stall = check(*clock.tick(2.4))[1]       # half the timeout: one stall event with the figures
    assert names(stall) == ["stall"] and "limo1: speed unknown, still on [0, 0], expected [1, 0]" in stall[0]["detail"]
    assert clock.tick(2.5) == ([], [])
    states, events = check(*clock.tick(2.51))
    assert names(events) == ["robot_timeout", "episode_finish"] and "limo1" in events[0]["detail"]
    m = events[1]["metrics"]
    assert m["reason"] == "robot_timeout" and m["steps"] == 0 and m["success_rate"] == 0.0
    assert m["average_step"] == 1.0 and m["soc"] == 30 and m["makespan"] == 15
    assert clock.done and clock.tick(3.0) == ([], [])


def test_episode_finish_at_goal_matches_mapf_env():
    clock = make(starts=(0, 0, 4, 3), goals=(1, 0, 4, 2))
    start(clock)
    clock.on_joint_action({"episode": "ep-1", "step": 0, "actions": [4, 2], "planner": "t"}, 0.5)
    feed(clock, [(1, 0), (4, 2)], 1.0)
    feed(clock, [(1, 0), (4, 2)], 1.1)
    states, events = check(*clock.tick(1.3))
    assert states[0]["done"] and states[0]["step"] == 1
    assert names(events) == ["step", "episode_finish"]
    env = MAPFEnv(clock.config.instance, t_max=15)
    env.step([4, 2])
    ref = env.metrics()
    assert events[1]["metrics"] == {"success_rate": 1.0, "average_step": ref.average_step, "csr": True,
                                    "soc": 2, "makespan": 1, "steps": 1, "t_max": 15,
                                    "executed_collisions": 0, "reason": "all_at_goal", "ok": True}
    assert ref.average_step == 2 / 30
    assert clock.on_joint_action({"episode": "ep-1", "step": 1, "actions": [0, 0], "planner": "t"}, 2.0)[2]


def test_t_max_ends_the_episode_and_arrivals_follow_the_env():
    clock = make(starts=(0, 0, 4, 3), goals=(1, 0, 0, 0), t_max=2)
    start(clock)
    clock.on_joint_action({"episode": "ep-1", "step": 0, "actions": [4, 0], "planner": "t"}, 0.5)
    feed(clock, [(1, 0), (4, 3)], 1.0)
    feed(clock, [(1, 0), (4, 3)], 1.1)
    states, _ = check(*clock.tick(1.3))
    assert not states[0]["done"] and clock.arrival == [1, None]
    states, events, _ = clock.on_joint_action({"episode": "ep-1", "step": 1, "actions": [0, 0],
                                               "planner": "t"}, 1.5)
    check(states, events)
    assert states[0]["done"] and states[0]["step"] == 2
    m = events[-1]["metrics"]
    assert m["reason"] == "t_max" and m["success_rate"] == 0.5 and m["soc"] == 1 + 2
    assert m["average_step"] == 3 / 4 and m["csr"] is False


def test_stop_on_collision():
    clock = make(stop_on_collision=True, starts=(3, 3, 4, 3), goals=(0, 0, 1, 0))
    start(clock, cells=((3, 3), (4, 3)))
    clock.on_joint_action({"episode": "ep-1", "step": 0, "actions": [4, 0], "planner": "t"}, 0.5)
    feed(clock, [(4, 3), (4, 3)], 1.0)
    feed(clock, [(4, 3), (4, 3)], 1.1)
    states, events = check(*clock.tick(1.3))
    # The contact ends the episode at once (no state is declared on it); the metrics say it failed.
    assert states == [] and names(events) == ["collision", "episode_finish"] and clock.done
    m = events[-1]["metrics"]
    assert m["reason"] == "collision" and m["executed_collisions"] == 1 and m["ok"] is False


def test_mocap_noise_does_not_keep_a_still_robot_unsettled():
    import random
    rng = random.Random(0)
    clock = make()
    cells = [(0, 0), (4, 3)]
    settled_at = None
    for k in range(100):                      # 100 Hz, 2 mm noise on each axis, like the mocap defaults
        t = k * 0.01
        for i, c in enumerate(cells):
            cx, cy = clock.config.grid.cell_centre(c)
            clock.update_pose(i, cx + rng.gauss(0, 0.002), cy + rng.gauss(0, 0.002), t)
        states, _ = clock.tick(t)
        if states and settled_at is None:
            settled_at = t
    assert settled_at is not None and settled_at <= 0.45   # 0.1 s to measure speed + 0.2 s settle_time


# -- wave 2: stamps, geofence, displacement, pauses, timeouts, the journal ------------------------------

def make_safe(**kw):
    clock_kw = {k: kw.pop(k) for k in ("step_timeout_s", "stop_on_collision", "max_pose_age_s", "action_timeout_s",
                                       "start_timeout_s") if k in kw}
    return StepClock(config(**kw), "ep-1", fleet_id="f1", **clock_kw)


def test_stale_poses_are_never_settled_on_and_named():
    clock = make_safe(max_pose_age_s=0.5)
    feed(clock, [(0, 0), (4, 3)], 0.0)
    feed(clock, [(0, 0), (4, 3)], 0.1)
    states, events = check(*clock.tick(1.0))       # settled long enough, but the newest poses are 0.9 s old
    assert states == [] and names(events) == ["stale", "stale"]
    assert events[0]["robots"] == ["limo1"] and events[0]["value"] == pytest.approx(0.9)
    assert check(*clock.tick(1.1)) == ([], [])     # said once while it lasts


def test_a_robot_beyond_the_geofence_ends_the_episode():
    clock = make_safe()
    start(clock)
    clock.on_joint_action({"episode": "ep-1", "step": 0, "actions": [4, 0], "planner": "t"}, 0.5)
    clock.update_pose(0, -0.5, 0.25, 0.6)          # 0.5 m west of the map; margin 0.25 m (half a cell)
    states, events = check(*clock.tick(0.6))
    assert names(events) == ["geofence", "episode_finish"] and "beyond the geofence" in events[0]["detail"]
    m = events[-1]["metrics"]
    assert m["reason"] == "geofence" and m["ok"] is False


def test_a_robot_two_cells_away_is_displaced():
    clock = make_safe()
    start(clock)
    clock.update_pose(0, 1.25, 0.25, 0.6)          # (2, 0): two cells from (0, 0), no joint action yet
    _, events = check(*clock.tick(0.6))
    assert names(events) == ["robot_displaced", "episode_finish"]
    assert events[-1]["metrics"]["reason"] == "robot_displaced"


def test_a_pause_holds_the_clock_and_shifts_the_deadline():
    clock = make_safe(step_timeout_s=2.0)
    start(clock)
    clock.on_joint_action({"episode": "ep-1", "step": 0, "actions": [4, 0], "planner": "t"}, 0.5)
    assert names(clock.pause("/mocap lost", 1.0)) == ["episode_paused"]
    assert clock.pause("/dispatcher lost", 1.1) == []       # one pause event while paused
    feed(clock, [(1, 0), (4, 3)], 2.0)
    feed(clock, [(1, 0), (4, 3)], 2.1)
    assert check(*clock.tick(2.4)) == ([], [])               # settled, but paused: no state
    assert clock.resume("/mocap lost", 3.0) == ([], [])      # still paused by the other
    _, ev = clock.resume("/dispatcher lost", 3.0)
    assert names(ev) == ["episode_resumed"] and clock.deadline == pytest.approx(2.5 + 2.0)
    feed(clock, [(1, 0), (4, 3)], 3.0)
    feed(clock, [(1, 0), (4, 3)], 3.1)
    states, events = check(*clock.tick(3.35))
    assert states[0]["step"] == 1 and states[0]["fleet"] == "f1"


def test_no_joint_action_within_the_timeout_fails_the_episode():
    clock = make_safe(action_timeout_s=5.0)
    start(clock)
    assert check(*clock.tick(5.0)) == ([], [])
    _, events = check(*clock.tick(5.4))
    assert names(events) == ["stall", "episode_finish"] and "no joint action for step 0" in events[0]["detail"]
    assert events[-1]["metrics"]["reason"] == "action_timeout"


def test_a_robot_never_seen_is_a_named_stall():
    clock = make_safe(start_timeout_s=2.0)
    clock.update_pose(0, 0.25, 0.25, 0.0)
    assert clock.tick(0.0) == ([], [])
    _, events = check(*clock.tick(2.5))
    assert names(events) == ["stall"] and "no mocap pose of limo2" in events[0]["detail"]


def test_the_journal_carries_an_episode_across_a_restart():
    clock = make_safe()
    start(clock)
    clock.on_joint_action({"episode": "ep-1", "step": 0, "actions": [4, 0], "planner": "t"}, 0.5)
    feed(clock, [(1, 0), (4, 3)], 1.0)
    feed(clock, [(1, 0), (4, 3)], 1.1)
    check(*clock.tick(1.3))
    clock.on_joint_action({"episode": "ep-1", "step": 1, "actions": [4, 0], "planner": "t"}, 1.4)
    snap = clock.snapshot()
    again = StepClock(config(), "another-id", fleet_id="f1")
    again.restore(snap, 10.0)
    assert (again.episode, again.step, again.phase, again.positions) == ("ep-1", 1, MOVING, ((1, 0), (4, 3)))
    feed(again, [(2, 0), (4, 3)], 10.0)
    feed(again, [(2, 0), (4, 3)], 10.1)
    states, events = check(*again.tick(10.3))
    assert states[0]["step"] == 2 and states[0]["positions"] == [[2, 0], [4, 3]]


def test_after_the_clock_jumps_back_old_and_new_poses_never_meet():
    """A restarted simulator under --speedup: its clock starts behind the old one. Its first poses replace
    the old ones (not dropped as out of order), and one robot's pre-restart pose beside another's new pose
    is no collision: the CI failure of simulator_restart (limo1's old pose and limo3's new one 0.02 m apart)."""
    clock = make_safe(max_pose_age_s=0.5, starts=(0, 0, 1, 0), goals=(3, 0, 4, 0))
    start(clock, cells=((0, 0), (1, 0)), t0=100.0)
    clock.on_joint_action({"episode": "ep-1", "step": 0, "actions": [4, 4], "planner": "t"}, 100.5)
    clock.update_pose(1, 1.25, 0.25, 100.6)        # limo2 on to (2, 0)
    clock.update_pose(0, 0.75, 0.25, 100.6)        # limo1 follows onto (1, 0), where limo2 starts; killed here
    assert "collision" not in names(check(*clock.tick(100.6))[1])
    # The new clock is at 90 s: limo2 is back on its start cell (1, 0), limo1's new pose has not come yet.
    clock.update_pose(1, 0.75, 0.25, 90.0)
    assert clock.tracks[1].t == 90.0 and clock.tracks[1].cell == (1, 0)   # replaced, not dropped
    _, events = check(*clock.tick(90.0))
    assert "collision" not in names(events) and clock.executed_collisions == 0
    assert names(events) == ["stale"] and "ahead of the graph clock" in events[0]["detail"]  # limo1's old pose
    clock.update_pose(0, 0.25, 0.25, 90.01)        # limo1's new pose: on its start cell (0, 0)
    assert clock.tracks[0].t == 90.01 and clock.tracks[0].speed is None  # a new track, no speed across
    _, events = check(*clock.tick(90.01))
    assert clock.executed_collisions == 0 and names(events) == []


def test_a_slightly_late_sample_is_still_dropped_as_out_of_order():
    clock = make_safe(max_pose_age_s=0.5)
    clock.update_pose(0, 0.25, 0.25, 10.0)
    clock.update_pose(0, 0.30, 0.25, 9.8)          # 0.2 s older: reordered in transport, not a new clock
    assert clock.tracks[0].t == 10.0 and clock.tracks[0].x == 0.25


def test_a_robot_at_rest_stays_settled_through_a_noisy_speed_blip():
    """Mocap noise lifts the fitted speed over settle_speed now and then; at 64 robots one was always in such a
    blip, so a step that needs every robot settled at one moment never came. Only a clear move (2 x
    settle_speed) or leaving the settle radius ends a rest."""
    clock = make()
    start(clock)
    c0 = clock.config.grid.cell_centre((0, 0))
    assert clock.settled_robot(0, 0.3)
    clock.update_pose(0, c0[0], c0[1], 0.32, velocity=(0.04, 0.0))     # a blip: 0.04 m/s >= settle_speed 0.03
    assert clock.settled_robot(0, 0.32)
    clock.update_pose(0, c0[0] + 0.01, c0[1], 0.34, velocity=(0.07, 0.0))  # a real start: > 2 x settle_speed
    assert not clock.settled_robot(0, 0.34)
    clock.update_pose(0, c0[0], c0[1], 0.36, velocity=(0.0, 0.0))
    assert not clock.settled_robot(0, 0.36)                            # settle_time again before it counts
    clock.update_pose(0, c0[0], c0[1], 0.56, velocity=(0.0, 0.0))
    assert clock.settled_robot(0, 0.56)
    clock.update_pose(0, c0[0] + 0.06, c0[1], 0.58, velocity=(0.01, 0.0))  # slow, but off the settle radius
    assert not clock.settled_robot(0, 0.58)
