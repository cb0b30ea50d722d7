"""``llm-nar gen-data``, ``train-nar`` and ``aggregate-nar``: the GNN-NAR's command-line entry points.

The option defaults are the library's own (``default_of``): the feature spec, the training options, the
keywords of ``generate`` and ``aggregate``.
"""

from __future__ import annotations

import json
import sys

from ..nar.acting import ACTING_MODES
from ..nar.aggregate import DAGGER_SEED_BASE, aggregate
from ..eval.lifelong_dagger import LIFELONG_SEED_BASE, MAP_KINDS, aggregate_lifelong
from ..nar.data import TRAIN_SEED_BASE, generate
from ..nar.features import FeatureSpec
from ..nar.settings import DEFAULT_CHECKPOINT_NAME as NAR_CHECKPOINT_NAME
from ..nar.settings import NarConfig, TrainOptions
from ..core.defaults import default_of
from .argtypes import nonnegative_int, positive_float, positive_int

DEFAULT_DATA = "data/nar"


def add_gen_data(sub) -> None:
    p = sub.add_parser("gen-data", help="generate CBS expert data for the GNN-NAR",
                       description="Solve seeded instances of the paper's settings (and larger ones) with CBS "
                                   "and record every state's fields of view, agent graph and CBS actions, in "
                                   "sharded files with a manifest. Resumes: existing shards are kept.")
    p.add_argument("--out", default=DEFAULT_DATA, help=f"data directory (default {DEFAULT_DATA})")
    p.add_argument("--instances", type=positive_int, default=150, help="instances per cell (default %(default)s)")
    p.add_argument("--seed", type=nonnegative_int, default=None, help=f"first instance seed (default "
                   f"{TRAIN_SEED_BASE}; each cell takes its own range of 10000 from there)")
    p.add_argument("--workers", type=positive_int, default=None, help="processes (default: one per core)")
    p.add_argument("--time-limit", type=positive_float, default=default_of(generate, "time_limit"),
                   help="CBS budget per instance, s (default %(default)g)")
    p.add_argument("--no-extra", action="store_true", help="only the paper's 30 cells")
    p.add_argument("--cells", help="comma-separated subset of cell names (e.g. 8x8-0pct-4a)")
    p.add_argument("--no-cost-to-go", action="store_true", help="leave out the cost-to-go channel")
    p.add_argument("--fov", type=positive_int, default=default_of(FeatureSpec, "fov"))
    p.add_argument("--comm-radius", type=positive_float, default=default_of(FeatureSpec, "comm_radius"))
    p.set_defaults(func=_cmd_gen_data)


def _cmd_gen_data(args) -> int:
    from ..nar.data import paper_cells

    seed = TRAIN_SEED_BASE if args.seed is None else args.seed
    print(f"seed {seed}", file=sys.stderr)
    cells = paper_cells(extra=not args.no_extra)
    if args.cells:
        wanted = set(args.cells.split(","))
        unknown = wanted - {c.name for c in cells}
        if unknown:
            print(f"error: unknown cells {sorted(unknown)} (known: {', '.join(c.name for c in cells)})",
                  file=sys.stderr)
            return 2
        cells = [c for c in cells if c.name in wanted]
    spec = FeatureSpec(fov=args.fov, cost_to_go=not args.no_cost_to_go, comm_radius=args.comm_radius)
    m = generate(args.out, cells, args.instances, spec, seed=seed, time_limit=args.time_limit,
                 workers=args.workers)
    print(json.dumps({"out": args.out, "states": m["states"], "shards": len(m["shards"]),
                      "unsolved_this_run": m["unsolved_this_run"], "resumed_shards": m["resumed_shards"]}))
    return 0


