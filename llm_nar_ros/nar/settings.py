"""The GNN-NAR's settings without torch: the shipped checkpoint, the model configuration, the training options.

model.py, checkpoint.py and train.py import them from here, and so do the ``llm-nar`` commands, whose option
defaults are these fields (their ``--help`` must not import torch).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

from .features import FeatureSpec

_PACKAGE = Path(__file__).resolve().parent.parent
# The shipped, trained weights (see llm_nar_ros/weights/README.md for the command that made them).
DEFAULT_CHECKPOINT = _PACKAGE / "weights" / "gnn_nar.pt"
# The same file as help texts and result records name it (not the install location).
DEFAULT_CHECKPOINT_NAME = DEFAULT_CHECKPOINT.relative_to(_PACKAGE.parent).as_posix()


@dataclass(frozen=True)
class NarConfig:
    """Everything that shapes the weights; saved inside every checkpoint."""

    features: FeatureSpec = field(default_factory=FeatureSpec)
    cnn_channels: tuple[int, ...] = (32, 64, 64)
    cnn_out: int = 128
    feature_dim: int = 128          # width of X_L, what the fusion consumes
    graph_layers: int = 2
    hops: int = 2                   # K: powers of S per layer
    mlp_hidden: int = 128

    def as_dict(self) -> dict:
        d = asdict(self)
        d["cnn_channels"] = list(self.cnn_channels)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "NarConfig":
        d = dict(d)
        d["features"] = FeatureSpec(**d.get("features", {}))
        d["cnn_channels"] = tuple(d.get("cnn_channels", cls.cnn_channels))
        return cls(**d)


@dataclass
class TrainOptions:
    epochs: int = 12
    lr: float = 2e-3
    weight_decay: float = 1e-4
    batch_agents: int = 1024      # agents per batch (whole states of one agent count)
    warmup_steps: int = 200
    val_every: int = 10           # instance seed % val_every == 0 -> validation
    seed: int = 0
    threads: int = 2
    max_batches_per_epoch: int = 0  # 0: all (a cap for quick runs)
    drop_cost_to_go: bool = False   # ablation: train on the first three channels only
