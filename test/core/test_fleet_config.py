"""Per-map params: the shared fleet block is validated with errors that name the parameter and file."""

import pytest

from llm_nar_ros.core.errors import ConfigError
from llm_nar_ros.core.fleet_config import FleetConfig
from llm_nar_ros.core.params_file import read_params
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
GOOD = {"map_rows": [".....", "..@..", "....."], "cell_size": 0.5, "map_origin": [1.0, 2.0],
        "robots": ["limo1", "limo2"], "starts": [0, 0, 4, 2], "goals": [4, 0, 0, 2], "t_max": 0}


def test_good_block():
    cfg = FleetConfig.from_parameters(GOOD, "f.yaml")
    assert cfg.grid.blocked[1, 2] and cfg.starts == ((0, 0), (4, 2)) and cfg.t_max == 15
    assert cfg.grid.cell_centre((0, 0)) == (1.25, 2.25)
    assert cfg.pose_topics == "per_robot"                       # an older file without the key
    assert FleetConfig.from_parameters({**GOOD, "pose_topics": "fleet"}).pose_topics == "fleet"
    assert cfg.execution == "lockstep"                          # an older file without the key: the paper's
    assert FleetConfig.from_parameters({**GOOD, "execution": "tpg"}).execution == "tpg"


@pytest.mark.parametrize("name,value,text", [
    ("cell_size", -1.0, "cell_size"), ("map_rows", [".x."], "map_rows"), ("robots", ["a", "a"], "robots"),
    ("starts", [0, 0, 4], "starts"), ("goals", [0, 0, 2, 1], "starts or goals"), ("t_max", -3, "t_max"),
    ("map_origin", [0.0], "map_origin"), ("robots", ["bad name", "b"], "robots"),
    ("pose_topics", "per-robot", "pose_topics"), ("execution", "async", "execution"), ("execution", "", "execution"),
])
def test_bad_values_name_the_parameter_and_file(name, value, text):
    with pytest.raises(ConfigError, match=rf"f\.yaml: parameter '{text}'"):
        FleetConfig.from_parameters({**GOOD, name: value}, "f.yaml")


def test_missing_parameter():
    values = dict(GOOD)
    del values["goals"]
    with pytest.raises(ConfigError, match="parameter 'goals': is missing"):
        FleetConfig.from_parameters(values, "f.yaml")


def test_every_shipped_params_file_is_valid_and_solvable():
    from llm_nar_ros.core.cbs import solve_cbs

    files = sorted((ROOT / "params").glob("*.yaml"))
    assert len(files) == 7
    names = {f.stem for f in files}
    assert "room-5x4_agents-4" in names
    for f in files:
        doc, cfg = read_params(f)
        assert len(cfg.robots) == int(f.stem.split("_agents-")[1])
        # Node sections that apply in any namespace (a plain 'mocap:' does not apply to /fleetA/mocap).
        assert set(doc) >= {"/**"} | {f"/**/{n}" for n in ("kinematic_sim", "mocap", "grid_state", "dispatcher",
                                                            "expert")}
        assert not [k for k in doc if not k.startswith("/**")]
        assert solve_cbs(cfg.instance).solved
