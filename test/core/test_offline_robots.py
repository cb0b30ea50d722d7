"""Offline robots: the planner's view of a lifelong state, the shield, the dispatcher's guard and the step gate."""

from llm_nar_ros.core.dispatch_guard import guard_step
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.offline import lifelong_view, shield_actions
from llm_nar_ros.core.step_gate import StepGate

GRID = GridMap.from_rows(["....."] * 3)
STAY, UP, DOWN, LEFT, RIGHT = range(5)


def state(step, positions, offline=(), blocked=(), tasks=None):
    n = len(positions)
    return {"episode": "e", "step": step, "stamp": 0.0, "robots": ["a", "b", "c"][:n],
            "positions": [list(p) for p in positions], "goals": [list(p) for p in positions], "t_max": 99,
            "done": False, "mode": "lifelong", "tasks": tasks or [None] * n, "offline": list(offline),
            "blocked": [list(c) for c in blocked]}


def test_the_view_has_no_goal_for_robots_without_a_task_or_offline():
    s = state(3, [(0, 0), (2, 0), (4, 2)], offline=["b"], blocked=[(2, 0), (3, 0)], tasks=["t1", "t2", None])
    s["goals"] = [[1, 2], [2, 2], [4, 2]]
    view = lifelong_view(s)
    assert view.goals == ((1, 2), None, None) and view.offline == {1} and view.blocked == {(2, 0), (3, 0)}


def test_the_shield_keeps_offline_robots_still_and_everyone_out_of_blocked_cells():
    positions = [(1, 0), (2, 0), (0, 1)]
    # a pushes right into b (offline), c goes down into (0, 0): allowed; b was told to move: it stays
    actions, why = shield_actions(GRID, positions, [RIGHT, UP, DOWN], {1}, {(2, 0), (2, 1)})
    assert actions == [STAY, STAY, DOWN] and set(why) == {0, 1}
    # a follower into a blocked cell the offline robot stands beside
    actions, why = shield_actions(GRID, [(1, 1), (3, 1), (0, 1)], [RIGHT, STAY, RIGHT], {1}, {(2, 1)})
    assert actions == [STAY, STAY, STAY] and "blocked" in why[0]


def test_the_guard_holds_offline_robots_and_refuses_blocked_targets():
    mocap = [(1, 0), (2, 0), (0, 1)]
    g = guard_step(GRID, mocap, mocap, [RIGHT, LEFT, UP], hold={1: "offline"}, blocked=frozenset({(2, 0)}))
    assert g.targets == [(1, 0), (2, 0), (0, 2)]
    assert "offline" in g.refused[1] and "blocked" in g.refused[0]


def test_the_gate_lets_a_robot_rejoin_far_from_where_it_went_offline():
    gate = StepGate(["a", "b"], GRID)
    first = gate.admit(state(5, [(0, 0), (4, 2)], offline=["b"]))
    assert first.go
    gate.record(first)
    back = gate.admit(state(6, [(1, 0), (0, 2)]))   # b rejoins 6 cells away
    assert back.go, back.reason
    gate.record(back)
    jump = gate.admit(state(7, [(4, 0), (0, 2)]))   # a was online: a jump of 3 cells is refused
    assert not jump.go and "robot 'a'" in jump.reason


def test_a_rotation_is_found_and_a_shielded_window_waits_it_out():
    from llm_nar_ros.core.offline import rotating, shield_window

    square = [(0, 0), (1, 0), (1, 1), (0, 1)]
    turned = [(1, 0), (1, 1), (0, 1), (0, 0)]
    assert rotating(square, turned) == {0, 1, 2, 3}
    assert rotating([(0, 0), (1, 0)], [(1, 0), (2, 0)]) == set()          # following is no cycle
    grid = GridMap.from_ascii("....\n....\n")
    paths = [[square[i], turned[i]] for i in range(4)] + [[(3, 0), (3, 1)]]
    out = shield_window(grid, paths, set(), set(), no_rotations=True)
    assert [p[1] for p in out[:4]] == square and out[4] == [(3, 0), (3, 1)]   # the four wait, the fifth goes
    assert shield_window(grid, paths, set(), set())[0][1] == (1, 0)          # without the rule they turn