def add_train_nar(sub) -> None:
    p = sub.add_parser("train-nar", help="train the GNN-NAR on CBS expert data",
                       description="Imitation training (cross-entropy on CBS actions) with a validation split "
                                   "by instance, warm-up + cosine learning rate, per-epoch checkpoints "
                                   "(resumes from OUT/last.pt) and a learning-curve plot.")
    p.add_argument("--data", default=DEFAULT_DATA, help=f"data directory, or several separated by commas "
                   f"(default {DEFAULT_DATA})")
    p.add_argument("--init", metavar="PT", help="start from these weights (fine-tuning)")
    p.add_argument("--out", default="out/nar-train", help="run directory (default out/nar-train)")
    p.add_argument("--epochs", type=positive_int, default=default_of(TrainOptions, "epochs"))
    p.add_argument("--lr", type=positive_float, default=default_of(TrainOptions, "lr"))
    p.add_argument("--batch-agents", type=positive_int, default=default_of(TrainOptions, "batch_agents"),
                   help="agents per batch (default %(default)s)")
    p.add_argument("--seed", type=nonnegative_int, default=default_of(TrainOptions, "seed"))
    p.add_argument("--threads", type=positive_int, default=default_of(TrainOptions, "threads"))
    p.add_argument("--max-batches", type=nonnegative_int, default=default_of(TrainOptions, "max_batches_per_epoch"),
                   help="cap batches per epoch (0: all)")
    p.add_argument("--cells", help="comma-separated subset of the data's cells")
    p.add_argument("--no-cost-to-go", action="store_true", help="ablation: drop the cost-to-go channel")
    p.add_argument("--feature-dim", type=positive_int, default=default_of(NarConfig, "feature_dim"),
                   help="width of X_L (default %(default)s)")
    p.add_argument("--ship", metavar="PT", help=f"also copy the best checkpoint here (e.g. {NAR_CHECKPOINT_NAME})")
    p.set_defaults(func=_cmd_train_nar)


def _cmd_train_nar(args) -> int:
    import shutil

    from ..nar.data import read_manifest
    from ..nar.train import train

    print(f"seed {args.seed}", file=sys.stderr)
    opts = TrainOptions(epochs=args.epochs, lr=args.lr, batch_agents=args.batch_agents, seed=args.seed,
                        threads=args.threads, max_batches_per_epoch=args.max_batches,
                        drop_cost_to_go=args.no_cost_to_go)
    data_dirs = args.data.split(",")
    _, spec = read_manifest(data_dirs[0])   # NarDataError naming the file: no data, or a bad manifest
    if args.no_cost_to_go:
        spec = FeatureSpec(spec.fov, False, spec.comm_radius)
    cfg = NarConfig(features=spec, feature_dim=args.feature_dim)
    res = train(data_dirs, args.out, opts, cfg, args.cells.split(",") if args.cells else None,
                log=lambda m: print(m, file=sys.stderr), init=args.init)
    if args.ship:
        shutil.copyfile(res["best"], args.ship)
        print(f"shipped {res['best']} -> {args.ship}", file=sys.stderr)
    last = res["history"][-1]
    print(json.dumps({"best": res["best"], "epochs": len(res["history"]), "val_loss": res["meta"]["val_loss"],
                      "val_acc": res["meta"]["val_acc"], "wall_s": last["wall_s"]}))
    return 0


