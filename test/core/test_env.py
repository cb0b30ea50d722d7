"""The joint-step rules, the episode end and the metrics, on hand-made scenes.

Actions: 0 stay, 1 up (+y), 2 down (-y), 3 left (-x), 4 right (+x).
"""

import numpy as np
import pytest

from llm_nar_ros.core.env import MAPFEnv, episode_metrics, resolve_joint_action
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.instance import MAPFInstance

STAY, UP, DOWN, LEFT, RIGHT = range(5)


def open_grid(w=5, h=None) -> GridMap:
    return GridMap.empty(w, h or w)


def resolve(grid, positions, actions):
    nxt, executed, invalid, reverted = resolve_joint_action(grid, positions, actions)
    return [tuple(c) for c in nxt], list(executed), list(invalid), list(reverted)


def make_env(rows, starts, goals, t_max=None) -> MAPFEnv:
    return MAPFEnv(MAPFInstance(GridMap.from_rows(rows), starts, goals), t_max=t_max)


# -- single-agent rules ------------------------------------------------------------------------------------
def test_legal_moves_in_every_direction():
    g = open_grid(3)
    assert resolve(g, [(1, 1)], [UP]) == ([(1, 2)], [UP], [], [])
    assert resolve(g, [(1, 1)], [DOWN]) == ([(1, 0)], [DOWN], [], [])
    assert resolve(g, [(1, 1)], [LEFT]) == ([(0, 1)], [LEFT], [], [])
    assert resolve(g, [(1, 1)], [RIGHT]) == ([(2, 1)], [RIGHT], [], [])
    assert resolve(g, [(1, 1)], [STAY]) == ([(1, 1)], [STAY], [], [])


def test_move_into_obstacle_is_invalid_stay():
    g = GridMap.from_rows([".@.", "...", "..."])  # (1, 2) blocked
    assert resolve(g, [(1, 1)], [UP]) == ([(1, 1)], [STAY], [0], [])
    assert resolve(g, [(0, 2), (1, 0)], [RIGHT, UP]) == ([(0, 2), (1, 1)], [STAY, UP], [0], [])


def test_move_off_map_is_invalid():
    g = open_grid(3)
    assert resolve(g, [(0, 0)], [LEFT]) == ([(0, 0)], [STAY], [0], [])
    assert resolve(g, [(0, 0)], [DOWN]) == ([(0, 0)], [STAY], [0], [])
    assert resolve(g, [(2, 2)], [UP]) == ([(2, 2)], [STAY], [0], [])
    assert resolve(g, [(2, 2)], [RIGHT]) == ([(2, 2)], [STAY], [0], [])


@pytest.mark.parametrize("bad", [None, 1.0, 4.0, "1", -1, 5, 99, True, False, np.float64(1.0), np.True_, [1]])
def test_non_actions_are_invalid_stays(bad):
    g = open_grid(3)
    assert resolve(g, [(1, 1), (0, 0)], [bad, RIGHT]) == ([(1, 1), (1, 0)], [STAY, RIGHT], [0], [])


@pytest.mark.parametrize("act,cell", [(np.int64(1), (1, 2)), (np.int8(2), (1, 0)), (np.uint8(3), (0, 1)),
                                      (np.int32(4), (2, 1)), (np.int16(0), (1, 1))])
def test_numpy_integer_actions_accepted(act, cell):
    nxt, executed, invalid, reverted = resolve(open_grid(3), [(1, 1)], [act])
    assert nxt == [cell] and invalid == [] and reverted == []
    assert executed == [int(act)] and type(executed[0]) is int


def test_numpy_action_array_accepted():
    g = open_grid(3)
    assert resolve(g, [(0, 0), (2, 2)], np.array([RIGHT, DOWN])) == ([(1, 0), (2, 1)], [RIGHT, DOWN], [], [])


def test_missing_actions_are_invalid():
    g = open_grid(3)
    assert resolve(g, [(0, 0), (2, 2), (1, 1)], [RIGHT]) == ([(1, 0), (2, 2), (1, 1)], [RIGHT, 0, 0], [1, 2], [])


