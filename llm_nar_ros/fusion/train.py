"""Training of the fusion network on CBS actions, the LLM and the GNN-NAR frozen (the paper: 100 execution
cases, 5K steps).

Batches hold whole states of one agent count (the group is drawn in proportion to its size); the
validation split is by execution case (every fifth instance seed), so no state of a validation episode is
trained on. AdamW with a linear warm-up and cosine decay. Every ``eval_every`` steps: the validation loss
and accuracy against CBS, beside the frozen NAR's and the LLM's own accuracy on the same states, and the
gate values; ``last.pt`` (to resume), ``best.pt`` (lowest validation loss, a plain fusion checkpoint),
``history.json`` and ``learning_curve.png`` (loss, accuracy, gates).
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

from ..core.errors import LlmNarError
from ..nar.checkpoint import save_atomic
from .checkpoint import load_fusion, save_fusion
from .data import Group
from .model import FusionConfig, FusionNet, cross_entropy
from .settings import FusionTrainOptions


class FusionTrainError(LlmNarError, ValueError):
    """Training cannot start: too few cases for both splits, or a damaged ``last.pt`` in the run directory.

    A ValueError too, as these errors were before the package had its own family.
    """


def split(groups: Sequence[Group], val_every: int) -> tuple[list[Group], list[Group]]:
    train, val = [], []
    for g in groups:
        is_val = (g.instance % val_every) == 0
        if (~is_val).any():
            train.append(g.take(np.flatnonzero(~is_val)))
        if is_val.any():
            val.append(g.take(np.flatnonzero(is_val)))
    return train, val


@torch.no_grad()
def evaluate(model: FusionNet, groups: Sequence[Group], batch_states: int = 256) -> dict:
    """Loss and accuracy of the fusion, and the accuracy of the NAR and of the LLM alone, on ``groups``; and
    the agent decisions where the fusion corrects the NAR (NAR wrong, fused right), breaks it (the reverse),
    and where the LLM alone was right and the NAR wrong (what the fusion could correct at most)."""
    model.eval()
    loss_sum = correct = nar_ok = llm_ok = total = 0.0
    fixed = broken = llm_could = 0
    for g in groups:
        for i in range(0, len(g.labels), batch_states):
            idx = np.arange(i, min(i + batch_states, len(g.labels)))
            theta, x_l, adj, labels = g.tensors(idx)
            logits = model(theta, x_l, cross_mask=adj)
            n = labels.numel()
            loss_sum += float(cross_entropy(logits, labels, torch.ones_like(labels, dtype=torch.bool))) * n
            fused_right = (logits.argmax(-1) == labels).numpy()
            nar_right = g.nar_logits[idx].argmax(-1) == g.labels[idx]
            llm_right = g.llm_actions[idx] == g.labels[idx]
            correct += float(fused_right.sum())
            nar_ok += float(nar_right.sum())
            llm_ok += float(llm_right.sum())
            fixed += int((fused_right & ~nar_right).sum())
            broken += int((~fused_right & nar_right).sum())
            llm_could += int((llm_right & ~nar_right).sum())
            total += n
    model.train()
    t = max(total, 1.0)
    return {"loss": loss_sum / t, "acc": correct / t, "nar_acc": nar_ok / t, "llm_acc": llm_ok / t,
            "agent_samples": int(total), "nar_wrong_fused_right": fixed, "nar_right_fused_wrong": broken,
            "llm_right_nar_wrong": llm_could}


def plot_history(history: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    st = [h["step"] for h in history]
    fig, (a, b, c) = plt.subplots(1, 3, figsize=(15, 4))
    a.plot(st, [h["train_loss"] for h in history], label="train")
    a.plot(st, [h["val_loss"] for h in history], label="validation")
    a.set(xlabel="step", ylabel="cross-entropy vs CBS", title="loss")
    a.legend()
    b.plot(st, [100 * h["val_acc"] for h in history], label="LLM-NAR (fusion)")
    b.plot(st, [100 * h["val_nar_acc"] for h in history], "--", label="GNN-NAR alone (frozen)")
    b.plot(st, [100 * h["val_llm_acc"] for h in history], ":", label="LLM alone (parsed)")
    b.set(xlabel="step", ylabel="% actions = CBS", title="validation accuracy")
    b.legend()
    layers = len(history[-1]["gates"])
    for j in range(layers):
        c.plot(st, [h["gates"][j][0] for h in history], label=f"layer {j + 1} cross-attention")
        c.plot(st, [h["gates"][j][1] for h in history], "--", label=f"layer {j + 1} feed-forward")
    c.set(xlabel="step", ylabel="tanh(gate)", title="gates (0 = closed)")
    c.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def train_fusion(groups: Sequence[Group], info: dict, out_dir: str | Path, opts: FusionTrainOptions,
                 meta: dict | None = None, progress: bool = True) -> dict:
    """Train (or resume from ``out_dir/last.pt``); returns the best checkpoint's path and the history."""
    from tqdm import tqdm

    torch.set_num_threads(max(1, opts.threads))
    torch.manual_seed(opts.seed)
    rng = np.random.default_rng(opts.seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    train_groups, val_groups = split(groups, opts.val_every)
    if not train_groups or not val_groups:
        raise FusionTrainError(f"need training and validation cases (validation = seed % {opts.val_every} == 0); "
                               f"have {info.get('cases')} case(s)")
    cfg = FusionConfig(theta_kind=info["theta_kind"], theta_dim=info["theta_width"], nar_dim=info["nar_dim"],
                       d_model=opts.d_model, heads=opts.heads, layers=opts.layers)
    model = FusionNet(cfg)
    optim = torch.optim.AdamW(model.parameters(), lr=opts.lr, weight_decay=opts.weight_decay)
    sizes = np.array([len(g.labels) for g in train_groups], float)
    weights = sizes / sizes.sum()

    def lr_at(step: int) -> float:
        if step < opts.warmup_steps:
            return opts.lr * (step + 1) / opts.warmup_steps
        p = (step - opts.warmup_steps) / max(1, opts.steps - opts.warmup_steps)
        return opts.lr * 0.5 * (1 + math.cos(math.pi * min(1.0, p)))

    meta = {**(meta or {}), "data": info, "options": asdict(opts),
            "train_states": int(sizes.sum()), "val_states": int(sum(len(g.labels) for g in val_groups))}
    history, start, best = [], 0, float("inf")
    last = out / "last.pt"
    if last.is_file():
        try:
            blob = torch.load(last, map_location="cpu", weights_only=True)
        except Exception as exc:  # torch.load raises many kinds on a damaged file (EOFError, UnpicklingError, ...)
            raise FusionTrainError(f"{last}: not a resumable run ({type(exc).__name__}: {exc}); "
                                   "delete it or use another --out") from None
        if not isinstance(blob, dict):
            raise FusionTrainError(f"{last}: not a resumable run; delete it or use another --out")
        if blob.get("config") == cfg.as_dict() and blob.get("options") == asdict(opts):
            model.load_state_dict(blob["model"])
            optim.load_state_dict(blob["optim"])
            history, start, best = blob["history"], blob["step"], blob["best"]
            rng = np.random.default_rng([opts.seed, start])
            print(f"resuming from {last} at step {start}")
    t_start = time.time() - (history[-1]["wall_s"] if history else 0.0)
    model.train()
    running: list[float] = []
    bar = tqdm(range(start, opts.steps), desc="train-fusion", unit="step", disable=not progress,
               initial=start, total=opts.steps)
    for step in bar:
        g = train_groups[rng.choice(len(train_groups), p=weights)]
        idx = rng.choice(len(g.labels), size=min(opts.batch_states, len(g.labels)), replace=False)
        theta, x_l, adj, labels = g.tensors(idx)
        for pg in optim.param_groups:
            pg["lr"] = lr_at(step)
        loss = cross_entropy(model(theta, x_l, cross_mask=adj), labels, torch.ones_like(labels, dtype=torch.bool))
        optim.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optim.step()
        running.append(float(loss.detach()))
        if (step + 1) % opts.eval_every == 0 or step + 1 == opts.steps:
            v = evaluate(model, val_groups)
            rec = {"step": step + 1, "train_loss": float(np.mean(running)), "val_loss": v["loss"],
                   "val_acc": v["acc"], "val_nar_acc": v["nar_acc"], "val_llm_acc": v["llm_acc"],
                   **{f"val_{k}": v[k] for k in ("agent_samples", "nar_wrong_fused_right", "nar_right_fused_wrong",
                                                 "llm_right_nar_wrong")},
                   "gates": model.gates(), "lr": lr_at(step), "wall_s": time.time() - t_start}
            running = []
            history.append(rec)
            if v["loss"] < best:
                best = v["loss"]
                save_fusion(out / "best.pt", model, {**meta, "step": step + 1, "val": v})
            save_atomic(last, {"model": model.state_dict(), "optim": optim.state_dict(), "history": history,
                               "step": step + 1, "best": best, "config": cfg.as_dict(), "options": asdict(opts)})
            (out / "history.json").write_text(json.dumps(history, indent=1))
            plot_history(history, out / "learning_curve.png",
                         f"LLM-NAR fusion ({cfg.theta_kind} Theta, {info.get('cases')} cases)")
            bar.set_postfix_str(f"val {v['loss']:.3f} acc {100 * v['acc']:.1f}% (NAR {100 * v['nar_acc']:.1f}%)")
    bar.close()
    return {"best": str(out / "best.pt"), "history": history, "meta": meta}


def closed_gate_copy(path: str | Path) -> FusionNet:
    """The checkpoint's model with its cross-attention gates shut (the 'gate closed' ablation)."""
    model, _ = load_fusion(path)
    model.close_gates()
    return model
