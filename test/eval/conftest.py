"""A random-init GNN-NAR checkpoint (the trained weights are not needed to test the evaluation)."""

import pytest


@pytest.fixture(scope="session")
def random_checkpoint(tmp_path_factory):
    import torch

    from llm_nar_ros.nar.checkpoint import save_checkpoint
    from llm_nar_ros.nar.model import GnnNar, NarConfig

    torch.manual_seed(0)
    return save_checkpoint(tmp_path_factory.mktemp("ckpt") / "random.pt", GnnNar(NarConfig()))