# -- conflicts ---------------------------------------------------------------------------------------------
def test_vertex_conflict_both_revert():
    g = open_grid(3)
    # A (0, 1) right and B (2, 1) left both enter (1, 1); C moves elsewhere undisturbed.
    assert resolve(g, [(0, 1), (2, 1), (0, 0)], [RIGHT, LEFT, RIGHT]) == (
        [(0, 1), (2, 1), (1, 0)], [STAY, STAY, RIGHT], [], [0, 1])
    # Three agents into one cell.
    assert resolve(g, [(0, 1), (2, 1), (1, 2)], [RIGHT, LEFT, DOWN]) == (
        [(0, 1), (2, 1), (1, 2)], [0, 0, 0], [], [0, 1, 2])


def test_moving_into_a_staying_agent_reverts_the_mover_only():
    g = open_grid(3)
    assert resolve(g, [(0, 0), (1, 0)], [RIGHT, STAY]) == ([(0, 0), (1, 0)], [0, 0], [], [0])
    # An agent whose own move was invalid stays too, and blocks a mover.
    assert resolve(g, [(0, 0), (1, 0)], [RIGHT, DOWN]) == ([(0, 0), (1, 0)], [0, 0], [1], [0])


def test_swap_conflict_both_revert():
    g = open_grid(3)
    assert resolve(g, [(0, 0), (1, 0)], [RIGHT, LEFT]) == ([(0, 0), (1, 0)], [0, 0], [], [0, 1])
    assert resolve(g, [(1, 1), (1, 2)], [UP, DOWN]) == ([(1, 1), (1, 2)], [0, 0], [], [0, 1])


def test_following_into_a_vacated_cell_is_allowed():
    g = open_grid(4, 1)
    # A (0, 0) follows B (1, 0) who moves on to (2, 0).
    assert resolve(g, [(0, 0), (1, 0)], [RIGHT, RIGHT]) == ([(1, 0), (2, 0)], [RIGHT, RIGHT], [], [])
    # A train of three.
    assert resolve(g, [(0, 0), (1, 0), (2, 0)], [RIGHT] * 3) == ([(1, 0), (2, 0), (3, 0)], [RIGHT] * 3, [], [])


def test_revert_cascades_down_a_chain():
    g = open_grid(4, 1)
    # C (2, 0) stays: B moving into it reverts, so A following B reverts too.
    assert resolve(g, [(0, 0), (1, 0), (2, 0)], [RIGHT, RIGHT, STAY]) == (
        [(0, 0), (1, 0), (2, 0)], [0, 0, 0], [], [0, 1])
    # B's move off the map is invalid; A following B then reverts.
    g2 = open_grid(2, 1)
    assert resolve(g2, [(0, 0), (1, 0)], [RIGHT, RIGHT]) == ([(0, 0), (1, 0)], [0, 0], [1], [0])
    # A swap at the head of a train: B and C swap (both revert), then A (following B) reverts.
    assert resolve(g, [(0, 0), (1, 0), (2, 0)], [RIGHT, RIGHT, LEFT]) == (
        [(0, 0), (1, 0), (2, 0)], [0, 0, 0], [], [0, 1, 2])


def test_rotation_of_a_full_cycle_is_allowed():
    # A 3-cycle is impossible on a 4-connected grid (it is bipartite); the shortest cycle is the 2 x 2 square.
    g = open_grid(2)
    positions = [(0, 0), (0, 1), (1, 1), (1, 0)]
    actions = [UP, RIGHT, DOWN, LEFT]  # counter-clockwise cells, each agent moves to the next one
    assert resolve(g, positions, actions) == ([(0, 1), (1, 1), (1, 0), (0, 0)], actions, [], [])
    # A 6-cycle around a 3 x 2 block.
    g6 = open_grid(3, 2)
    ring = [(0, 0), (0, 1), (1, 1), (2, 1), (2, 0), (1, 0)]
    acts = [UP, RIGHT, RIGHT, DOWN, LEFT, LEFT]
    assert resolve(g6, ring, acts) == (ring[1:] + ring[:1], acts, [], [])


