"""MAPFInstance validation (every error names the agent) and the paper's seeded instance generator."""

import re

import numpy as np
import pytest

from llm_nar_ros.core.errors import MapError
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.instance import (PAPER_AGENTS, PAPER_MAPS, MAPFInstance, generate_instance,
                                       random_grid, random_instance)


def ring() -> GridMap:
    """3 x 3 with the centre (1, 1) blocked."""
    return GridMap.from_rows(["...", ".@.", "..."], name="ring")


def split() -> GridMap:
    """5 x 3 cut in two by a wall at x = 2."""
    return GridMap.from_rows(["..@..", "..@..", "..@.."], name="split")


def raises(match: str):
    return pytest.raises(MapError, match=re.escape(match))


# -- validation -------------------------------------------------------------------------------------------
def test_valid_instance_normalises_cells():
    inst = MAPFInstance(ring(), [[0, 0], (np.int64(2), np.int32(2))], [(2, 0), [0, 2]])
    assert inst.starts == ((0, 0), (2, 2)) and inst.goals == ((2, 0), (0, 2))
    assert all(type(v) is int for c in inst.starts + inst.goals for v in c)
    assert inst.num_agents == 2


def test_start_on_obstacle():
    with raises("ring: agent 1: start (1, 1) is on an obstacle"):
        MAPFInstance(ring(), ((0, 0), (1, 1)), ((2, 2), (0, 2)))


def test_goal_on_obstacle():
    with raises("agent 0: goal (1, 1) is on an obstacle"):
        MAPFInstance(ring(), ((0, 0),), ((1, 1),))


def test_goal_outside_map():
    with raises("ring: agent 1: goal (3, 0) is outside the 3x3 map"):
        MAPFInstance(ring(), ((0, 0), (2, 2)), ((2, 0), (3, 0)))
    with raises("agent 0: start (0, -1) is outside the 3x3 map"):
        MAPFInstance(ring(), ((0, -1),), ((2, 0),))


def test_duplicate_starts():
    with raises("ring: agents 0 and 2 share the start (0, 0)"):
        MAPFInstance(ring(), ((0, 0), (2, 2), (0, 0)), ((2, 0), (0, 2), (1, 2)))


def test_duplicate_goals():
    with raises("ring: agents 1 and 2 share the goal (0, 2)"):
        MAPFInstance(ring(), ((0, 0), (2, 2), (1, 0)), ((2, 0), (0, 2), (0, 2)))


def test_goal_unreachable_across_components():
    with raises("split: agent 1: goal (4, 0) is unreachable from start (1, 1)"):
        MAPFInstance(split(), ((0, 0), (1, 1)), ((1, 0), (4, 0)))
    # Same component on the far side is fine.
    MAPFInstance(split(), ((0, 0), (3, 1)), ((1, 0), (4, 0)))


def test_more_agents_than_free_cells():
    g = GridMap.from_rows([".@", "@."])
    with raises("3 agents but only 2 free cells"):
        MAPFInstance(g, ((0, 0), (1, 1), (0, 0)), ((0, 0), (1, 1), (0, 0)))


def test_mismatched_starts_and_goals():
    with raises("ring: 2 starts but 1 goals"):
        MAPFInstance(ring(), ((0, 0), (2, 2)), ((2, 0),))
    with raises("ring: no agents"):
        MAPFInstance(ring(), (), ())


def test_source_names_the_instance_in_errors():
    with raises("foo.scen: agent 0: start (1, 1) is on an obstacle"):
        MAPFInstance(ring(), ((1, 1),), ((0, 0),), source="foo.scen")


def test_t_max_is_three_times_the_longer_side():
    assert MAPFInstance(ring(), ((0, 0),), ((2, 2),)).t_max == 9
    assert MAPFInstance(split(), ((0, 0),), ((1, 2),)).t_max == 15


# -- generation -------------------------------------------------------------------------------------------
def same(a: MAPFInstance, b: MAPFInstance) -> bool:
    return (np.array_equal(a.grid.blocked, b.grid.blocked) and a.starts == b.starts and a.goals == b.goals)


def test_paper_settings_constants():
    assert PAPER_MAPS == ((8, 0.0), (20, 0.0), (28, 0.0), (8, 0.1), (16, 0.1), (20, 0.1))
    assert PAPER_AGENTS == (2, 4, 8, 10, 16)


