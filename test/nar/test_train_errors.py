"""Bad expert-data directories reach the user as one `error: ...` line naming the file (exit 2), never a
traceback; the errors are of the package's family (LlmNarError) and still ValueErrors for older callers."""

import json
import shutil
import subprocess
import sys

import pytest

from llm_nar_ros.core.errors import ConfigError, LlmNarError
from llm_nar_ros.nar.data import DataCell, NarDataError, generate, load_shards, read_manifest
from llm_nar_ros.nar.features import FeatureSpec

SPEC = FeatureSpec(fov=5, cost_to_go=True, comm_radius=3.0)


def llm_nar(*argv: str) -> subprocess.CompletedProcess:
    # The installed console script where scripts/env.sh put it on PATH, else the same entry point by module.
    exe = shutil.which("llm-nar")
    cmd = [exe] if exe else [sys.executable, "-m", "llm_nar_ros.cli"]
    return subprocess.run(cmd + list(argv), capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("nar-data")
    generate(root, [DataCell(5, 0.0, 2)], 2, SPEC, instances_per_shard=2, workers=1, progress=False)
    return root


def assert_user_error(proc: subprocess.CompletedProcess, *names: str) -> str:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert line.startswith("error: "), proc.stderr
    for name in names:
        assert name in line, line
    return line


def test_train_nar_on_bad_data_directories_prints_one_error_line(data_dir, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    out = str(tmp_path / "run")
    common = ("--epochs", "1", "--threads", "1", "--out", out)
    assert_user_error(llm_nar("train-nar", "--data", str(empty), *common), str(empty))
    # A second directory without data (the first one is fine).
    assert_user_error(llm_nar("train-nar", "--data", f"{data_dir},{empty}", *common), str(empty / "manifest.json"))


def test_train_on_cells_the_data_lacks_names_what_it_has(data_dir, tmp_path):
    from llm_nar_ros.nar.train import TrainOptions, train

    with pytest.raises(NarDataError, match="no shards of the cells 9x9-0pct-9a") as info:
        train(data_dir, tmp_path / "run", TrainOptions(epochs=1, threads=1), cells=["9x9-0pct-9a"], progress=False)
    assert str(data_dir) in str(info.value) and "5x5-0pct-2a" in str(info.value)   # what the directory holds


def test_gen_data_into_a_directory_of_another_feature_spec(data_dir):
    proc = llm_nar("gen-data", "--out", str(data_dir), "--instances", "1", "--cells", "8x8-0pct-4a", "--fov", "7",
                   "--workers", "1")
    assert_user_error(proc, str(data_dir), "another feature spec")


def test_damaged_manifests_and_shards_name_the_file(data_dir, tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "manifest.json").write_text("{")
    with pytest.raises(NarDataError, match="manifest.json: not an expert-data manifest"):
        read_manifest(bad)
    (bad / "manifest.json").write_text(json.dumps({"shards": []}))
    with pytest.raises(NarDataError, match="no field 'features'"):
        load_shards(bad)
    copy = tmp_path / "copy"
    shutil.copytree(data_dir, copy)
    shard = json.loads((copy / "manifest.json").read_text())["shards"][0]["file"]
    (copy / shard).write_bytes(b"not a zip file")
    with pytest.raises(NarDataError, match="unreadable shard") as info:
        load_shards(copy)
    assert str(copy / shard) in str(info.value)


def test_the_new_errors_are_of_the_family_and_still_value_errors():
    from llm_nar_ros.fusion.train import FusionTrainError
    from llm_nar_ros.nar.train import NarTrainError

    for cls in (NarDataError, NarTrainError, FusionTrainError):
        assert issubclass(cls, LlmNarError) and issubclass(cls, ValueError)


def test_bad_option_values_raise_config_errors():
    from llm_nar_ros.core.instance import parse_cell_name
    from llm_nar_ros.core.lacam import LaCAMOptions
    from llm_nar_ros.core.observation import field_of_view
    from llm_nar_ros.llm.theta import theta_width
    from llm_nar_ros.planners import make_planner

    for call in (lambda: parse_cell_name("8x9"), lambda: LaCAMOptions(time_limit_s=0),
                 lambda: field_of_view(None, [], [], fov=4), lambda: theta_width("rgb"),
                 lambda: make_planner("astar")):
        with pytest.raises(ConfigError):
            call()
