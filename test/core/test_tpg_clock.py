"""TpgClock (execution: tpg): a window executed as a temporal plan graph on simulated poses. Robots drive toward
their targets at a fixed speed; one is held by hand; the clock's payloads validate against the schemas."""

import math

import pytest

from llm_nar_ros.core.cbs import solve_cbs
from llm_nar_ros.core.fleet_config import FleetConfig
from llm_nar_ros.core.instance import MAPFInstance
from llm_nar_ros.core.messages import state_digest, validate
from llm_nar_ros.core.step_clock import DONE, MOVING
from llm_nar_ros.core.tpg_clock import TpgClock, check_window

DT = 0.05      # pose and tick period, s
SPEED = 1.0    # m/s: a 0.5 m cell in 0.5 s
RELEASE = 0.25 + 0.2   # a cell is free once its robot's centre is half a cell + footprint_m (0.2 m) from it


def config(robots, starts, goals, rows, t_max=0, mode="episode"):
    return FleetConfig.from_parameters({"map_rows": list(rows), "cell_size": 0.5, "map_origin": [0.0, 0.0],
                                        "robots": list(robots), "starts": [v for c in starts for v in c],
                                        "goals": [v for c in goals for v in c], "t_max": t_max, "mode": mode},
                                       "test")


class Fleet:
    """Poses driven toward each robot's target centre at SPEED (a held robot stands still), sampled every DT."""

    def __init__(self, clock: TpgClock):
        self.clock = clock
        grid = clock.config.grid
        self.xy = [list(grid.cell_centre(c)) for c in clock.config.starts]
        self.t = 0.0
        self.held: set[int] = set()
        self.states, self.events, self.progress = [], [], []
        self.min_gap = math.inf
        self.entered_while_held: list = []

    def run(self, seconds: float, answer=None) -> None:
        """Advance ``seconds``; ``answer(state)`` gives the window of every state published (None: none)."""
        grid = self.clock.config.grid
        end = self.t + seconds
        while self.t < end - 1e-9 and self.clock.phase != DONE:
            self.t = round(self.t + DT, 6)
            targets = self.clock.targets if self.clock.cells else [None] * len(self.xy)
            for i, target in enumerate(targets):
                if target is None or i in self.held:
                    continue
                tx, ty = grid.cell_centre(target)
                dx, dy = tx - self.xy[i][0], ty - self.xy[i][1]
                d = math.hypot(dx, dy)
                step = min(d, SPEED * DT)
                if d > 0:
                    self.xy[i][0] += dx / d * step
                    self.xy[i][1] += dy / d * step
            for i, (x, y) in enumerate(self.xy):
                self.clock.update_pose(i, x, y, self.t)
            for i in range(len(self.xy)):
                for j in range(i + 1, len(self.xy)):
                    self.min_gap = min(self.min_gap, math.dist(self.xy[i], self.xy[j]))
            states, events = self.clock.tick(self.t)
            for s in states:
                validate("state", s)
            for e in events:
                validate("events", e)
            self.states += states
            self.events += events
            for s in states:
                if answer is not None and not s["done"]:
                    paths = answer(s)
                    if paths is not None:
                        window = {"episode": s["episode"], "step": s["step"], "planner": "test",
                                  "paths": [[list(c) for c in p] for p in paths], "state": state_digest(s["positions"])}
                        validate("plan", window)
                        states, prog, ev, why = self.clock.on_window(window, self.t)
                        assert why is None, why
                        self.events += ev
                        self.progress += prog
            p = self.clock.take_progress(self.t)
            if p is not None:
                validate("progress", p)
                self.progress.append(p)
                for i in self.held:
                    held_cell = grid.cell_at(tuple(self.xy[i]))
                    self.entered_while_held += [j for j, t in enumerate(p["targets"]) if t == list(held_cell)]


def cbs_answer(clock):
    def answer(state):
        inst = MAPFInstance(clock.config.grid, tuple(map(tuple, state["positions"])),
                            tuple(map(tuple, state["goals"])))
        res = solve_cbs(inst, time_limit_s=5.0)
        assert res.solved
        return [p[: clock.window + 1] for p in res.paths]
    return answer