def test_three_agents_circling_with_one_free_cell():
    g = open_grid(2)
    assert resolve(g, [(0, 0), (0, 1), (1, 1)], [UP, RIGHT, DOWN]) == (
        [(0, 1), (1, 1), (1, 0)], [UP, RIGHT, DOWN], [], [])


def test_blocked_cycle_reverts_everyone_behind_the_stayer():
    g = open_grid(2)
    # The fourth agent stays: the third cannot enter its cell, then the second, then the first.
    assert resolve(g, [(0, 0), (0, 1), (1, 1), (1, 0)], [UP, RIGHT, DOWN, STAY]) == (
        [(0, 0), (0, 1), (1, 1), (1, 0)], [0, 0, 0, 0], [], [0, 1, 2])


def test_positions_input_not_modified():
    positions = [(0, 0), (1, 0)]
    resolve_joint_action(open_grid(3), positions, [RIGHT, LEFT])
    assert positions == [(0, 0), (1, 0)]


# -- episodes ----------------------------------------------------------------------------------------------
def test_step_outcome_and_history():
    env = make_env(["...", "...", "..."], ((0, 0), (2, 2)), ((2, 0), (0, 2)))
    out = env.step([RIGHT, LEFT])
    assert out.positions == ((1, 0), (1, 2)) and out.executed == (RIGHT, LEFT)
    assert out.invalid == () and out.reverted == () and out.done is False
    assert env.t == 1 and env.history == [((0, 0), (2, 2)), ((1, 0), (1, 2))]


def test_agents_may_leave_their_goal_and_arrival_resets():
    env = make_env(["...", "...", "..."], ((1, 1), (0, 0)), ((1, 1), (2, 0)))
    assert env.arrival == [0, None] and not env.done
    env.step([UP, RIGHT])                 # agent 0 leaves its goal
    assert env.positions == ((1, 2), (1, 0)) and env.arrival == [None, None]
    env.step([DOWN, STAY])                # back on its goal at step 2
    assert env.arrival == [2, None]
    out = env.step([STAY, RIGHT])         # agent 1 arrives at step 3
    assert env.arrival == [2, 3] and out.done and env.all_at_goal


def test_episode_ends_when_all_agents_are_on_their_goals():
    env = make_env(["...."], ((0, 0), (3, 0)), ((1, 0), (2, 0)))
    out = env.step([RIGHT, LEFT])
    assert out.done and env.all_at_goal and env.t == 1
    with pytest.raises(RuntimeError, match="finished episode"):
        env.step([STAY, STAY])


def test_episode_ends_at_t_max():
    env = make_env(["...."], ((0, 0),), ((3, 0),), t_max=2)
    assert env.t_max == 2
    assert env.step([RIGHT]).done is False
    out = env.step([STAY])
    assert out.done and not env.all_at_goal and env.t == 2
    with pytest.raises(RuntimeError):
        env.step([RIGHT])
    assert make_env(["...."], ((0, 0),), ((3, 0),)).t_max == 12  # default: the instance's 3 x side


def test_already_solved_at_start():
    env = make_env(["..."], ((0, 0), (2, 0)), ((0, 0), (2, 0)))
    assert env.done and env.t == 0
    with pytest.raises(RuntimeError):
        env.step([STAY, STAY])
    m = env.metrics()
    assert (m.success_rate, m.average_step, m.csr, m.soc, m.makespan, m.steps) == (1.0, 0.0, True, 0, 0, 0)


def test_reset_restores_the_start():
    env = make_env(["...", "...", "..."], ((0, 0),), ((2, 0),), t_max=5)
    env.step([UP])  # (0, 1)
    env.step([UP])  # (0, 2)
    env.step([UP])  # off the map: invalid
    assert env.invalid_moves == 1
    assert env.reset() == ((0, 0),)
    assert env.t == 0 and env.history == [((0, 0),)] and env.invalid_moves == 0 and env.arrival == [None]


