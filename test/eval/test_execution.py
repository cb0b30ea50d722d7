"""The offline executors: lockstep without delays is today's run_episode / run_lifelong, TPG execution never
collides and gets every robot home under random holds, and TPG loses less than lockstep to delays."""

import functools

import numpy as np
import pytest

from llm_nar_ros.core.delays import DelayModel, DelaySpec
from llm_nar_ros.core.env import resolve_joint_action
from llm_nar_ros.core.errors import ConfigError
from llm_nar_ros.core.instance import generate_instance, random_instance
from llm_nar_ros.core.lifelong_env import LifelongEnv
from llm_nar_ros.core.movingai import read_map
from llm_nar_ros.core.task_source import RestartGoals
from llm_nar_ros.eval.episodes import run_episode
from llm_nar_ros.eval.evaluate import MAPS_DIR
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.instance import MAPFInstance
from llm_nar_ros.eval.execution import (STRICT, TpgOptions, make_delays, moves_per_robot, physical_release_share,
                                        run_execution_episode, run_execution_lifelong, solo_finish)
from llm_nar_ros.eval.lifelong import run_lifelong
from llm_nar_ros.planners import make_planner
from llm_nar_ros.planners.lifelong import make_lifelong_planner
from llm_nar_ros.planners.window import plan_window

SAME = ("success_rate", "average_step", "csr", "soc", "makespan", "steps", "t_max", "planner_invalid",
        "planner_reverted", "executed_collisions", "positions")


def one_shot(name: str):
    return make_planner(name, time_limit_s=2.0, anytime=False)


@functools.lru_cache(maxsize=None)
def random32():
    return read_map(MAPS_DIR / "random-32-32-10.map")


def lifelong_env(robots: int = 12, seed: int = 0) -> LifelongEnv:
    grid = random32()
    starts = random_instance(grid, robots, np.random.default_rng(seed)).starts
    return LifelongEnv(grid, starts, RestartGoals(grid, robots, seed=seed))


@pytest.mark.parametrize("planner", ["pibt", "expert", "lacam"])
def test_lockstep_without_delays_is_run_episode(planner):
    for seed in range(3):
        inst = generate_instance(10, 0.1, 8, seed)
        today = run_episode(one_shot(planner), inst)
        ticks = run_execution_episode(one_shot(planner), inst, "lockstep")
        assert {k: ticks[k] for k in SAME} == {k: today[k] for k in SAME}, (planner, seed)
        assert ticks["holds"] == ticks["dependency_wait_ticks"] == 0


@pytest.mark.parametrize("planner", ["pibt", "lacam"])
def test_lockstep_lifelong_without_delays_is_run_lifelong(planner):
    today = run_lifelong(lifelong_env(), make_lifelong_planner(planner, seed=0), 60, None, progress=False)
    env = lifelong_env()
    ticks = run_execution_lifelong(env, make_lifelong_planner(planner, seed=0), 60, "lockstep")
    for k in ("steps", "tasks_finished", "errands_finished", "throughput_per_step", "idle_share",
              "task_latency_p50_steps", "executed_collisions", "invalid_moves", "reverted_moves"):
        assert ticks[k] == today[k], k
    assert ticks["throughput_per_tick"] == today["throughput_per_step"]
    assert today["tasks_finished"] > 0


def test_a_held_mover_holds_the_lockstep_fleet():
    inst = generate_instance(10, 0.0, 6, 1)
    delays = make_delays(6, "0", 0)
    delays.hold(0, 5)     # robot 0 held for the first 5 ticks: the first step lands at tick 6
    res = run_execution_episode(one_shot("expert"), inst, "lockstep", delays)
    free = run_execution_episode(one_shot("expert"), inst, "lockstep")
    assert res["makespan"] == free["makespan"] + 5
    assert res["positions"][1:6] == [res["positions"][0]] * 5
    assert res["dependency_wait_ticks"] == 5


def test_tpg_keeps_the_others_moving_while_one_is_held():
    inst = generate_instance(10, 0.0, 6, 1)
    delays = make_delays(6, "0", 0)
    delays.hold(0, 5)
    res = run_execution_episode(one_shot("expert"), inst, "tpg", delays)
    assert res["executed_collisions"] == 0 and res["csr"]
    moved = [i for i in range(1, 6) if res["positions"][5][i] != res["positions"][0][i]]
    assert len(moved) >= 3, "the robots that do not need robot 0's cells go on"
    assert res["positions"][5][0] == res["positions"][0][0]