ROOM = (".....", ".....", ".....", ".....")


def test_a_room_finishes_and_nobody_waits_for_a_held_robot_it_does_not_need():
    robots = ["limo1", "limo2", "limo3", "limo4"]
    starts, goals = [(0, 0), (4, 0), (0, 3), (4, 3)], [(4, 1), (0, 1), (4, 2), (0, 2)]
    clock = TpgClock(config(robots, starts, goals, ROOM, t_max=40), "ep-t", step_timeout_s=30.0)
    fleet = Fleet(clock)
    fleet.run(0.5, cbs_answer(clock))
    assert fleet.states and fleet.states[0]["execution"] == "tpg" and fleet.states[0]["window"] == 16
    assert clock.phase == MOVING
    # limo3 held from the start for 6 s: the others keep moving (their progress grows) and none enters its cell.
    fleet.held.add(2)
    moves_before = clock.moves
    fleet.run(6.0, cbs_answer(clock))
    assert clock.moves >= moves_before + 6          # the three others went on
    assert clock.cells[2] == starts[2] or clock.targets[2] is not None
    assert not fleet.entered_while_held
    fleet.held.clear()
    fleet.run(60.0, cbs_answer(clock))
    assert clock.phase == DONE and clock.reason == "all_at_goal", fleet.events[-3:]
    m = clock.metrics()
    assert m["ok"] and m["executed_collisions"] == 0 and m["csr"] is True
    assert m["execution"] == "tpg" and m["moves"] >= 4 * 4 and m["windows"] >= 1
    assert m["makespan_s"] > 6.0 and m["soc_s"] >= m["makespan_s"]
    assert fleet.min_gap >= RELEASE - 1e-6   # never closer than the release distance


def test_a_follower_enters_a_cell_only_once_its_robot_has_reached_the_next():
    # A corridor: limo2 follows limo1 one cell behind. limo2's move into limo1's cell starts only once limo1 has
    # settled on its next cell, and limo1 held there holds limo2 (and nobody else).
    robots = ["limo1", "limo2"]
    clock = TpgClock(config(robots, [(1, 0), (0, 0)], [(4, 0), (3, 0)], (".....",), t_max=30), "ep-f",
                     step_timeout_s=30.0)
    fleet = Fleet(clock)

    def answer(state):   # straight along the corridor: limo2 one cell behind limo1 (following: legal)
        cells, goals = [tuple(c) for c in state["positions"]], [(4, 0), (3, 0)]
        return [[(x, 0) for x in range(c[0], g[0] + 1)] for c, g in zip(cells, goals)]

    fleet.run(0.4, answer)
    assert clock.targets[0] == (2, 0) and clock.targets[1] is None   # limo2 waits for limo1
    assert fleet.progress[-1]["waiting_for"] == [[], ["limo1"]]
    fleet.held.add(0)             # limo1 held on its way: limo2 still waits
    fleet.run(2.0, answer)
    assert clock.targets[1] is None and clock.cells[1] == (0, 0)
    fleet.held.clear()
    # limo2 may drive into (1, 0) once limo1's body has left it: before limo1 has settled on (2, 0).
    while clock.targets[1] is None:
        fleet.run(DT, answer)
    assert clock.targets[0] == (2, 0) and clock.cells[0] == (1, 0)           # limo1 not arrived yet
    assert math.dist(fleet.xy[0], (0.75, 0.25)) >= RELEASE - 1e-9          # but out of (1, 0)
    fleet.run(30.0, answer)
    assert clock.reason == "all_at_goal" and fleet.min_gap >= RELEASE - 1e-6
    assert clock.metrics()["tpg_waits"] >= 1


