"""The fusion's settings without torch: the shipped checkpoint and the training options.

checkpoint.py and train.py import them from here, and so do the ``llm-nar`` commands, whose option defaults
are these fields (their ``--help`` must not import torch).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent.parent
DEFAULT_CHECKPOINT = _PACKAGE / "weights" / "fusion.pt"
# The same file as help texts and result records name it (not the install location).
DEFAULT_CHECKPOINT_NAME = DEFAULT_CHECKPOINT.relative_to(_PACKAGE.parent).as_posix()


@dataclass
class FusionTrainOptions:
    steps: int = 5000
    batch_states: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 200
    eval_every: int = 250
    val_every: int = 5            # instance seed % val_every == 0 -> validation
    seed: int = 0
    threads: int = 1
    d_model: int = 128
    heads: int = 4
    layers: int = 3