@pytest.mark.parametrize("seed", [3, 5, 8])
def test_a_lone_robot_under_holds_finishes_when_its_solo_floor_says(seed):
    # Nobody to wait for: the TPG's robot makes its moves whenever it is not held, as the floor's does.
    inst = generate_instance(10, 0.0, 1, seed)
    base = run_execution_episode(one_shot("expert"), inst, "tpg", make_delays(1, "0", seed))
    moves = moves_per_robot(base["positions"])
    assert moves[0] > 0 and solo_finish(moves, make_delays(1, "0", seed), 100) == [moves[0]]
    held = run_execution_episode(one_shot("expert"), inst, "tpg", make_delays(1, "0.3,1,3", seed))
    floor = solo_finish(moves, make_delays(1, "0.3,1,3", seed), 100)
    assert floor[0] > moves[0], "some hold fell on the robot's way"
    assert held["makespan"] == floor[0] and held["holds"] >= 1


def test_the_solo_floor_is_under_every_robot_of_a_fleet_under_holds():
    # Seed 2 with these holds pins nobody (a pinned robot's window re-routes the others: other paths, and the
    # floor, made of the paths without delays, bounds them no more).
    inst = generate_instance(12, 0.15, 10, 2)
    base = run_execution_episode(one_shot("lacam"), inst, "tpg", make_delays(10, "0", 2), t_max=400)
    moves = moves_per_robot(base["positions"])
    held = run_execution_episode(one_shot("lacam"), inst, "tpg", make_delays(10, "0.05,1,3", 2), t_max=400)
    assert held["csr"] and held["pin_remakes"] == 0 and held["holds"] >= 3
    floor = solo_finish(moves, make_delays(10, "0.05,1,3", 2), 400)
    assert max(moves) < max(floor) <= held["makespan"]
    with pytest.raises(ConfigError, match="the moves 3"):
        solo_finish([1, 2, 3], make_delays(10, "0", 1), 10)


@pytest.mark.parametrize("planner", ["pibt", "lacam", "expert"])
def test_tpg_under_random_holds_never_collides_and_gets_everyone_home(planner):
    ran = 0
    for seed in range(4):
        inst = generate_instance(12, 0.15, 10, seed)
        if not run_episode(one_shot(planner), inst, 400)["csr"]:
            continue      # one-shot PIBT is incomplete: an instance it cannot solve in lockstep says nothing here
        for spec in ("0", "0.05,1,6", "0.2,1,4"):
            res = run_execution_episode(one_shot(planner), inst, "tpg", make_delays(10, spec, seed), t_max=400)
            assert res["executed_collisions"] == 0, res["collision_details"]
            assert res["csr"], (planner, seed, spec)
            assert res["window_remakes"] >= 1
        ran += 1
    assert ran >= 2


def test_tpg_with_uneven_speeds_and_holds_re_makes_windows_with_moves_in_flight():
    """Slow robots are still moving when a window is re-made: the new window holds their cells until they land."""
    for seed in range(4):
        inst = generate_instance(12, 0.1, 10, seed)
        speed = np.random.default_rng(seed).choice([1.0, 0.5, 0.34], size=10).tolist()
        delays = DelayModel(10, DelaySpec(0.05, 1, 6), seed, speed=speed, integer=True)
        res = run_execution_episode(one_shot("lacam"), inst, "tpg", delays, t_max=600)
        assert res["executed_collisions"] == 0, res["collision_details"]
        assert res["csr"] and res["window_remakes"] >= 2, seed


def test_uneven_speeds_in_ticks():
    inst = generate_instance(10, 0.0, 4, 2)
    slow = DelayModel(4, DelaySpec(), 0, speed=[0.5, 1, 1, 1], integer=True)   # robot 0: 2 ticks per move
    lock = run_execution_episode(one_shot("expert"), inst, "lockstep", slow)
    tpg = run_execution_episode(one_shot("expert"), inst, "tpg",
                                DelayModel(4, DelaySpec(), 0, speed=[0.5, 1, 1, 1], integer=True))
    free = run_execution_episode(one_shot("expert"), inst, "lockstep")
    track = [p[0] for p in free["positions"]]
    slow_moves = sum(a != b for a, b in zip(track, track[1:]))
    assert slow_moves > 3
    assert lock["makespan"] == free["makespan"] + slow_moves      # each of robot 0's steps takes 2 ticks
    assert tpg["csr"] and tpg["executed_collisions"] == 0 and tpg["makespan"] < lock["makespan"]


