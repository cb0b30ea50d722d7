"""The ``llm-nar`` command line: one entry point for solving, data, training and evaluation.

    llm-nar solve --map F.map --scen F.scen --agents N [--planner cbs] [--time-limit S] --json
    llm-nar solve --random SIDE --obstacles RATIO --agents N --seed S [--plot paths.png]
    llm-nar solve --random 20 --agents 10 --planner nar [--checkpoint PT] [--acting shielded] --json
    llm-nar evaluate --planner nar|expert [--episodes 50] [--cells paper|large|all] [--out DIR | --record]
    llm-nar lifelong (--problem LORR.json | --map FILE --agents N) --planner P --steps T --seed S [--json]
    llm-nar policy-server --planner pibt --seed 0    # a lifelong planner over JSON lines (bench/pogema/judge.py)

Each subcommand lives in ``commands/``; here the parser is assembled and errors are reported. Bad input (a
malformed map or scenario, an ill-posed instance) prints ``error: ...`` and exits with 2.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from .commands.collect_llm import add_collect
from .commands.evaluate import add_evaluate
from .commands.lifelong import add_lifelong
from .commands.make_params import add_make_params
from .commands.nar import add_aggregate, add_gen_data, add_train_nar
from .commands.policy_server import add_policy_server
from .commands.replay import add_replay
from .commands.report import add_report
from .commands.solve import add_solve
from .commands.train_fusion import add_train_fusion
from .commands.train_llm import add_train_llm
from .core.errors import LlmNarError


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="llm-nar", description="LLM-NAR multi-agent path finding tools")
    sub = ap.add_subparsers(dest="command", required=True)
    # The order of `llm-nar --help`.
    for add in (add_solve, add_make_params, add_replay, add_gen_data, add_train_nar, add_aggregate, add_evaluate,
                add_report, add_collect, add_train_fusion, add_train_llm, add_lifelong, add_policy_server):
        add(sub)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except LlmNarError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # The long commands write as they go (an episode, a shard at a time): say where, no traceback.
        resume = (f"; resume with the same command and --out {args.out}"
                  if args.command in ("evaluate", "collect-llm") and getattr(args, "out", None) else "")
        print(f"interrupted: llm-nar {args.command} stopped; what it wrote so far is kept{resume}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