def test_metrics_of_a_failed_episode_by_hand():
    # 3 x 3 open map, t_max 4.  a0 (0,0)->(2,0); a1 (0,2)->(0,1); a2 (2,2)->(1,1) (never arrives).
    env = make_env(["...", "...", "..."], ((0, 0), (0, 2), (2, 2)), ((2, 0), (0, 1), (1, 1)), t_max=4)
    o1 = env.step([RIGHT, DOWN, UP])        # a1 arrives (step 1); a2 off the map: invalid
    assert o1.positions == ((1, 0), (0, 1), (2, 2)) and o1.invalid == (2,)
    o2 = env.step([RIGHT, RIGHT, LEFT])     # a0 arrives (step 2); a1 leaves its goal
    assert o2.positions == ((2, 0), (1, 1), (1, 2)) and env.arrival == [2, None, None]
    o3 = env.step([STAY, STAY, DOWN])       # a2 moves into a1, who stays: reverted
    assert o3.positions == ((2, 0), (1, 1), (1, 2)) and o3.reverted == (2,)
    o4 = env.step([STAY, LEFT, RIGHT])      # a1 back on its goal at step 4; t_max reached
    assert o4.positions == ((2, 0), (0, 1), (2, 2)) and o4.done
    assert env.arrival == [2, 4, None]
    m = env.metrics()
    assert m.agents == 3
    assert m.success_rate == pytest.approx(2 / 3)
    assert m.average_step == pytest.approx((2 + 4 + 4) / (3 * 4))
    assert m.csr is False
    assert m.soc == 10 and m.makespan == 4 and m.steps == 4 and m.t_max == 4
    assert m.invalid_moves == 1 and m.reverted_moves == 1
    d = m.as_dict()
    assert d["soc"] == 10 and d["csr"] is False and set(d) == {
        "agents", "success_rate", "average_step", "csr", "soc", "makespan", "steps", "t_max", "invalid_moves",
        "reverted_moves"}


def test_metrics_of_a_successful_episode_by_hand():
    # 3 x 3, default t_max 9: a0 arrives at step 1, a1 at step 2.
    env = make_env(["...", "...", "..."], ((0, 0), (2, 2)), ((1, 0), (2, 0)))
    env.step([RIGHT, DOWN])
    env.step([STAY, DOWN])
    assert env.done and env.arrival == [1, 2]
    m = env.metrics()
    assert (m.success_rate, m.csr, m.soc, m.makespan, m.steps, m.t_max) == (1.0, True, 3, 2, 2, 9)
    assert m.average_step == pytest.approx(3 / 18)
    assert (m.invalid_moves, m.reverted_moves) == (0, 0)


def test_episode_counts_invalid_and_reverted_moves():
    env = make_env(["...."], ((0, 0), (1, 0)), ((3, 0), (2, 0)), t_max=10)
    env.step([RIGHT, LEFT])      # swap: 2 reverted
    env.step([LEFT, STAY])       # off the map: 1 invalid
    env.step([RIGHT, STAY])      # into a stayer: 1 reverted
    env.step([7, "x"])           # 2 invalid
    m = env.metrics()
    assert (m.invalid_moves, m.reverted_moves, m.steps) == (3, 3, 4)


def test_episode_metrics_function():
    m = episode_metrics([0, None, 3], steps=5, t_max=5, invalid_moves=2, reverted_moves=1)
    assert m.soc == 8 and m.makespan == 5 and m.steps == 5
    assert m.success_rate == pytest.approx(2 / 3) and m.average_step == pytest.approx(8 / 15)
    assert m.csr is False and m.invalid_moves == 2 and m.reverted_moves == 1


def test_more_actions_than_agents_is_a_caller_error():
    with pytest.raises(ValueError, match="3 entries for 2 agents"):
        resolve_joint_action(open_grid(3), [(0, 0), (2, 2)], [STAY, STAY, UP])