def test_tpg_loses_less_than_lockstep_to_delays():
    """32 robots on random-32-32-10, p = 0.02 per robot per tick, holds of 2-10 ticks: the makespan's loss
    against no delays, lockstep against TPG (t_max is the instance's: a run past it counts as t_max)."""
    loss = {"lockstep": [], "tpg": []}
    for seed in range(2):
        inst = random_instance(random32(), 32, np.random.default_rng(seed))
        for execution in loss:
            free = run_execution_episode(one_shot("lacam"), inst, execution)["makespan"]
            delayed = run_execution_episode(one_shot("lacam"), inst, execution,
                                            make_delays(32, "0.02,2,10", seed))
            assert delayed["executed_collisions"] == 0
            loss[execution].append(delayed["makespan"] / free - 1)
    lock, tpg = np.mean(loss["lockstep"]), np.mean(loss["tpg"])
    assert tpg + 0.3 < lock, loss       # measured: lockstep +1.53 (into t_max), TPG +0.36


def test_tpg_lifelong_under_delays_never_collides():
    for planner in ("pibt", "lacam"):
        env = lifelong_env(16, 1)
        res = run_execution_lifelong(env, make_lifelong_planner(planner, seed=1), 80, "tpg",
                                     make_delays(16, "0.05,2,6", 1))
        assert res["executed_collisions"] == 0 and res["env_collisions"] == 0, res["collision_details"]
        assert res["steps"] == 80 and res["tasks_finished"] > 0 and res["holds"] > 0
        assert res["window_remakes"] > 0 and res["pin_remakes"] > 0, planner


def test_plan_window_hands_over_a_search_plan_and_rolls_out_a_policy():
    inst = generate_instance(10, 0.1, 8, 3)
    lacam = one_shot("lacam")
    lacam.reset(inst)
    window = plan_window(lacam, list(inst.starts), inst.goals, 0, 5, inst.grid)
    assert window == [list(p[:6]) for p in lacam.paths]
    pibt = one_shot("pibt")
    pibt.reset(inst)
    start = list(inst.starts)
    window = plan_window(pibt, start, inst.goals, 0, 6, inst.grid)
    assert start == list(inst.starts), "the caller's positions are not touched"
    again = one_shot("pibt")
    again.reset(inst)
    pos = list(inst.starts)
    for t in range(6):          # the same steps as the policy makes in the environment's rules
        pos = resolve_joint_action(inst.grid, pos, again.act(pos, t))[0]
        assert [p[t + 1] for p in window] == [tuple(c) for c in pos]
    with pytest.raises(ConfigError, match="window length"):
        plan_window(pibt, start, inst.goals, 0, 0, inst.grid)


def test_unknown_execution_is_refused():
    with pytest.raises(ConfigError, match="execution must be one of lockstep, tpg"):
        run_execution_episode(one_shot("pibt"), generate_instance(8, 0.0, 2, 0), "async")


def test_a_follower_moves_once_the_leader_has_left_its_cell():
    """Robot 1 follows robot 0 along a row for two moves. Lockstep: 2 move times. Released on leaving (5/6
    through a move, 6 sub-ticks a move): 1 starts each move 5 sub-ticks after 0, home at 17/6. Released on
    arrival (the first executor): 3."""
    inst = MAPFInstance(GridMap.from_rows(["....."]), ((1, 0), (0, 0)), ((3, 0), (2, 0)))
    assert run_execution_episode(one_shot("expert"), inst, "lockstep")["makespan"] == 2
    released = run_execution_episode(one_shot("expert"), inst, "tpg", tpg=TpgOptions())
    assert released["makespan"] == pytest.approx(17 / 6) and released["executed_collisions"] == 0
    assert released["soc"] == pytest.approx(2 + 17 / 6)
    assert released["makespan_env"] == 3     # the env sees 1 on its goal at its release point, in tick 3
    strict = run_execution_episode(one_shot("expert"), inst, "tpg", tpg=STRICT)
    assert strict["makespan"] == 3 and strict["executed_collisions"] == 0
    assert physical_release_share(0.6, 0.2) == pytest.approx(5 / 6) == TpgOptions().release_share
    with pytest.raises(ConfigError, match="release_share"):
        TpgOptions(release_share=0.0)
    with pytest.raises(ConfigError, match="substeps"):
        TpgOptions(substeps=0)


# Robot 0 steps up out of robot 1's row; robot 1 runs the row, through robot 0's start cell.
AROUND = MAPFInstance(GridMap.empty(7, 3), ((2, 1), (0, 1)), ((2, 2), (6, 1)))


