"""Joint plans: actions per step, validation by replay, the sum-of-shortest-paths lower bound."""

import pytest

from llm_nar_ros.core.errors import MapError
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.instance import MAPFInstance
from llm_nar_ros.core.plan import check_plan, lower_bound, plan_actions


def instance(rows, starts, goals) -> MAPFInstance:
    return MAPFInstance(GridMap.from_rows(rows), starts, goals)


def test_plan_actions():
    paths = [[(0, 0), (1, 0), (1, 1)], [(2, 2)], [(2, 1), (2, 0), (2, 0), (1, 0)]]
    assert plan_actions(paths, 0) == [4, 0, 2]
    assert plan_actions(paths, 1) == [1, 0, 0]
    assert plan_actions(paths, 2) == [0, 0, 3]
    assert plan_actions(paths, 7) == [0, 0, 0]  # past every path's end: stay
    with pytest.raises(MapError, match="not neighbours"):
        plan_actions([[(0, 0), (1, 1)]], 0)


def test_valid_plan():
    inst = instance(["...", "...", "..."], ((0, 0), (2, 2)), ((2, 0), (2, 1)))
    assert check_plan(inst, [[(0, 0), (1, 0), (2, 0)], [(2, 2), (2, 1)]]) == []
    # Waiting before moving is fine; the agents' cells may be lists.
    assert check_plan(inst, [[[0, 0], [0, 0], [1, 0], [2, 0]], [[2, 2], [2, 1]]]) == []


def test_wrong_number_of_paths():
    inst = instance(["...", "...", "..."], ((0, 0), (2, 2)), ((2, 0), (2, 1)))
    assert check_plan(inst, [[(0, 0), (1, 0), (2, 0)]]) == ["1 paths for 2 agents"]


def test_wrong_ends():
    inst = instance(["...", "...", "..."], ((0, 0), (2, 2)), ((2, 0), (2, 1)))
    assert check_plan(inst, [[(0, 1), (1, 1)], [(2, 2), (2, 1)]]) == [
        "agent 0: path does not run from its start to its goal"]
    assert check_plan(inst, [[(0, 0), (1, 0)], []]) == [
        "agent 0: path does not run from its start to its goal",
        "agent 1: path does not run from its start to its goal"]


def test_jump_is_reported():
    inst = instance(["...", "...", "..."], ((0, 0),), ((2, 0),))
    (problem,) = check_plan(inst, [[(0, 0), (2, 0)]])
    assert problem.startswith("step 0:") and "not neighbours" in problem


def test_vertex_conflict_is_reported():
    inst = instance(["...", "...", "..."], ((0, 1), (2, 1)), ((1, 1), (1, 2)))
    problems = check_plan(inst, [[(0, 1), (1, 1)], [(2, 1), (1, 1), (1, 2)]])
    assert problems[0] == "step 0: invalid () reverted (0, 1)"
    assert "not every agent ends on its goal" in problems


def test_swap_conflict_is_reported():
    inst = instance(["..."], ((0, 0), (1, 0)), ((1, 0), (0, 0)))
    problems = check_plan(inst, [[(0, 0), (1, 0)], [(1, 0), (0, 0)]])
    assert problems[0] == "step 0: invalid () reverted (0, 1)"


def test_move_through_an_obstacle_is_reported():
    inst = instance([".@.", "..."], ((0, 1),), ((2, 1),))  # (1, 1) blocked
    problems = check_plan(inst, [[(0, 1), (1, 1), (2, 1)]])
    assert problems[0] == "step 0: invalid (0,) reverted ()"


def test_trailing_waits_do_not_match_the_arrival_step():
    # Agent 0's path is padded with a wait on its goal; agent 1 still travels, so the replay runs to the end.
    inst = instance(["...."], ((0, 0), (3, 0)), ((1, 0), (2, 0)))
    assert check_plan(inst, [[(0, 0), (1, 0), (1, 0)], [(3, 0), (3, 0), (2, 0)]]) == [
        "agent 0: arrival step 1 differs from path length 2"]


def test_padded_single_path_is_reported_not_raised():
    inst = instance(["..."], ((0, 0),), ((1, 0),))
    assert check_plan(inst, [[(0, 0), (1, 0), (1, 0)]]) == [
        "agent 0: arrival step 1 differs from path length 2"]


def test_leaving_the_goal_and_coming_back_while_another_agent_travels():
    inst = instance([".....", "....."], ((0, 0), (4, 1)), ((1, 0), (0, 1)))
    plan = [[(0, 0), (1, 0), (2, 0), (1, 0)], [(4, 1), (3, 1), (2, 1), (1, 1), (0, 1)]]
    assert check_plan(inst, plan) == []


def test_check_plan_does_not_raise_when_all_agents_touch_their_goals_early():
    inst = instance(["...."], ((0, 0), (3, 0)), ((1, 0), (2, 0)))
    # Step 1: both agents on their goals. Agent 1 then steps back to (3, 0) and returns at step 3.
    plan = [[(0, 0), (1, 0)], [(3, 0), (2, 0), (3, 0), (2, 0)]]
    assert check_plan(inst, plan) == []


def test_check_plan_does_not_raise_for_an_agent_starting_on_its_goal():
    inst = instance(["..."], ((1, 0),), ((1, 0),))
    assert check_plan(inst, [[(1, 0), (2, 0), (1, 0)]]) == []


def test_lower_bound_by_hand():
    # y=2: . @ .
    # y=1: . @ .
    # y=0: . . .
    inst = instance([".@.", ".@.", "..."], ((0, 2), (2, 0), (0, 0)), ((2, 2), (2, 1), (0, 0)))
    assert lower_bound(inst) == 6 + 1 + 0
