"""Checkpoints: strict round trip, clear errors for another configuration or a corrupt file."""

import pytest
import torch

from llm_nar_ros.nar.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from llm_nar_ros.nar.features import FeatureSpec
from llm_nar_ros.nar.model import GnnNar, NarConfig


def test_round_trip_is_exact(tmp_path):
    torch.manual_seed(0)
    cfg = NarConfig(features=FeatureSpec(fov=7, cost_to_go=False), feature_dim=32, hops=3)
    model = GnnNar(cfg)
    path = save_checkpoint(tmp_path / "m.pt", model, {"note": "x"})
    back, meta = load_checkpoint(path, expect=cfg)
    assert back.cfg == cfg and meta == {"note": "x"}
    for (k, a), (k2, b) in zip(model.state_dict().items(), back.state_dict().items()):
        assert k == k2 and torch.equal(a, b)


def test_other_configuration_names_the_fields(tmp_path):
    path = save_checkpoint(tmp_path / "m.pt", GnnNar(NarConfig(feature_dim=32)))
    with pytest.raises(CheckpointError, match=r"feature_dim: checkpoint 32, expected 128"):
        load_checkpoint(path, expect=NarConfig())
    with pytest.raises(CheckpointError, match=r"features.cost_to_go"):
        load_checkpoint(path, expect=NarConfig(feature_dim=32, features=FeatureSpec(cost_to_go=False)))


def test_weights_that_do_not_fit_the_config(tmp_path):
    model = GnnNar(NarConfig(feature_dim=32))
    blob = {"format": "llm_nar_ros.gnn_nar/1", "config": NarConfig().as_dict(), "state_dict": model.state_dict()}
    torch.save(blob, tmp_path / "bad.pt")
    with pytest.raises(CheckpointError, match="do not fit"):
        load_checkpoint(tmp_path / "bad.pt")


@pytest.mark.parametrize("content", [b"", b"not a checkpoint at all", b"PK\x03\x04garbage"])
def test_corrupt_file_names_the_file(tmp_path, content):
    path = tmp_path / "corrupt.pt"
    path.write_bytes(content)
    with pytest.raises(CheckpointError, match="corrupt.pt: not a readable checkpoint"):
        load_checkpoint(path)


def test_missing_and_foreign_files(tmp_path):
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "none.pt")
    torch.save({"weights": 1}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not a GNN-NAR checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")