def add_aggregate(sub) -> None:
    p = sub.add_parser("aggregate-nar", help="data aggregation: label the policy's own states with CBS",
                       description="Roll the current GNN-NAR out on fresh training instances and label every "
                                   "EVERY-th visited state with the first step of a CBS plan from there "
                                   "(DAgger). Writes shards like gen-data; resumable.")
    p.add_argument("--checkpoint", required=True, help="the policy to roll out")
    p.add_argument("--acting", default=default_of(aggregate, "acting"), choices=ACTING_MODES)
    p.add_argument("--out", default="data/nar-dagger")
    p.add_argument("--instances", type=positive_int, default=60, help="instances per cell (default %(default)s)")
    p.add_argument("--every", type=positive_int, default=None,
                   help=f"label every k-th step (default {default_of(aggregate, 'every')}; "
                        f"--lifelong {default_of(aggregate_lifelong, 'every')})")
    p.add_argument("--per-episode", type=positive_int, default=None,
                   help=f"at most this many states per episode (default {default_of(aggregate, 'per_episode')}; "
                        f"--lifelong {default_of(aggregate_lifelong, 'per_episode')})")
    p.add_argument("--seed", type=nonnegative_int, default=None,
                   help=f"first instance seed (default {DAGGER_SEED_BASE})")
    p.add_argument("--workers", type=positive_int, default=None)
    p.add_argument("--time-limit", type=positive_float, default=None,
                   help=f"CBS budget per state, s (default {default_of(aggregate, 'time_limit')}; "
                        f"--lifelong {default_of(aggregate_lifelong, 'time_limit')})")
    p.add_argument("--no-extra", action="store_true", help="only the paper's 30 cells")
    p.add_argument("--lifelong", action="store_true",
                   help="roll the lifelong planner out on generated random and maze maps with goals that restart "
                        "(POGEMA's on_target: restart) instead of one-shot instances (eval.lifelong_dagger)")
    p.add_argument("--agents", default="8,16,24,32", help="--lifelong: fleet sizes (default %(default)s)")
    p.add_argument("--kinds", default=",".join(MAP_KINDS), help="--lifelong: map kinds (default %(default)s)")
    p.add_argument("--steps", type=positive_int, default=default_of(aggregate_lifelong, "steps"),
                   help="--lifelong: steps per episode (default %(default)s)")
    p.add_argument("--warmup", type=nonnegative_int, default=default_of(aggregate_lifelong, "warmup"),
                   help="--lifelong: first labelled step (default %(default)s)")
    p.add_argument("--plan-steps", type=positive_int, default=default_of(aggregate_lifelong, "plan_steps"),
                   help="--lifelong: samples per CBS plan, its first states (default %(default)s)")
    p.set_defaults(func=_cmd_aggregate)


def _cmd_aggregate(args) -> int:
    from ..nar.data import paper_cells

    if args.lifelong:
        return _cmd_aggregate_lifelong(args)
    seed = DAGGER_SEED_BASE if args.seed is None else args.seed
    print(f"seed {seed}", file=sys.stderr)
    every, per_episode, time_limit = _labelling(args, aggregate)
    m = aggregate(args.out, paper_cells(extra=not args.no_extra), args.instances, args.checkpoint, args.acting,
                  every=every, per_episode=per_episode, seed=seed, time_limit=time_limit,
                  workers=args.workers)
    print(json.dumps({"out": args.out, "states": m["states"], "shards": len(m["shards"]),
                      "visited_this_run": m["visited_this_run"], "labelled_this_run": m["labelled_this_run"]}))
    return 0


def _labelling(args, owner) -> tuple:
    """--every, --per-episode and --time-limit, each defaulting to the mode's own (``owner``'s keyword)."""
    return tuple(default_of(owner, k) if getattr(args, k) is None else getattr(args, k)
                 for k in ("every", "per_episode", "time_limit"))


def _cmd_aggregate_lifelong(args) -> int:
    from ..eval.lifelong_dagger import LifelongCell

    seed = LIFELONG_SEED_BASE if args.seed is None else args.seed
    kinds = args.kinds.split(",")
    unknown = sorted(set(kinds) - set(MAP_KINDS))
    try:
        agents = [int(a) for a in args.agents.split(",")]
        if unknown or min(agents) < 1 or max(agents) > 99:
            raise ValueError
    except ValueError:
        print(f"error: --kinds must name {', '.join(MAP_KINDS)} and --agents be integers "
              f"from 1 to 99 (got --kinds {args.kinds!r}, --agents {args.agents!r})", file=sys.stderr)
        return 2
    print(f"seed {seed}", file=sys.stderr)
    every, per_episode, time_limit = _labelling(args, aggregate_lifelong)
    m = aggregate_lifelong(args.out, [LifelongCell(k, n) for k in kinds for n in agents], args.instances,
                           args.checkpoint, steps=args.steps, every=every, warmup=args.warmup,
                           per_episode=per_episode, plan_steps=args.plan_steps, time_limit=time_limit, seed=seed)
    print(json.dumps({"out": args.out, "states": m["states"], "shards": len(m["shards"]),
                      "visited_this_run": m["visited_this_run"], "labelled_this_run": m["labelled_this_run"]}))
    return 0