def test_with_no_footprint_a_cell_is_free_once_its_robot_centre_has_left_it():
    robots = ["limo1", "limo2"]
    clock = TpgClock(config(robots, [(1, 0), (0, 0)], [(4, 0), (3, 0)], (".....",), t_max=30), "ep-z",
                     step_timeout_s=30.0, footprint_m=0.0)
    fleet = Fleet(clock)

    def answer(state):
        cells, goals = [tuple(c) for c in state["positions"]], [(4, 0), (3, 0)]
        return [[(x, 0) for x in range(c[0], g[0] + 1)] for c, g in zip(cells, goals)]

    fleet.run(DT, answer)
    while clock.targets[1] is None:
        fleet.run(DT, answer)
    gone = math.dist(fleet.xy[0], (0.75, 0.25))           # limo1 from the centre of (1, 0)
    assert 0.25 - 1e-9 <= gone < RELEASE                  # out of the cell, its body not yet
    fleet.run(30.0, answer)
    assert clock.reason == "all_at_goal" and fleet.min_gap >= 0.25 - 1e-6


@pytest.mark.parametrize("late_s", [0.0, 1.0])
def test_overhead_per_move_counts_the_wait_for_a_window_not_the_wait_for_another_robot(late_s):
    # The corridor again, windows of 2 plan steps answered `late_s` after their state: every window costs each
    # robot with somewhere to go that wait before its next move; limo2 waiting for limo1's cell costs nothing.
    robots = ["limo1", "limo2"]
    clock = TpgClock(config(robots, [(1, 0), (0, 0)], [(4, 0), (3, 0)], (".....",), t_max=30), "ep-o",
                     step_timeout_s=30.0, window=2, remake_share=1.0)
    fleet = Fleet(clock)
    pending: list = []

    def straight(state):
        cells, goals = [tuple(c) for c in state["positions"]], [(4, 0), (3, 0)]
        return [[(x, 0) for x in range(c[0], g[0] + 1)][: clock.window + 1] for c, g in zip(cells, goals)]

    while clock.phase != DONE and fleet.t < 40.0:
        fleet.run(DT, lambda s: pending.append((fleet.t + late_s, s)) if late_s else straight(s))
        for due, s in [p for p in pending if p[0] <= fleet.t + 1e-9]:
            pending.remove((due, s))
            window = {"episode": s["episode"], "step": s["step"], "planner": "test",
                      "state": state_digest(s["positions"]), "paths": [[list(c) for c in p] for p in straight(s)]}
            fleet.events += clock.on_window(window, fleet.t)[2]
    m = clock.metrics()
    assert m["reason"] == "all_at_goal"
    idle = m["idle_per_move_s"]
    assert idle["samples"] == m["moves"] == 6 and m["windows"] >= 2
    if late_s:
        # Each window after the first stalls every robot with somewhere to go for 1 s (within a tick).
        assert idle["p95"] == pytest.approx(late_s, abs=2 * DT) and idle["mean"] >= late_s / 3
    else:
        assert idle["p95"] <= 2 * DT    # answered at once: at most a tick or two per move


def test_a_window_that_cannot_run_is_dropped_naming_why_and_the_next_is_asked_for():
    robots = ["limo1", "limo2"]
    clock = TpgClock(config(robots, [(0, 0), (2, 0)], [(2, 0), (0, 0)], ("...", "..."), t_max=20), "ep-w")
    fleet = Fleet(clock)
    fleet.run(0.5)
    assert clock.step == 0 and clock.requested

    def offer(paths, **extra):
        step = clock.step
        w = {"episode": "ep-w", "step": step, "planner": "t", "paths": [[list(c) for c in p] for p in paths], **extra}
        states, _, _, why = clock.on_window(w, fleet.t)
        if why and why.startswith(f"window of step {step}: "):
            # refused: the next request (state step + 1) goes out at once, from the same cells
            assert [s["step"] for s in states] == [step + 1] and states[0]["positions"] == [[0, 0], [2, 0]], states
        return why

    assert "starts on" in offer([[(1, 0)], [(2, 0)]])
    assert "more than one cell" in offer([[(0, 0), (2, 0)], [(2, 0)]])
    assert "both on" in offer([[(0, 0), (1, 0)], [(2, 0), (1, 0)]])
    assert "other cells" in offer([[(0, 0)], [(2, 0)]], state="0123456789ab")
    assert "expected episode" in clock.on_window({"episode": "x", "step": 0, "planner": "t", "paths": []}, 1.0)[3]
    assert clock.metrics()["windows_refused"] == 3
    assert offer([[(0, 0), (0, 1), (1, 1), (2, 1), (2, 0)], [(2, 0), (1, 0), (0, 0)]]) is None
    assert "already has its window" in offer([[(0, 0)], [(2, 0)]])


