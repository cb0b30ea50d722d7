"""StepClock in lifelong mode: goals from task_manager, no end at the goals, robots offline and back."""

import json

import pytest

from llm_nar_ros.core.fleet_config import FleetConfig
from llm_nar_ros.core.messages import validate
from llm_nar_ros.core.step_clock import DONE, MOVING, WAITING_ACTION, StepClock


def config(robots=("limo1", "limo2", "limo3"), starts=(0, 0, 4, 3, 2, 1)):
    return FleetConfig.from_parameters({"map_rows": ["....."] * 4, "cell_size": 0.5, "map_origin": [0.0, 0.0],
                                        "robots": list(robots), "starts": list(starts), "goals": list(starts),
                                        "t_max": 0, "mode": "lifelong"}, "test")


def make(**kw):
    kw.setdefault("max_pose_age_s", 0.5)
    kw.setdefault("offline_after_s", 1.0)
    return StepClock(config(), "life-1", lifelong=True, **kw)


class Fleet:
    """Feeds settled poses at 10 Hz in the clock's own time and checks every payload against its schema."""

    def __init__(self, clock, cells):
        self.clock, self.cells, self.t = clock, [tuple(c) for c in cells], 0.0
        self.silent: set = set()
        self.offsets: dict = {}   # robot -> (dx, dy) metres off its cell's centre
        self.states, self.events = [], []

    def run(self, seconds):
        for _ in range(int(round(seconds * 10))):
            self.t = round(self.t + 0.1, 6)
            for i, c in enumerate(self.cells):
                if i not in self.silent:
                    cx, cy = self.clock.config.grid.cell_centre(c)
                    dx, dy = self.offsets.get(i, (0.0, 0.0))
                    self.clock.update_pose(i, cx + dx, cy + dy, self.t)
            states, events = self.clock.tick(self.t)
            for s in states:
                validate("state", s)
            for e in events:
                validate("events", e)
            self.states += states
            self.events += events

    def act(self, actions, move=None):
        """The joint action of the current step; ``move`` the cells the robots settle on (default: as planned)."""
        step = self.clock.step
        states, events, why = self.clock.on_joint_action({"episode": "life-1", "step": step, "actions": actions},
                                                         self.t)
        assert why is None
        self.states += states
        self.events += events
        planned = [tuple(c) for c in (move or self.clock.expected)]
        # an offline robot is wherever it is (the clock's expected cell for it is only its books)
        self.cells = [self.cells[i] if i in self.clock.offline else c for i, c in enumerate(planned)]

    def named(self, name):
        return [e for e in self.events if e["event"] == name]


def started(**kw):
    clock = make(**kw)
    fleet = Fleet(clock, [(0, 0), (4, 3), (2, 1)])
    fleet.run(0.5)
    assert fleet.states and fleet.states[0]["step"] == 0 and clock.phase == WAITING_ACTION
    return clock, fleet


def test_the_goals_of_task_manager_ride_in_the_next_state_and_reaching_them_ends_nothing():
    clock, fleet = started(max_steps=5)
    s0 = fleet.states[0]
    assert s0["mode"] == "lifelong" and s0["tasks"] == [None, None, None] and s0["goals"] == s0["positions"]
    clock.set_goals([(1, 0), None, None], ["t-1", None, None])
    fleet.act([4, 0, 0])          # limo1 right, onto its goal
    fleet.run(0.5)
    s1 = fleet.states[-1]
    assert s1["step"] == 1 and s1["positions"][0] == [1, 0] and s1["goals"][0] == [1, 0] and s1["tasks"][0] == "t-1"
    assert clock.phase == WAITING_ACTION and not s1["done"]      # every robot on its goal: the run goes on
    for _ in range(4):
        fleet.act([0, 0, 0])
        fleet.run(1.2)            # an idle step lasts idle_step_s (nothing new to plan for)
    assert clock.phase == DONE and clock.reason == "steps"
    finish = fleet.named("episode_finish")[-1]["metrics"]
    assert finish["ok"] and finish["steps"] == 5 and finish["mode"] == "lifelong"


