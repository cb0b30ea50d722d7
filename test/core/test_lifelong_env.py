"""The lifelong environment, its task sources and the assignment: the one-shot rules on changing goals."""

import numpy as np
import pytest

from llm_nar_ros.core.assignment import assign_batch, assign_nearest
from llm_nar_ros.core.distance_cache import DistanceCache, GoalDistanceView
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.lifelong_env import LifelongEnv, executed_conflicts
from llm_nar_ros.core.task_source import RestartGoals, TaskPool
from llm_nar_ros.core.tasks import GoalRefused, Task, check_task, goal_refusal

STAY, UP, DOWN, LEFT, RIGHT = range(5)
# Two rooms joined by nothing: (0..2, y) on the left, (4, y) alone on the right.
SPLIT = GridMap.from_rows(["...@.", "...@.", "...@."])


def test_goal_refusal_names_the_reason():
    assert goal_refusal(SPLIT, (9, 0)) == "(9, 0) is outside the 5x3 map"
    assert goal_refusal(SPLIT, (3, 1)) == "(3, 1) is on an obstacle"
    assert goal_refusal(SPLIT, (4, 1), start=(0, 0)) == "(4, 1) is unreachable from (0, 0)"
    assert goal_refusal(SPLIT, (2, 2), start=(0, 0)) is None
    with pytest.raises(GoalRefused, match="task 7: errand 1: .* unreachable from"):
        check_task(SPLIT, Task(7, ((0, 0), (4, 0))))


def test_a_robot_finishes_errands_in_order_and_the_pool_reveals_the_next_task():
    grid = GridMap.empty(5, 1)
    cache = DistanceCache(grid)
    tasks = [Task(0, ((2, 0), (0, 0))), Task(1, ((4, 0),))]
    pool = TaskPool(grid, tasks, reveal=1, cache=cache, seed=0)
    env = LifelongEnv(grid, [(0, 0)], pool, cache)
    assert env.goals() == [(2, 0)]
    env.step([RIGHT])
    env.step([RIGHT])                       # on the first errand: the second becomes the goal
    assert env.goals() == [(0, 0)] and env.counters.errands_finished == 1 and env.counters.tasks_finished == 0
    env.step([LEFT])
    step = env.step([LEFT])                 # task 0 done: task 1 (revealed now) is taken at once
    assert step.tasks_done == [(0, 0)] and env.goals() == [(4, 0)]
    assert env.counters.events == [[2, 0, 0, 1], [4, 0, 0, 2]]
    assert env.counters.latencies == [4]
    for _ in range(4):
        env.step([RIGHT])
    assert env.counters.tasks_finished == 2
    assert env.goals() == [(2, 0)]          # the file wraps round, as LoRR's task manager does


def test_the_step_rules_hold_and_idle_robots_are_counted():
    grid = GridMap.empty(3, 1)
    cache = DistanceCache(grid)
    pool = TaskPool(grid, [Task(0, ((2, 0),))], reveal=1, cache=cache, seed=0)
    env = LifelongEnv(grid, [(0, 0), (1, 0)], pool, cache)
    assert env.goals() == [None, (2, 0)]    # robot 1 is nearer
    step = env.step([RIGHT, LEFT])          # a swap: both go back
    assert step.reverted == (0, 1) and env.positions == [(0, 0), (1, 0)]
    step = env.step([UP, STAY])             # off the map: a wait, counted
    assert step.invalid == (0,) and env.counters.invalid == 1
    assert env.counters.idle_robot_steps == 2 and env.counters.executed_collisions == 0


def test_executed_conflicts_counts_vertex_and_swap():
    assert executed_conflicts([(0, 0), (1, 0)], [(1, 0), (0, 0)]) == 1
    assert executed_conflicts([(0, 0), (2, 0)], [(1, 0), (1, 0)]) == 1
    assert executed_conflicts([(0, 0), (1, 0)], [(1, 0), (2, 0)]) == 0   # following is allowed