def test_a_window_with_a_rotation_is_refused():
    from llm_nar_ros.core.tpg_clock import rotation_in

    square = [[(0, 0), (1, 0)], [(1, 0), (1, 1)], [(1, 1), (0, 1)], [(0, 1), (0, 0)]]
    assert "move round a cycle" in rotation_in(square)
    assert rotation_in([[(0, 0), (1, 0), (2, 0)], [(1, 0), (2, 0), (3, 0)]]) == ""   # following is no cycle


def test_check_window_finds_swaps_and_followers_are_fine():
    from llm_nar_ros.core.grid import GridMap

    grid = GridMap.from_ascii("....\n")
    assert "swap" in check_window(grid, [(0, 0), (1, 0)], [[(0, 0), (1, 0)], [(1, 0), (0, 0)]])
    assert check_window(grid, [(0, 0), (1, 0)], [[(0, 0), (1, 0), (2, 0)], [(1, 0), (2, 0), (3, 0)]]) == ""


def test_a_move_under_way_at_a_new_window_keeps_its_cell_until_it_arrives():
    # limo1 is on its way (0,0)->(1,0), held there, when limo2's arrival asks for the next window; in that window
    # limo2 goes into (0,0): it may only once limo1 has arrived on (1,0).
    robots = ["limo1", "limo2"]
    clock = TpgClock(config(robots, [(0, 0), (1, 1)], [(2, 0), (0, 0)], ("...", "..."), t_max=30), "ep-m",
                     step_timeout_s=30.0, remake_share=0.01)
    fleet = Fleet(clock)
    windows = []

    def answer(state):
        cells = [tuple(c) for c in state["positions"]]
        windows.append(cells)
        if len(windows) == 1:
            return [[(0, 0), (1, 0), (2, 0)], [(1, 1), (0, 1)]]
        return [[cells[0]] + ([(2, 0)] if cells[0] == (1, 0) else []),
                [cells[1]] + ([(0, 0)] if cells[1] == (0, 1) else [])]

    fleet.run(0.45, answer)
    assert clock.targets[0] == (1, 0)
    fleet.run(0.2, answer)
    fleet.held.add(0)                 # limo1 held a little way into its move
    fleet.run(2.0, answer)
    assert windows[1] == [(1, 0), (0, 1)]     # the second window starts where limo1 is committed to be
    assert clock.targets[1] is None and clock.cells[1] == (0, 1)   # limo2 waits for limo1 to arrive
    assert fleet.progress[-1]["waiting_for"][1] == ["limo1"]
    fleet.held.clear()
    fleet.run(20.0, answer)
    assert clock.reason == "all_at_goal" and clock.metrics()["executed_collisions"] == 0
    assert fleet.min_gap >= RELEASE - 1e-6


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_rooms_with_random_holds_finish_without_a_contact(seed):
    import numpy as np

    from llm_nar_ros.core.grid import GridMap
    from llm_nar_ros.core.instance import random_instance

    rows = ("......", "..@...", "......", "...@..", "......")
    grid = GridMap.from_ascii("\n".join(rows) + "\n")
    rng = np.random.default_rng(seed)
    inst = random_instance(grid, 6, rng)
    robots = [f"r{i}" for i in range(6)]
    clock = TpgClock(config(robots, inst.starts, inst.goals, rows, t_max=60), f"ep-{seed}", step_timeout_s=60.0,
                     window=6)
    fleet = Fleet(clock)
    answer = cbs_answer(clock)
    while clock.phase != DONE and fleet.t < 200:
        fleet.held = {int(i) for i in np.flatnonzero(rng.random(6) < 0.3)}
        fleet.run(1.0, answer)
    assert clock.reason == "all_at_goal", (clock.reason, fleet.events[-3:])
    assert clock.metrics()["executed_collisions"] == 0 and fleet.min_gap >= RELEASE - 1e-6