def test_an_idle_step_waits_for_new_goals_or_idle_step_s():
    clock, fleet = started(idle_step_s=1.0)
    fleet.act([0, 0, 0])
    fleet.run(0.5)
    assert fleet.states[-1]["step"] == 0 and clock.phase == MOVING     # nothing new: no state yet
    clock.set_goals([(1, 0), None, None], ["t-1", None, None])
    fleet.run(0.1)
    assert fleet.states[-1]["step"] == 1 and fleet.states[-1]["tasks"][0] == "t-1"   # news: declared at once
    fleet.act([0, 0, 0])
    fleet.run(0.5)
    assert fleet.states[-1]["step"] == 1
    fleet.run(0.6)
    assert fleet.states[-1]["step"] == 2                                 # idle_step_s passed


def test_duration_and_stop_are_clean_ends():
    clock, fleet = started(duration_s=2.0)
    fleet.run(2.5)
    assert clock.phase == DONE and clock.reason == "duration" and clock.metrics()["ok"]
    clock, fleet = started()
    events = clock.stop(fleet.t)
    assert [e["event"] for e in events] == ["episode_finish"] and events[0]["metrics"]["reason"] == "stopped"
    assert events[0]["metrics"]["ok"]


def test_a_stale_robot_goes_offline_and_the_others_go_on():
    clock, fleet = started(step_timeout_s=30.0)
    fleet.act([0, 3, 4])          # limo2 left, limo3 right
    fleet.silent.add(1)           # limo2's mocap drops mid-move
    fleet.run(2.0)
    off = fleet.named("robot_offline")
    assert [(e["robot"], e["cause"]) for e in off] == [("limo2", "stale")]
    assert off[0]["cells"] == [[3, 3], [4, 3]]                  # where it was and where it was going
    s1 = fleet.states[-1]
    assert s1["step"] == 1 and s1["offline"] == ["limo2"] and s1["positions"][1] == [4, 3]
    assert s1["blocked"] == [[3, 3], [4, 3]] and s1["tasks"][1] is None
    assert s1["positions"][2] == [3, 1]                          # limo3's step was declared without limo2
    # an action moving an offline robot does not move it in the clock's books
    fleet.act([0, 3, 0])
    assert clock.expected[1] == (4, 3)
    fleet.run(1.2)                # nothing moved: an idle step
    assert fleet.states[-1]["step"] == 2
    # its mocap comes back on the cell it reached: it rejoins there at the next declaration
    fleet.cells[1] = (3, 3)
    fleet.silent.clear()
    fleet.run(0.5)
    fleet.act([1, 0, 0])
    fleet.run(0.6)
    back = fleet.named("robot_online")
    assert [e["robot"] for e in back] == ["limo2"] and back[0]["cells"] == [[3, 3]]
    last = fleet.states[-1]
    assert last["offline"] == [] and last["blocked"] == [] and last["positions"][1] == [3, 3]
    assert clock.phase == WAITING_ACTION and clock.metrics()["offline_events"] == 1


def test_a_stuck_robot_goes_offline_at_the_step_timeout_instead_of_failing_the_fleet():
    clock, fleet = started(step_timeout_s=2.0)
    clock2, fleet2 = clock, fleet
    fleet2.act([1, 0, 0], move=[(0, 0), (4, 3), (2, 1)])  # limo1 told up, but never leaves (0, 0)
    fleet2.run(3.0)
    off = fleet2.named("robot_offline")
    assert [(e["robot"], e["cause"]) for e in off] == [("limo1", "stuck")]
    assert fleet2.states[-1]["step"] == 1 and clock2.phase == WAITING_ACTION
    assert not fleet2.named("robot_timeout")


