"""StepGate: the mapf/state preamble of the nodes that act on states (fleet, map, step and move checks, repeats,
done, new episodes)."""

from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.step_gate import DONE, DROP, GO, REPEAT, StepGate

GRID = GridMap.from_rows(["...", ".@.", "..."])   # obstacle at (1, 1)
ROBOTS = ("limo1", "limo2")
CELLS = [(0, 0), (2, 2)]


def state(step=0, positions=CELLS, episode="ep-1", done=False, goals=None):
    return {"episode": episode, "step": step, "positions": [list(p) for p in positions],
            "goals": [list(g) for g in (goals if goals is not None else CELLS)], "t_max": 9, "done": done}


def go(gate, s):
    """Admit ``s``, record it when it goes through; the admission."""
    a = gate.admit(s)
    if a.kind in (GO, DONE):
        gate.record(a)
    return a


def test_the_first_state_of_each_episode_is_new_and_the_next_ones_are_not():
    gate = StepGate(ROBOTS)
    assert [go(gate, s).new_episode for s in (state(0), state(1), state(0, episode="ep-2"), state(1, episode="ep-2"))
            ] == [True, False, True, False]
    assert gate.episode == "ep-2" and gate.last == ("ep-2", 1)


def test_a_repeat_of_the_recorded_step_is_silent_and_nothing_counts_until_recorded():
    gate = StepGate(ROBOTS)
    a = gate.admit(state(0))
    assert a.go and a.reason == "" and a.key == ("ep-1", 0)
    assert gate.admit(state(0)).go and not gate.admit(state(0)).new_episode   # not recorded: goes again
    gate.record(a)
    r = gate.admit(state(0))
    assert r.kind == REPEAT and not r.go and r.reason == ""
    assert gate.admit(state(0, positions=[(1, 0), (2, 2)])).kind == REPEAT   # the same step is enough


def test_by_cells_the_same_step_with_other_cells_goes_through_again():
    gate = StepGate(ROBOTS, by_cells=True)
    go(gate, state(0))
    assert gate.admit(state(0)).kind == REPEAT
    other = gate.admit(state(0, positions=[(1, 0), (2, 2)]))
    assert other.go and not other.new_episode and other.key == ("ep-1", 0, str([[1, 0], [2, 2]]))


def test_a_state_of_another_fleet_size_is_dropped_with_its_counts():
    a = StepGate(ROBOTS).admit(state(0, positions=CELLS[:1]))
    assert a.kind == DROP and a.reason == "dropped mapf/state: 1 positions and 2 goals for 2 robots"
    a = StepGate(ROBOTS).admit(state(0, goals=CELLS * 2))
    assert a.kind == DROP and "2 positions and 4 goals for 2 robots" in a.reason


def test_cells_off_the_map_or_on_an_obstacle_are_dropped_naming_the_robot():
    gate = StepGate(ROBOTS, GRID)
    a = gate.admit(state(3, positions=[(0, 0), (1, 1)]))
    assert a.kind == DROP and a.reason == ("dropped mapf/state of episode 'ep-1' step 3: robot 'limo2' at (1, 1) is "
                                           "on an obstacle")
    a = gate.admit(state(3, positions=[(3, 0), (1, 1)]))
    assert a.kind == DROP and a.reason.endswith("robot 'limo1' at (3, 0) is off the map")
    assert gate.episode is None and gate.admit(state(3)).new_episode      # a dropped state opens nothing
    assert StepGate(ROBOTS).admit(state(0, positions=[(1, 1), (9, 9)])).go   # without a map: not checked


def test_an_earlier_step_of_the_current_episode_is_dropped():
    gate = StepGate(ROBOTS)
    go(gate, state(5))
    a = gate.admit(state(4))
    assert a.kind == DROP and a.reason == "dropped mapf/state of episode 'ep-1' step 4: older than the current step 5"
    assert gate.admit(state(6)).go
    assert gate.admit(state(0, episode="ep-2")).new_episode                # another episode: nothing to follow
    assert StepGate(ROBOTS).admit(state(0)).go and go(StepGate(ROBOTS), state(0)).go