def test_lifelong_new_goals_and_a_robot_taken_out_ask_for_the_next_window():
    robots = ["limo1", "limo2"]
    clock = TpgClock(config(robots, [(0, 0), (4, 0)], [(0, 0), (4, 0)], ROOM, mode="lifelong"), "ep-l",
                     lifelong=True, step_timeout_s=30.0)
    fleet = Fleet(clock)
    reasons = []

    def answer(state):   # straight along row y then x: a tiny planner of its own
        reasons.append(next(e["detail"] for e in reversed(fleet.events) if e["event"] == "step")
                       if state["step"] else "state 0")
        paths = []
        for i, (c, g) in enumerate(zip(state["positions"], state["goals"])):
            if state["tasks"][i] is None or state["robots"][i] in state["offline"]:
                paths.append([tuple(c)])
                continue
            x, y = c
            path = [(x, y)]
            while (x, y) != tuple(g):
                x += (g[0] > x) - (g[0] < x) if x != g[0] else 0
                y += (g[1] > y) - (g[1] < y) if x == g[0] else 0
                path.append((x, y))
            paths.append(path)
        return paths

    fleet.run(1.0, answer)
    assert len(reasons) == 1     # idle robots, nothing to do: no new window is asked for
    clock.set_goals([(0, 3), (4, 3)], ["t1", "t2"])
    fleet.run(0.2, answer)
    assert "new goals" in reasons[-1]
    assert fleet.states[-1]["tasks"] == ["t1", "t2"] and fleet.states[-1]["execution"] == "tpg"
    fleet.run(6.0, answer)
    assert clock.cells == [(0, 3), (4, 3)]
    clock.command(1, "offline", fleet.t)
    clock.set_goals([(0, 0), (4, 0)], ["t3", "t4"])
    fleet.run(0.2, answer)
    fleet.run(6.0, answer)
    assert clock.cells[0] == (0, 0) and clock.cells[1] == (4, 3)     # limo2 out: it stays
    assert fleet.states[-1]["offline"] == ["limo2"]
    assert all(s["execution"] == "tpg" for s in fleet.states)
    assert clock.metrics()["executed_collisions"] == 0


def test_a_robot_held_on_its_way_is_pinned_and_the_robot_behind_it_goes_round():
    from llm_nar_ros.core.cbs import CBSOptions
    from llm_nar_ros.planners.expert import ExpertPlanner
    from llm_nar_ros.planners.window import plan_around, plan_window

    # limo2 follows limo1 along the middle row; limo1 is held on its first move for 30 s.
    robots = ["limo1", "limo2"]
    cfg = config(robots, [(1, 1), (0, 1)], [(4, 1), (3, 1)], ROOM, t_max=40)
    clock = TpgClock(cfg, "ep-p", step_timeout_s=60.0, pin_after_s=2.0)
    planner = ExpertPlanner(CBSOptions(time_limit_s=5.0))
    planner.reset(cfg.instance)
    fleet = Fleet(clock)
    pinned_states = []

    def answer(state):
        cells = [tuple(c) for c in state["positions"]]
        if state.get("pinned"):
            pinned_states.append(state)
            pins = {robots.index(p["robot"]): [tuple(c) for c in p["cells"]] for p in state["pinned"]}
            return plan_around(planner, cells, [tuple(g) for g in state["goals"]], state["step"], 16, cfg.grid, pins)
        return plan_window(planner, cells, None, state["step"], 16, cfg.grid)

    fleet.run(0.35, answer)
    assert clock.targets[0] == (2, 1)
    fleet.held.add(0)
    fleet.run(12.0, answer)
    assert pinned_states and pinned_states[0]["pinned"] == [{"robot": "limo1", "cells": [[1, 1], [2, 1]]}]
    assert clock.cells[1] == (3, 1) and clock.targets[1] is None        # limo2 went round and is home
    assert clock.metrics()["pins"] == 1
    fleet.held.clear()
    fleet.run(30.0, answer)
    assert clock.reason == "all_at_goal" and clock.metrics()["executed_collisions"] == 0
    assert fleet.min_gap >= RELEASE - 1e-6