def test_restart_goals_are_seeded_free_reachable_and_new():
    a, b = RestartGoals(SPLIT, 2, seed=3), RestartGoals(SPLIT, 2, seed=3)
    draws = [a.new_goal(0, (0, 0)) for _ in range(30)]
    assert draws == [b.new_goal(0, (0, 0)) for _ in range(30)]
    assert all(SPLIT.is_free(c) and c != (0, 0) and c[0] <= 2 for c in draws)
    assert len(set(draws)) > 3
    assert a.new_goal(1, (4, 1)) in ((4, 0), (4, 2))   # the right pocket: only its own cells
    other = RestartGoals(SPLIT, 2, seed=4)
    assert [other.new_goal(0, (0, 0)) for _ in range(30)] != draws


def test_assignment_takes_true_distance_not_manhattan():
    # Robot 0 is 2 cells from the goal as the crow flies, but a wall between makes it 4 on foot; robot 1 is
    # 3 cells away in both measures.
    grid = GridMap.from_rows(["....", ".@..", ".@..", "...."])
    cache = DistanceCache(grid)
    goal = (2, 1)
    task = Task(0, (goal,))
    idle = {0: (0, 1), 1: (3, 3)}
    assert cache.distance(idle[0], goal) == 4 and cache.distance(idle[1], goal) == 3
    rng = np.random.default_rng(0)
    assert assign_nearest(cache, idle, [task], rng) == {1: task}
    assert assign_batch(cache, idle, [task], rng) == {1: task}


def test_batch_assignment_minimises_the_sum_where_greedy_does_not():
    grid = GridMap.empty(10, 1)
    cache = DistanceCache(grid)
    t0, t1 = Task(0, ((4, 0),)), Task(1, ((0, 0),))
    idle = {0: (3, 0), 1: (5, 0)}
    rng = np.random.default_rng(0)
    greedy = assign_nearest(cache, idle, [t0, t1], rng)     # task 0 first: robot 0 (1 away), robot 1 walks 5
    batch = assign_batch(cache, idle, [t0, t1], np.random.default_rng(0))
    cost = {k: sum(cache.distance(idle[r], t.errands[0]) for r, t in a.items()) for k, a in
            (("greedy", greedy), ("batch", batch))}
    assert greedy == {0: t0, 1: t1} and batch == {1: t0, 0: t1}
    assert cost == {"greedy": 6, "batch": 4}


def test_assignment_ties_are_seeded():
    grid = GridMap.empty(5, 1)
    cache = DistanceCache(grid)
    idle = {0: (0, 0), 1: (4, 0)}
    task = Task(0, ((2, 0),))
    winners = {next(iter(assign_nearest(cache, idle, [task], np.random.default_rng(s)))) for s in range(20)}
    assert winners == {0, 1}
    assert assign_nearest(cache, idle, [task], np.random.default_rng(5)) == \
        assign_nearest(cache, idle, [task], np.random.default_rng(5))


def test_goal_view_tracks_changes_and_survives_a_pickle():
    import pickle

    grid = GridMap.empty(4, 4)
    view = GoalDistanceView(DistanceCache(grid), [(0, 0), (3, 3)])
    assert view.at(0, (3, 3)) == 6 and view.at(1, (3, 3)) == 0
    assert view.set_goals([(0, 0), (0, 3)]) == [1]
    assert view.maps[1, 3, 0] == 0 and view.padded(1).shape == (2, 6, 6)
    back = pickle.loads(pickle.dumps(view))
    assert back.at(1, (3, 3)) == 3 and back.cache.maps      # the cache refills on demand


def test_the_pool_refuses_a_task_it_cannot_serve_and_reveals_the_next():
    cache = DistanceCache(SPLIT)
    tasks = [Task(0, ((0, 0), (4, 0))), Task(1, ((2, 2),))]     # task 0's second errand is in the other room
    pool = TaskPool(SPLIT, tasks, reveal=1, cache=cache, seed=0)
    env = LifelongEnv(SPLIT, [(0, 1)], pool, cache)
    assert env.goals() == [(2, 2)]
    assert pool.refused == [(0, "(4, 0) is unreachable from (0, 0)")]
