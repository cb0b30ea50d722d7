"""``llm-nar train-fusion``: train the LLM-NAR fusion on collect-llm data with the frozen GNN-NAR."""

from __future__ import annotations

import json
import sys

from ..fusion.settings import DEFAULT_CHECKPOINT_NAME as FUSION_CHECKPOINT_NAME
from ..fusion.settings import FusionTrainOptions
from ..llm.theta import THETA_KINDS
from ..nar.settings import DEFAULT_CHECKPOINT_NAME as NAR_CHECKPOINT_NAME
from ..core.defaults import default_of
from .argtypes import nonnegative_int, positive_float, positive_int

DEFAULT_DATA = "data/llm"


def add_train_fusion(sub) -> None:
    p = sub.add_parser("train-fusion", help="train the gated cross-attention fusion (LLM-NAR)",
                       description="Cross-entropy on CBS actions over the LLM's Theta (from llm-nar collect-llm) "
                                   "and the frozen GNN-NAR's X_L of the same states; the paper's 100 execution "
                                   "cases and 5K steps by default. Validation split by case (every fifth seed); "
                                   "resumes from OUT/last.pt; writes best.pt, history.json, learning_curve.png.")
    p.add_argument("--data", default=DEFAULT_DATA, help=f"collect-llm directory, or several separated by commas "
                   f"(default {DEFAULT_DATA})")
    p.add_argument("--nar", help=f"frozen GNN-NAR checkpoint (default: the shipped {NAR_CHECKPOINT_NAME})")
    p.add_argument("--theta", choices=THETA_KINDS, default="onehot", help="Theta kind the fusion reads "
                   "(default onehot; hidden/both/dist need data collected with that --theta, or both/all)")
    p.add_argument("--cases", type=nonnegative_int, default=100,
                   help="training execution cases (episodes), 0 = all (default "
                   "100, the paper's); the validation cases (every fifth seed) are always all used")
    p.add_argument("--sources", default="cbs,llm", help="which collect-llm rollouts to use (default both)")
    def default(name: str):
        return default_of(FusionTrainOptions, name)

    p.add_argument("--steps", type=positive_int, default=default("steps"))
    p.add_argument("--batch-states", type=positive_int, default=default("batch_states"))
    p.add_argument("--lr", type=positive_float, default=default("lr"))
    p.add_argument("--eval-every", type=positive_int, default=default("eval_every"))
    p.add_argument("--d-model", type=positive_int, default=default("d_model"))
    p.add_argument("--layers", type=positive_int, default=default("layers"),
                   help="N_l (default %(default)s, the paper's)")
    p.add_argument("--seed", type=nonnegative_int, default=default("seed"))
    p.add_argument("--threads", type=positive_int, default=default("threads"))
    p.add_argument("--out", default="out/fusion-train", help="run directory (default out/fusion-train)")
    p.add_argument("--ship", metavar="PT", help=f"also copy the best checkpoint here (e.g. {FUSION_CHECKPOINT_NAME})")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_cmd_train_fusion)


def _cmd_train_fusion(args) -> int:
    import hashlib
    import shutil
    from pathlib import Path

    import torch

    from ..fusion.data import FusionDataError, load_fusion_data
    from ..fusion.train import train_fusion
    from ..nar.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint

    print(f"seed {args.seed}", file=sys.stderr)
    torch.set_num_threads(max(1, args.threads))
    nar_path = Path(args.nar) if args.nar else DEFAULT_CHECKPOINT
    nar, _ = load_checkpoint(nar_path)
    try:
        groups, info = load_fusion_data(args.data.split(","), nar, args.theta, max_cases=args.cases,
                                        sources=args.sources.split(","), progress=not args.no_progress,
                                        val_every=5)
    except FusionDataError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{info['cases']} training + {info['val_cases']} validation cases, {info['states']} states, "
          f"{info['agent_samples']} agent samples, Theta "
          f"{args.theta} {info['theta_width']} wide", file=sys.stderr)
    opts = FusionTrainOptions(steps=args.steps, batch_states=args.batch_states, lr=args.lr,
                              eval_every=args.eval_every, seed=args.seed, threads=args.threads,
                              d_model=args.d_model, layers=args.layers)
    nar_meta = {"checkpoint": str(nar_path), "sha256": hashlib.sha256(nar_path.read_bytes()).hexdigest(),
                "feature_dim": nar.cfg.feature_dim}
    try:
        res = train_fusion(groups, info, args.out, opts, meta={"nar": nar_meta}, progress=not args.no_progress)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.ship:
        shutil.copyfile(res["best"], args.ship)
        print(f"shipped {res['best']} -> {args.ship}", file=sys.stderr)
    last = res["history"][-1]
    best = min(res["history"], key=lambda h: h["val_loss"])
    print(json.dumps({"best": res["best"], "steps": last["step"], "cases": info["cases"],
                      "val_cases": info["val_cases"],
                      "states": info["states"],
                      "best_step": best["step"], "val_loss": best["val_loss"], "val_acc": best["val_acc"],
                      "val_nar_acc": best["val_nar_acc"], "val_llm_acc": best["val_llm_acc"],
                      **{k: best[k] for k in ("val_agent_samples", "val_nar_wrong_fused_right",
                                              "val_nar_right_fused_wrong", "val_llm_right_nar_wrong") if k in best},
                      "gates": last["gates"], "wall_s": last["wall_s"]}))
    return 0