@pytest.mark.parametrize("seed", [0, 1])
def test_a_crowded_room_with_holds_pins_and_pibt_windows_keeps_every_robot_on_its_cells(seed):
    """24 robots on an 8x8 room, a sixth of them held at any time, PIBT windows shielded as the planner nodes
    shield them (no rotation), pins on: every robot is always on the cell it is committed to or the one it is
    driving to, no two robots ever closer than the release distance, no window refused."""
    import numpy as np

    from llm_nar_ros.core.grid import GridMap
    from llm_nar_ros.core.instance import random_instance
    from llm_nar_ros.core.offline import shield_window
    from llm_nar_ros.planners.pibt import PibtPlanner
    from llm_nar_ros.planners.window import plan_around, plan_window

    rows = ("........", "..@..@..", "........", ".@....@.", "........", "..@..@..", "........", "........")
    grid = GridMap.from_ascii("\n".join(rows) + "\n")
    rng = np.random.default_rng(seed)
    inst = random_instance(grid, 24, rng)
    robots = [f"r{i}" for i in range(24)]
    cfg = config(robots, inst.starts, inst.goals, rows, t_max=80)
    clock = TpgClock(cfg, f"ep-c{seed}", step_timeout_s=1e6, window=6, pin_after_s=1.0)
    planner = PibtPlanner(seed=seed)
    planner.reset(cfg.instance)
    fleet = Fleet(clock)

    def answer(state):
        cells = [tuple(c) for c in state["positions"]]
        paths = None
        if state.get("pinned"):
            pins = {robots.index(p["robot"]): [tuple(c) for c in p["cells"]] for p in state["pinned"]}
            paths = plan_around(planner, cells, [tuple(g) for g in state["goals"]], state["step"], 6, grid, pins)
        if paths is None:
            paths = plan_window(planner, cells, None, state["step"], 6, grid)
        return shield_window(grid, paths, set(), set(), no_rotations=True)

    while clock.phase != DONE and fleet.t < 60.0:
        fleet.held = {int(i) for i in np.flatnonzero(rng.random(24) < 0.15)}
        fleet.run(0.5, answer)
        for i in range(24):
            here = cfg.grid.cell_at(tuple(fleet.xy[i]))
            assert here in {tuple(clock.cells[i]), clock.targets[i]}, (fleet.t, i, here, clock.cells[i],
                                                                     clock.targets[i])
    m = clock.metrics()
    assert m["executed_collisions"] == 0 and m["windows_refused"] == 0 and m["pins"] >= 1 and m["moves"] >= 50
    assert fleet.min_gap >= RELEASE - 1e-6


def test_a_restarted_clock_goes_on_from_its_journal_and_asks_for_a_window():
    robots = ["limo1", "limo2"]
    cfg = config(robots, [(0, 0), (0, 1)], [(4, 0), (4, 1)], (".....", "....."), t_max=40)

    def answer(state):   # each robot straight along its own row
        return [[(x, c[1]) for x in range(c[0], 5)] for c in state["positions"]]

    clock = TpgClock(cfg, "ep-r", step_timeout_s=30.0)
    fleet = Fleet(clock)
    fleet.run(1.5, answer)
    snap = clock.snapshot()
    assert snap["tpg"]["cells"] == [list(c) for c in clock.cells] and snap["tpg"]["moves"] == clock.moves > 0
    again = TpgClock(cfg, "ep-r", step_timeout_s=30.0)
    again.restore(snap, fleet.t)
    assert again.cells == [tuple(c) for c in clock.cells] and again.targets == [None, None] and again.tpg is None
    fleet.clock = again
    fleet.run(30.0, answer)
    assert again.reason == "all_at_goal" and again.metrics()["executed_collisions"] == 0
    assert again.metrics()["moves"] == 8 and again.windows >= 2   # the moves before the restart count too
    assert fleet.min_gap >= RELEASE - 1e-6
