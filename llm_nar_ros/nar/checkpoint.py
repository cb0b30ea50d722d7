"""Save and load GNN-NAR checkpoints: weights plus the configuration that shaped them, loaded strictly.

A checkpoint is a ``torch.save`` dict ``{"format", "config", "state_dict", "meta"}`` read with
``weights_only=True`` (no pickled code runs). Loading compares the stored configuration with the one asked
for (when given) and names every field that differs; a file that is not such a checkpoint raises
``CheckpointError`` naming the file.
"""

from __future__ import annotations

from pathlib import Path

import torch

from ..core.errors import LlmNarError
from .model import GnnNar, NarConfig
from .settings import DEFAULT_CHECKPOINT

FORMAT = "llm_nar_ros.gnn_nar/1"


class CheckpointError(LlmNarError):
    """A checkpoint that cannot be read, or one made for another configuration."""


def save_atomic(path: str | Path, payload: dict) -> Path:
    """``torch.save(payload)`` to ``path`` (its directory made), written beside it first and renamed: never a
    half-written checkpoint under the real name. The fusion checkpoints are saved with it too."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def save_checkpoint(path: str | Path, model: GnnNar, meta: dict | None = None) -> Path:
    return save_atomic(path, {"format": FORMAT, "config": model.cfg.as_dict(), "state_dict": model.state_dict(),
                              "meta": dict(meta or {})})


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = list(v) if isinstance(v, tuple) else v
    return out


def config_differences(a: NarConfig, b: NarConfig) -> list[str]:
    fa, fb = _flat(a.as_dict()), _flat(b.as_dict())
    return [f"{k}: checkpoint {fa.get(k)!r}, expected {fb.get(k)!r}" for k in sorted(set(fa) | set(fb))
            if fa.get(k) != fb.get(k)]


def load_checkpoint(path: str | Path = DEFAULT_CHECKPOINT, expect: NarConfig | None = None
                    ) -> tuple[GnnNar, dict]:
    """The model (eval mode) and the checkpoint's meta dict."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises a zoo of types for truncated or foreign files
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        found = blob.get("format") if isinstance(blob, dict) else type(blob).__name__
        raise CheckpointError(f"{path}: not a GNN-NAR checkpoint (format {found!r}, expected {FORMAT!r})")
    try:
        cfg = NarConfig.from_dict(blob["config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: invalid config in checkpoint ({exc})") from None
    if expect is not None:
        diff = config_differences(cfg, expect)
        if diff:
            raise CheckpointError(f"{path}: made for another configuration: " + "; ".join(diff))
    model = GnnNar(cfg)
    try:
        model.load_state_dict(blob["state_dict"], strict=True)
    except (RuntimeError, KeyError) as exc:
        raise CheckpointError(f"{path}: weights do not fit the stored configuration: {exc}") from None
    model.eval()
    return model, dict(blob.get("meta") or {})
