"""bench/lacam3.py: LaCAM3's result file read back into our cells (its y counts rows from the top, ours to the
north), each path trimmed after its last arrival, and the plan replayed by check_plan."""

import sys
from pathlib import Path

from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.instance import MAPFInstance
from llm_nar_ros.core.plan import check_plan

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))

import lacam3  # noqa: E402  (bench/lacam3.py)

# Two robots on a 3x2 map: robot 0 from the top-left to the top-right, robot 1 waits below, then moves right.
RESULT = """agents=2
solved=1
soc=4
makespan=2
comp_time=12
comp_time_initial_solution=3
starts=(0,0),(0,1),
goals=(2,0),(1,1),
solution=
0:(0,0),(0,1),
1:(1,0),(0,1),
2:(2,0),(1,1),
"""


def test_a_result_file_becomes_our_cells_trimmed_and_valid():
    info, configs = lacam3._parse_result(RESULT)
    assert info["soc"] == "4" and info["comp_time_initial_solution"] == "3" and len(configs) == 3
    grid = GridMap.from_rows(["...", "..."])
    top = grid.height - 1                     # LaCAM3's row 0 is our y = 1
    inst = MAPFInstance(grid, ((0, top), (0, top - 1)), ((2, top), (1, top - 1)))
    paths = lacam3._paths(inst, configs)
    assert paths == [[(0, 1), (1, 1), (2, 1)], [(0, 0), (0, 0), (1, 0)]]
    assert not check_plan(inst, paths) and sum(len(p) - 1 for p in paths) == int(info["soc"])


def test_a_step_out_of_order_is_refused():
    import pytest

    with pytest.raises(ValueError, match="out of order"):
        lacam3._parse_result(RESULT.replace("2:(2,0)", "3:(2,0)"))
