"""Save and load fusion checkpoints: weights, their configuration, and what they were trained against.

A checkpoint is a ``torch.save`` dict ``{"format", "config", "state_dict", "meta"}`` read with
``weights_only=True``. ``meta["nar"]`` records the GNN-NAR the fusion was trained on (its feature width and
the checkpoint's sha256). ``check_fits_nar`` refuses a fusion whose X_L width is not the NAR's: a planner or
node calls it at start-up, so a mismatch fails there with a clear message, not on the first step.
"""

from __future__ import annotations

from pathlib import Path

import torch

from ..core.errors import LlmNarError
from ..nar.checkpoint import save_atomic
from .model import FusionConfig, FusionNet
from .settings import DEFAULT_CHECKPOINT

FORMAT = "llm_nar_ros.fusion/1"


class FusionCheckpointError(LlmNarError):
    """A fusion checkpoint that cannot be read or does not fit the models around it."""


def save_fusion(path: str | Path, model: FusionNet, meta: dict | None = None) -> Path:
    return save_atomic(path, {"format": FORMAT, "config": model.cfg.as_dict(), "state_dict": model.state_dict(),
                              "meta": dict(meta or {})})


def load_fusion(path: str | Path = DEFAULT_CHECKPOINT) -> tuple[FusionNet, dict]:
    """The model (eval mode) and the checkpoint's meta dict."""
    path = Path(path)
    if not path.is_file():
        raise FusionCheckpointError(f"{path}: no such fusion checkpoint")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for truncated or foreign files
        raise FusionCheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        found = blob.get("format") if isinstance(blob, dict) else type(blob).__name__
        raise FusionCheckpointError(f"{path}: not a fusion checkpoint (format {found!r}, expected {FORMAT!r})")
    try:
        cfg = FusionConfig.from_dict(blob["config"])
        model = FusionNet(cfg)
        model.load_state_dict(blob["state_dict"], strict=True)
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise FusionCheckpointError(f"{path}: config or weights do not load: {exc}") from None
    model.eval()
    return model, dict(blob.get("meta") or {})


def check_fits_nar(model: FusionNet, nar_feature_dim: int, source: str = "fusion checkpoint") -> None:
    if model.cfg.nar_dim != nar_feature_dim:
        raise FusionCheckpointError(
            f"{source}: made for a GNN-NAR with {model.cfg.nar_dim}-wide features, but the GNN-NAR in use has "
            f"feature_dim {nar_feature_dim}; train the fusion against this NAR (llm-nar train-fusion --nar ...)")


def check_fits_theta(model: FusionNet, kind: str, width: int, source: str = "fusion checkpoint") -> None:
    if (model.cfg.theta_kind, model.cfg.theta_dim) != (kind, width):
        raise FusionCheckpointError(
            f"{source}: expects Theta {model.cfg.theta_kind!r} {model.cfg.theta_dim} wide, the LLM side gives "
            f"{kind!r} {width} wide")