def test_a_command_takes_a_robot_out_after_its_step_and_only_a_command_lets_it_back():
    clock, fleet = started()
    clock.command(2, "offline", fleet.t)
    fleet.act([0, 0, 1])          # limo3 finishes this move first
    fleet.run(0.5)
    off = fleet.named("robot_offline")
    assert [(e["robot"], e["cause"], e["cells"]) for e in off] == [("limo3", "command", [[2, 2]])]
    assert fleet.states[-1]["offline"] == ["limo3"]
    for _ in range(2):            # settled and fresh, but held out: it stays out
        fleet.act([0, 0, 0])
        fleet.run(1.2)
    assert fleet.states[-1]["offline"] == ["limo3"]
    clock.command(2, "online", fleet.t)
    fleet.act([0, 0, 0])
    fleet.run(1.2)
    assert fleet.states[-1]["offline"] == [] and [e["robot"] for e in fleet.named("robot_online")] == ["limo3"]


def test_the_journal_carries_offline_robots_and_goals_across_a_restart():
    clock, fleet = started()
    clock.set_goals([(1, 0), None, (2, 3)], ["a", None, "b"])
    clock.command(1, "offline", fleet.t)
    fleet.act([0, 0, 0])
    fleet.run(0.3)
    snap = json.loads(json.dumps(clock.snapshot()))
    again = make()
    again.restore(snap, fleet.t)
    assert again.offline == clock.offline and again.held_out == {1}
    assert again.state(fleet.t)["tasks"] == ["a", None, "b"] and again.state(fleet.t)["offline"] == ["limo2"]
    assert again.state(fleet.t)["goals"][0] == [1, 0]


def test_goals_of_another_fleet_size_are_refused():
    clock, _ = started()
    with pytest.raises(ValueError, match="goals for 2 robots"):
        clock.set_goals([None, None], [None, None, None])
    assert clock.phase in (WAITING_ACTION, MOVING)


def test_a_displaced_robot_goes_offline_instead_of_ending_the_run():
    clock, fleet = started()
    fleet.cells[2] = (4, 1)       # limo3 carried two cells off (2, 1) by hand
    fleet.run(0.3)
    off = fleet.named("robot_offline")
    assert [(e["robot"], e["cause"]) for e in off] == [("limo3", "displaced")]
    assert off[0]["cells"] == [[2, 1], [4, 1]] and fleet.named("robot_displaced")
    assert clock.phase == WAITING_ACTION and clock.reason is None      # the run goes on
    fleet.act([4, 0, 0])
    fleet.run(0.6)
    assert fleet.states[-1]["positions"][2] == [4, 1] and fleet.states[-1]["offline"] == []   # back where it stands


def test_a_robot_stopped_between_cells_is_brought_to_a_centre_before_it_rejoins():
    clock, fleet = started(step_timeout_s=30.0)
    fleet.act([0, 3, 0])
    fleet.silent.add(1)           # limo2's mocap drops while it moves from (4, 3) to (3, 3)
    fleet.run(1.5)
    assert [e["robot"] for e in fleet.named("robot_offline")] == ["limo2"]
    fleet.silent.clear()
    fleet.cells[1], fleet.offsets[1] = (4, 3), (-0.2, 0.0)   # back, 0.2 m off the centre of (4, 3)
    fleet.run(0.5)
    fleet.act([0, 0, 0])
    fleet.run(1.2)
    state = fleet.states[-1]
    assert state["offline"] == ["limo2"] and state["recover"] == ["limo2"]    # the dispatcher may centre it
    fleet.offsets.clear()         # centred
    fleet.run(0.5)
    fleet.act([0, 0, 0])
    fleet.run(1.2)
    assert fleet.states[-1]["offline"] == [] and fleet.states[-1]["recover"] == []
    assert [e["robot"] for e in fleet.named("robot_online")] == ["limo2"]


def test_a_robot_taken_out_by_command_is_never_driven_to_a_centre():
    clock, fleet = started()
    clock.command(0, "offline", fleet.t)
    fleet.act([0, 0, 0])
    fleet.run(1.2)
    fleet.offsets[0] = (0.15, 0.0)   # pushed by hand while it is serviced
    fleet.act([0, 0, 0])
    fleet.run(1.2)
    assert fleet.states[-1]["offline"] == ["limo1"] and fleet.states[-1]["recover"] == []
