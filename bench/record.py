"""Where a benchmark writes: measuring and recording are apart.

By default a script writes into a fresh ``out/bench/<script>/<time>/``; ``--record`` writes into
``bench/results/``, the committed record that docs/RESULTS.md is rendered from; an ``--out`` inside the record
without ``--record`` is refused. So re-running a benchmark to look at the figures never rewrites the record.

    from record import add_out_arguments, out_path     # bench/ is on sys.path for the scripts here
    add_out_arguments(ap, "llm-backend.md")
    path = out_path(args, "llm-backend.md")
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "bench" / "results"


def add_out_arguments(ap: argparse.ArgumentParser, name: str) -> None:
    ap.add_argument("--out", type=Path, default=None, help=f"file to write (default: {name} in a fresh "
                    "out/bench/<script>/<time>/, or in bench/results/ with --record)")
    ap.add_argument("--record", action="store_true", help="write into the record, bench/results/ (what "
                    "docs/RESULTS.md is rendered from)")


def inside_record(path: Path) -> bool:
    p = Path(path).resolve()
    return p == RECORD or RECORD in p.parents


def out_path(args: argparse.Namespace, name: str, *, script: str | None = None) -> Path:
    """``args.out`` as given (checked against the record), else ``name`` in the record (--record) or in a
    fresh run directory; the parent directory exists on return. Exits 2 on an --out in the record without
    --record."""
    if args.out is not None:
        if inside_record(args.out) and not args.record:
            print(f"error: --out {args.out}: bench/results/ is the record; add --record to write into it",
                  file=sys.stderr)
            sys.exit(2)
        path = Path(args.out)
    elif args.record:
        path = RECORD / name
    else:
        sys.path.insert(0, str(ROOT))
        from llm_nar_ros.core.run_dir import fresh_run_dir

        stem = script or Path(sys.argv[0]).stem
        path = Path(fresh_run_dir(str(ROOT / "out" / "bench" / stem))) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    print(f"writing {path.resolve().relative_to(ROOT) if path.resolve().is_relative_to(ROOT) else path}"
          + ("" if args.record else " (the record bench/results/ only with --record)"), file=sys.stderr)
    return path