@pytest.mark.parametrize("planner", ["expert", "pibt"])
def test_a_held_robot_is_pinned_and_the_robot_behind_it_goes_round(planner):
    """Robot 0 is held 30 move times at the start. Without pins robot 1 waits behind it; with them, once 0's
    move is 2 move times overdue, the window is re-made with 0 pinned on its cell and 1 goes round it."""
    def run(opts):
        delays = make_delays(2, "0", 0)
        delays.hold(0, 30)
        return run_execution_episode(one_shot(planner), AROUND, "tpg", delays, t_max=100, tpg=opts)

    def home(res):
        return next(t for t, joint in enumerate(res["positions"]) if tuple(joint[1]) == (6, 1))

    waited, pinned = run(TpgOptions(pin_after=0)), run(TpgOptions(pin_after=2.0))
    for res in (waited, pinned):
        assert res["executed_collisions"] == 0 and res["csr"], res["collision_details"]
    assert waited["pin_remakes"] == 0 and home(waited) > 30
    assert pinned["pin_remakes"] >= 1 and home(pinned) <= 14, home(pinned)
    assert all(tuple(joint[1]) != (2, 1) for joint in pinned["positions"][:30]), "1 kept off 0's cell"


# Robot 0 leads robot 1 down a corridor (y = 2) to its alcove (6, 3); the only way round it is the loop over the
# top row: 8 cells longer than the corridor.
LOOP = np.zeros((4, 11), bool)
LOOP[1, 1:10] = True
LOOP[3, :] = True
LOOP[3, 6] = False
CORRIDOR = MAPFInstance(GridMap(LOOP), ((3, 2), (2, 2)), ((6, 3), (10, 2)))


def test_a_judged_pin_waits_out_a_short_hold_and_goes_round_a_long_one():
    """Held 5 move times at the start, robot 0 is worth waiting for: the judged executor keeps the window
    (pins_kept) and robot 1 is home sooner than when the pin is always taken (round the loop). Held 30, the
    guessed hold grows until going round pays: robot 1 is pinned round it and home long before 0 is free."""
    def run(hold, judge):
        delays = make_delays(2, "0", 0)
        delays.hold(0, hold)
        res = run_execution_episode(one_shot("expert"), CORRIDOR, "tpg", delays, t_max=100,
                                    tpg=TpgOptions(judge_pins=judge))
        assert res["executed_collisions"] == 0 and res["csr"], res["collision_details"]
        return res, next(t for t, joint in enumerate(res["positions"]) if tuple(joint[1]) == (10, 2))

    (always, always_home), (judged, judged_home) = run(5, False), run(5, True)
    assert always["pin_remakes"] >= 1 and judged["pin_remakes"] == 0 and judged["pins_kept"] >= 1
    assert judged_home < always_home, (judged_home, always_home)
    long_hold, long_home = run(30, True)
    assert long_hold["pins_kept"] >= 1 and long_hold["pin_remakes"] >= 1 and long_home < 30, long_home
    # a window of rollouts is no whole plan: its pins are not judged
    delays = make_delays(2, "0", 0)
    delays.hold(0, 5)
    rolled = run_execution_episode(one_shot("pibt"), CORRIDOR, "tpg", delays, t_max=100, tpg=TpgOptions())
    assert rolled["pins_kept"] == 0 and rolled["pin_remakes"] >= 1 and rolled["executed_collisions"] == 0


def test_a_one_shot_search_hands_over_its_whole_plan_and_tpg_keeps_up_with_lockstep():
    # Windows of 16 steps re-searched from where the robots were committed went round in circles on the warehouse
    # at 128 robots: without any delay three robots were not home at t_max (740 ticks; lockstep: 219).
    inst = random_instance(read_map(MAPS_DIR / "warehouse-10-20-10-2-1.map"), 128, np.random.default_rng(0))
    lock = run_execution_episode(one_shot("lacam"), inst, "lockstep", make_delays(128, "0", 0), inst.horizon())
    tpg = run_execution_episode(one_shot("lacam"), inst, "tpg", make_delays(128, "0", 0), inst.horizon())
    assert lock["csr"] and tpg["csr"] and tpg["executed_collisions"] == 0
    assert tpg["makespan"] <= 1.1 * lock["makespan"], (tpg["makespan"], lock["makespan"])
    assert tpg["window_remakes"] <= 2     # the plan, then at most the end of the graph


@pytest.mark.parametrize("seed", [37, 38])
def test_a_robot_released_with_its_rotation_group_does_not_land_its_next_move_in_the_same_tick(seed):
    # 24 robots on an open 6 x 6 grid, holds of 1-4 ticks at 0.2: a rotation group waits for a held member while
    # the others' moves are done; released together, one of them started and released its next move within the
    # same tick, and the environment saw it jump two cells (MapError).
    inst = generate_instance(6, 0.0, 24, seed)
    res = run_execution_episode(one_shot("lacam"), inst, "tpg", make_delays(24, "0.2,1,4", seed), t_max=300)
    assert res["executed_collisions"] == 0, res["collision_details"]
    assert res["csr"]
