"""``llm-nar collect-llm``: the LLM's answers and Theta along CBS and LLM rollouts (the fusion's data)."""

from __future__ import annotations

import json
import sys

from ..core.run_dir import fresh_run_dir
from ..llm.collect import COLLECT_SEED_BASE, SOURCES, collect
from ..llm.theta import THETA_KINDS
from ..core.defaults import default_of
from .argtypes import nonnegative_int, positive_float, positive_int
from .options import add_llm_arguments, planner_from_args

MEASURE_ROOT = "out/collect-llm"   # by default a fresh directory per run; data/* (committed) only when named


def add_collect(sub) -> None:
    p = sub.add_parser("collect-llm", help="collect the LLM's answers and Theta for fusion training",
                       description="Run the LLM on the states of CBS plans (teacher forcing) and along its own "
                                   "rollouts (labelled by CBS from each state); sharded, resumable, with "
                                   "transcripts.")
    p.add_argument("--out", default=None, help=f"data directory (default: a fresh {MEASURE_ROOT}/<time>/; an "
                   "earlier run's directory, e.g. data/llm, resumes it)")
    p.add_argument("--cells", default="8x8-0pct-4a", help="comma-separated cells SIDExSIDE-Rpct-Na (default "
                   "8x8-0pct-4a) or 'paper' for the paper's 30")
    p.add_argument("--episodes", type=positive_int, default=5,
                   help="episodes per cell and source (default %(default)s)")
    p.add_argument("--sources", default=",".join(SOURCES), help="cbs, llm or both (default both)")
    p.add_argument("--theta", choices=THETA_KINDS, default=default_of(collect, "kind"),
                   help="Theta kind (default %(default)s)")
    p.add_argument("--seed", type=nonnegative_int, default=COLLECT_SEED_BASE,
                   help=f"first seed (default {COLLECT_SEED_BASE})")
    p.add_argument("--time-limit", type=positive_float, default=default_of(collect, "time_limit"),
                   help="CBS budget per plan (default %(default)g s)")
    add_llm_arguments(p)
    p.set_defaults(func=_cmd_collect)


def parse_cells(text: str) -> list[tuple[int, float, int]]:
    from ..core.instance import PAPER_AGENTS, PAPER_MAPS, parse_cell_name
    from ..llm.backends.base import BackendError

    if text == "paper":
        return [(s, r, n) for s, r in PAPER_MAPS for n in PAPER_AGENTS]
    try:
        return [parse_cell_name(part) for part in text.split(",")]
    except ValueError as exc:
        raise BackendError(f"--cells: {exc}") from None


def _cmd_collect(args) -> int:
    from ..llm.theta import needs_hidden

    print(f"seed {args.seed}", file=sys.stderr)
    cells = parse_cells(args.cells)
    if args.out is None:
        args.out = fresh_run_dir(MEASURE_ROOT)
    print(f"data: {args.out}/", file=sys.stderr)
    planner = planner_from_args(args, "llm")  # builds the backend from the shared options
    backend = planner.backend
    width = int(getattr(backend, "width", 0) or 0)
    if needs_hidden(args.theta):
        if not width or not hasattr(backend, "hidden_states"):
            print(f"error: --theta {args.theta}: the {args.backend} backend exposes no hidden states",
                  file=sys.stderr)
            backend.close()
            return 2
        backend.hidden_states = True
    label = f"{args.backend}: {args.model or args.model_path or 'SmolLM2-135M-Instruct'}"
    if args.backend == "embedded":  # the mode and the resolved dtype change the answers, so they are recorded
        label += f", {args.llm_decoding} decoding, {backend.dtype}"
        if backend.load_info.get("adapter"):
            label += f", adapter {args.llm_adapter}"
    try:
        m = collect(args.out, backend, cells, args.episodes, sources=args.sources.split(","), kind=args.theta,
                    hidden_width=width, seed=args.seed, time_limit=args.time_limit, backend_label=label,
                    prompt=args.llm_prompt)
    finally:
        backend.close()
    print(json.dumps({"out": args.out, "states": m["states"], "shards": len(m["shards"]),
                      "theta_width": m["theta_width"]}))
    return 0
