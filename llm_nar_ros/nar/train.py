"""Imitation training of the GNN-NAR on CBS expert data (cross-entropy on the CBS actions).

Batches hold whole states (every agent of a state, its graph intact) of one agent count; the validation
split is by instance (every tenth seed), so no state of a validation instance is trained on. AdamW with a
linear warm-up and cosine decay; after every epoch ``last.pt`` (model + optimiser, to resume), ``best.pt``
(lowest validation loss, a plain model checkpoint), ``history.json`` and ``learning_curve.png``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from ..core.errors import LlmNarError
from .checkpoint import load_checkpoint, save_atomic, save_checkpoint
from .data import NarDataError, decode_fov, load_shards
from .features import FeatureSpec
from .model import GnnNar, NarConfig
from .settings import TrainOptions


class NarTrainError(LlmNarError, ValueError):
    """Training cannot start: the model does not fit the data, or ``--out`` holds a run with other settings.

    A ValueError too, as these errors were before the package had its own family.
    """


class Batches:
    """Index of (group, state indices) batches over shards grouped by agent count."""

    def __init__(self, shards: list[dict], spec: FeatureSpec, keep: str, val_every: int, drop_ctg: bool):
        groups: dict[int, list[dict]] = {}
        for s in shards:
            inst = s["instance"]
            mask = (inst % val_every == 0) if keep == "val" else (inst % val_every != 0)
            if not mask.any():
                continue
            n = s["actions"].shape[1]
            groups.setdefault(n, []).append({k: s[k][mask] for k in ("fov", "adj", "actions")})
        self.groups = {}
        for n, parts in groups.items():
            fov = np.concatenate([p["fov"] for p in parts])
            if drop_ctg:
                fov = fov[:, :, :3]
            self.groups[n] = {"fov": fov, "adj": np.concatenate([p["adj"] for p in parts]),
                              "actions": np.concatenate([p["actions"] for p in parts])}
        self.spec = spec
        self.drop_ctg = drop_ctg

    @property
    def states(self) -> int:
        return sum(len(g["actions"]) for g in self.groups.values())

    @property
    def agent_samples(self) -> int:
        return sum(g["actions"].size for g in self.groups.values())

    def plan(self, batch_agents: int, rng: np.random.Generator | None) -> list[tuple[int, np.ndarray]]:
        out = []
        for n, g in self.groups.items():
            idx = np.arange(len(g["actions"]))
            if rng is not None:
                rng.shuffle(idx)
            per = max(1, batch_agents // n)
            out += [(n, idx[i:i + per]) for i in range(0, len(idx), per)]
        if rng is not None:
            order = rng.permutation(len(out))
            out = [out[i] for i in order]
        return out

    def tensors(self, n: int, idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        g = self.groups[n]
        spec = self.spec if not self.drop_ctg else FeatureSpec(self.spec.fov, False, self.spec.comm_radius)
        fov = torch.from_numpy(decode_fov(g["fov"][idx], spec))
        adj = torch.from_numpy(g["adj"][idx].astype(np.float32))
        act = torch.from_numpy(g["actions"][idx].astype(np.int64))
        return fov, adj, act


def evaluate_loss(model: GnnNar, batches: Batches, batch_agents: int) -> tuple[float, float]:
    model.eval()
    tot, correct, count = 0.0, 0, 0
    with torch.inference_mode():
        for n, idx in batches.plan(batch_agents * 4, None):
            fov, adj, act = batches.tensors(n, idx)
            logits, _ = model(fov, adj)
            tot += F.cross_entropy(logits.reshape(-1, 5), act.reshape(-1), reduction="sum").item()
            correct += (logits.argmax(-1) == act).sum().item()
            count += act.numel()
    model.train()
    return tot / max(count, 1), correct / max(count, 1)


def plot_curve(history: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [h["epoch"] for h in history]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    a.plot(ep, [h["train_loss"] for h in history], "o-", label="train")
    a.plot(ep, [h["val_loss"] for h in history], "s-", label="validation")
    a.set_xlabel("epoch"), a.set_ylabel("cross-entropy"), a.legend(), a.grid(alpha=.3)
    b.plot(ep, [100 * h["val_acc"] for h in history], "s-", color="tab:green")
    b.set_xlabel("epoch"), b.set_ylabel("validation accuracy vs CBS action (%)"), b.grid(alpha=.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def train(data_dir: str | Path | Sequence[str | Path], out_dir: str | Path, opts: TrainOptions,
          cfg: NarConfig | None = None, cells: Sequence[str] | None = None, progress: bool = True, log=print,
          init: str | Path | None = None) -> dict:
    """Train (or resume) a run in ``out_dir`` on one or more data directories of one feature spec.
    ``init``: start from these weights (fine-tuning, e.g. after data aggregation)."""
    from tqdm import tqdm

    torch.manual_seed(opts.seed)
    torch.set_num_threads(opts.threads)
    rng = np.random.default_rng(opts.seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dirs = [data_dir] if isinstance(data_dir, (str, Path)) else list(data_dir)
    shards, spec = [], None
    for d in dirs:
        manifest, part = load_shards(d, cells)
        if not part:
            if cells is not None and manifest["shards"]:
                have = sorted({s["cell"] for s in manifest["shards"]})
                raise NarDataError(f"{d}: no shards of the cells {', '.join(cells)} (it has {', '.join(have)})")
            raise NarDataError(f"{d}: no shards (run `llm-nar gen-data` first)")
        s_d = FeatureSpec(**manifest["features"])
        if spec is not None and s_d != spec:
            raise NarDataError(f"{d}: features {s_d} differ from {dirs[0]}'s {spec}")
        spec = s_d
        shards += part
    if opts.drop_cost_to_go:
        spec_used = FeatureSpec(spec.fov, False, spec.comm_radius)
    else:
        spec_used = spec
    cfg = cfg or NarConfig(features=spec_used)
    if cfg.features != spec_used:
        raise NarTrainError(f"model features {cfg.features} do not match the data's {spec_used}")
    train_b = Batches(shards, spec, "train", opts.val_every, opts.drop_cost_to_go)
    val_b = Batches(shards, spec, "val", opts.val_every, opts.drop_cost_to_go)
    del shards
    log(f"data: {train_b.states} train states ({train_b.agent_samples} agent samples), "
        f"{val_b.states} validation states ({val_b.agent_samples})")
    model = GnnNar(cfg)
    if init is not None:
        start, _ = load_checkpoint(init, expect=cfg)
        model.load_state_dict(start.state_dict())
        log(f"initialised from {init}")
    optim = torch.optim.AdamW(model.parameters(), lr=opts.lr, weight_decay=opts.weight_decay)
    per_epoch = len(train_b.plan(opts.batch_agents, None))
    if opts.max_batches_per_epoch:
        per_epoch = min(per_epoch, opts.max_batches_per_epoch)
    total = per_epoch * opts.epochs

    def lr_at(step: int) -> float:
        if step < opts.warmup_steps:
            return opts.lr * (step + 1) / opts.warmup_steps
        frac = (step - opts.warmup_steps) / max(1, total - opts.warmup_steps)
        return opts.lr * 0.5 * (1 + math.cos(math.pi * min(frac, 1.0)))

    history, start_epoch, best = [], 0, float("inf")
    state_path = out / "last.pt"
    if state_path.exists():  # resume
        try:
            blob = torch.load(state_path, map_location="cpu", weights_only=False)
            same = blob["config"] == cfg.as_dict() and blob["options"] == asdict(opts)
        except Exception as exc:  # torch.load raises many kinds on a damaged file (EOFError, RuntimeError, ...)
            raise NarTrainError(f"{state_path}: not a resumable run ({type(exc).__name__}: {exc}); "
                                "delete it or use another --out") from None
        if not same:
            raise NarTrainError(f"{state_path}: a run with other settings; use another --out")
        model.load_state_dict(blob["model"])
        optim.load_state_dict(blob["optim"])
        history, start_epoch, best = blob["history"], blob["epoch"] + 1, blob["best"]
        rng = np.random.default_rng(opts.seed + start_epoch)
        log(f"resuming after epoch {start_epoch}")
    t_start = time.time() - (history[-1]["wall_s"] if history else 0.0)
    step = start_epoch * per_epoch
    for epoch in range(start_epoch, opts.epochs):
        model.train()
        plan = train_b.plan(opts.batch_agents, rng)[:per_epoch]
        run_loss, run_n = 0.0, 0
        bar = tqdm(plan, desc=f"epoch {epoch + 1}/{opts.epochs}", unit="batch", disable=not progress,
                   leave=False)
        for n, idx in bar:
            for group in optim.param_groups:
                group["lr"] = lr_at(step)
            fov, adj, act = train_b.tensors(n, idx)
            logits, _ = model(fov, adj)
            loss = F.cross_entropy(logits.reshape(-1, 5), act.reshape(-1))
            optim.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            optim.step()
            step += 1
            run_loss += loss.item() * act.numel()
            run_n += act.numel()
            bar.set_postfix(loss=f"{run_loss / run_n:.4f}")
        val_loss, val_acc = evaluate_loss(model, val_b, opts.batch_agents)
        rec = {"epoch": epoch + 1, "train_loss": run_loss / max(run_n, 1), "val_loss": val_loss,
               "val_acc": val_acc, "lr": lr_at(step), "wall_s": round(time.time() - t_start, 1)}
        history.append(rec)
        log(json.dumps(rec))
        meta = {"data": [str(d) for d in dirs], "init": str(init) if init else None, "epoch": epoch + 1,
                "val_loss": val_loss, "val_acc": val_acc,
                "options": asdict(opts), "train_states": train_b.states}
        if val_loss < best:
            best = val_loss
            save_checkpoint(out / "best.pt", model, meta)
        save_atomic(state_path, {"config": cfg.as_dict(), "options": asdict(opts), "model": model.state_dict(),
                                 "optim": optim.state_dict(), "history": history, "epoch": epoch, "best": best})
        (out / "history.json").write_text(json.dumps(history, indent=1))
        plot_curve(history, out / "learning_curve.png",
                   f"GNN-NAR imitation of CBS ({train_b.agent_samples} agent samples)")
    final, meta = load_checkpoint(out / "best.pt")
    return {"best": str(out / "best.pt"), "history": history, "meta": meta}