def test_generate_instance_deterministic():
    a, b = generate_instance(20, 0.1, 8, 7), generate_instance(20, 0.1, 8, 7)
    assert same(a, b)
    assert a.grid.name == a.source == "random-20-20-10-seed7"
    c = generate_instance(20, 0.1, 8, 8)
    assert not np.array_equal(a.grid.blocked, c.grid.blocked)
    assert a.starts != c.starts


# Hand computed: round(ratio * side^2) and 3 * side.
EXPECTED_OBSTACLES = {(8, 0.0): 0, (20, 0.0): 0, (28, 0.0): 0, (8, 0.1): 6, (16, 0.1): 26, (20, 0.1): 40}
EXPECTED_T_MAX = {8: 24, 16: 48, 20: 60, 28: 84}


@pytest.mark.parametrize("side,ratio", PAPER_MAPS)
@pytest.mark.parametrize("agents", PAPER_AGENTS)
def test_generate_instance_paper_settings(side, ratio, agents):
    for seed in range(3):
        inst = generate_instance(side, ratio, agents, seed)
        g = inst.grid
        assert (g.width, g.height) == (side, side)
        assert int(g.blocked.sum()) == EXPECTED_OBSTACLES[(side, ratio)]
        assert inst.t_max == EXPECTED_T_MAX[side]
        assert inst.num_agents == agents and len(inst.goals) == agents
        assert len(set(inst.starts)) == agents and len(set(inst.goals)) == agents
        assert all(g.is_free(c) for c in inst.starts + inst.goals)
        labels = g.components()
        assert len({int(labels[y, x]) for x, y in inst.starts + inst.goals}) == 1
        assert same(inst, generate_instance(side, ratio, agents, seed))
        assert not same(inst, generate_instance(side, ratio, agents, seed + 100))
        assert g.name == f"random-{side}-{side}-{int(round(ratio * 100))}-seed{seed}"


def test_random_grid_obstacle_count_and_errors():
    rng = np.random.default_rng(0)
    assert int(random_grid(5, 0.3, rng).blocked.sum()) == 8    # round(7.5) = 8 (banker's rounding)
    assert int(random_grid(5, 0.25, rng).blocked.sum()) == 6   # round(6.25)
    assert int(random_grid(3, 0.0, rng).blocked.sum()) == 0
    with pytest.raises(MapError, match="side must be >= 1"):
        random_grid(0, 0.1, rng)
    with pytest.raises(MapError, match=re.escape("obstacle ratio must be in [0, 1)")):
        random_grid(4, 1.0, rng)
    with pytest.raises(MapError, match=re.escape("obstacle ratio must be in [0, 1)")):
        random_grid(4, -0.1, rng)


def test_random_instance_uses_the_largest_component():
    g = GridMap.from_rows(["..@...", "..@...", "..@..."], name="two")  # 6 cells left, 9 right
    for seed in range(20):
        inst = random_instance(g, 3, np.random.default_rng(seed))
        assert all(x >= 3 for x, _ in inst.starts + inst.goals)
    with pytest.raises(MapError, match="10 agents but the largest connected component has 9 free cells"):
        random_instance(g, 10, np.random.default_rng(0))
    with pytest.raises(MapError, match="no free cell"):
        random_instance(GridMap.from_rows(["@@"]), 1, np.random.default_rng(0))


def test_scenario_instance_errors_name_the_file_line_and_agent(tmp_path):
    from llm_nar_ros.core.instance import load_instance

    (tmp_path / "x.map").write_text("type octile\nheight 3\nwidth 3\nmap\n...\n...\n...\n")
    (tmp_path / "x.scen").write_text("version 1\n0\tx.map\t3\t3\t0\t0\t1\t1\t2\n"
                                     "0\tx.map\t3\t3\t2\t2\t1\t1\t2\n")
    with pytest.raises(MapError, match=r"x\.scen: agents 0 and 1 share the goal \(1, 1\) \(line 3\)") as info:
        load_instance(tmp_path / "x.map", tmp_path / "x.scen")
    assert info.value.agent == 1


def test_cell_names_round_trip_and_bad_names_are_refused():
    from llm_nar_ros.core.instance import PAPER_AGENTS, PAPER_MAPS, cell_name, parse_cell_name

    for side, ratio in PAPER_MAPS:
        for n in PAPER_AGENTS:
            assert parse_cell_name(cell_name(side, ratio, n)) == (side, ratio, n)
    assert cell_name(20, 0.1, 10) == "20x20-10pct-10a"
    for bad in ("8x16-0pct-2a", "8x8-0-2a", "8x8-0pct-2", "random-32-32-10-64a"):
        with pytest.raises(ValueError, match="not a cell name"):
            parse_cell_name(bad)
