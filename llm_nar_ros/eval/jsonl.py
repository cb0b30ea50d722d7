"""The one reader of JSON-lines files (``.jsonl``, ``.jsonl.gz``): the results files of ``llm-nar evaluate``
and of the bench scripts, read without changing them."""

from __future__ import annotations

import gzip
import json
from pathlib import Path


def read_json_lines(path: str | Path) -> tuple[list[dict], int]:
    """The JSON objects of a ``.jsonl`` or ``.jsonl.gz`` file, in file order, and how many non-blank lines
    were not one (unparsable, or JSON but not an object).

    Read only, and a bad line is skipped, not raised: a file that a running evaluation is still appending to
    ends in a torn line, and the caller decides what that means (``evaluate.load_results`` rewrites the file
    without it, the report counts it)."""
    path = Path(path)
    opener = gzip.open if path.name.endswith(".gz") else open
    good, bad = [], 0
    with opener(path, "rt") as f:
        for line in f:
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except ValueError:
                bad += 1
                continue
            if isinstance(rec, dict):
                good.append(rec)
            else:
                bad += 1
    return good, bad