def test_a_step_more_than_one_ahead_is_dropped_and_the_pair_after_a_missed_state_is_taken():
    gate = StepGate(ROBOTS, GRID)
    go(gate, state(2))
    a = gate.admit(state(5))
    assert a.kind == DROP and a.reason == ("dropped mapf/state of episode 'ep-1' step 5: 3 steps ahead of the current "
                                           "step 2")
    assert gate.admit(state(3)).go                                         # the true next step still goes
    # A node that missed a state (depth-1 latched topic) sees step 4 after 2: dropped, then 5 one move on is taken.
    assert gate.admit(state(4)).kind == DROP
    assert go(gate, state(5, positions=[(1, 0), (2, 2)])).go
    assert gate.admit(state(6, positions=[(2, 0), (2, 2)])).go
    lone = StepGate(ROBOTS, GRID)
    go(lone, state(2))
    assert lone.admit(state(4)).kind == DROP
    assert lone.admit(state(5, positions=[(2, 0), (2, 2)])).kind == DROP   # not one move from the dropped one
    assert lone.admit(state(7)).kind == DROP                               # nor one step after it


def test_a_robot_farther_than_one_cell_per_step_is_dropped_naming_it():
    gate = StepGate(ROBOTS, GRID)
    go(gate, state(2))
    a = gate.admit(state(3, positions=[(0, 2), (2, 2)]))
    assert a.kind == DROP and a.reason == ("dropped mapf/state of episode 'ep-1' step 3: robot 'limo1' at [0, 2] is 2 "
                                           "cells from [0, 0] since step 2")
    assert go(gate, state(3, positions=[(0, 1), (2, 2)])).go
    # by the steps between: two steps after the last recorded one of an earlier step, two cells are fine
    cells = StepGate(ROBOTS, GRID, by_cells=True)
    go(cells, state(2))
    go(cells, state(3, positions=[(0, 1), (2, 2)]))
    assert cells.admit(state(3, positions=[(0, 2), (2, 2)])).kind == DROP  # the same step, measured from step 2
    assert cells.admit(state(3, positions=[(1, 0), (2, 2)])).go
    assert cells.admit(state(4, positions=[(0, 2), (2, 2)])).go


def test_done_after_the_checks_by_default():
    gate = StepGate(ROBOTS, GRID)
    go(gate, state(2))
    assert gate.admit(state(2, done=True)).kind == REPEAT                   # the step already seen
    assert gate.admit(state(1, done=True)).kind == DROP
    assert gate.admit(state(3, positions=[(1, 1), (0, 0)], done=True)).kind == DROP
    a = gate.admit(state(3, done=True))
    assert a.kind == DONE and not a.go and a.key == ("ep-1", 3)
    gate.record(a)
    assert gate.last == ("ep-1", 3) and gate.episode == "ep-1"
    # A done state makes no episode current: the next episode's first state is still new.
    fresh = StepGate(ROBOTS)
    assert fresh.admit(state(0, episode="ep-9", done=True)).kind == DONE and fresh.episode is None


def test_done_first_reports_done_before_the_repeat_and_map_checks():
    gate = StepGate(ROBOTS, GRID, done_first=True)
    go(gate, state(2))
    assert gate.admit(state(2, done=True)).kind == DONE                     # the same step again, done
    assert gate.admit(state(2, positions=[(1, 1), (0, 0)], done=True)).kind == DONE
    assert gate.admit(state(2, positions=CELLS[:1], done=True)).kind == DROP   # the fleet size first


def test_a_tpg_state_may_follow_from_any_distance_and_a_lockstep_one_may_not():
    far = [(2, 0), (0, 2)]   # both robots 2 cells from where step 0 had them
    lock = StepGate(ROBOTS, GRID)
    go(lock, state(0))
    assert go(lock, state(1, positions=far)).kind == DROP
    tpg = StepGate(ROBOTS, GRID)
    go(tpg, {**state(0), "execution": "tpg", "window": 16})
    assert go(tpg, {**state(1, positions=far), "execution": "tpg", "window": 16}).kind == GO
    assert go(tpg, {**state(3, positions=far), "execution": "tpg", "window": 16}).kind == DROP   # steps still count
