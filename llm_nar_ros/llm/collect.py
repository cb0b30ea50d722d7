"""The fusion's training data: the LLM's answers and Theta on MAPF states, with the CBS action as the label.

Two sources of states, as the paper's released code and DAgger-style practice suggest:

- ``cbs`` (teacher forcing): the states of an optimal CBS plan; the LLM answers each of them in one
  session per episode (with its reset mechanism), but the episode follows the plan, not the LLM;
- ``llm``: the LLM's own rollout (its actions, through the environment's rules); each visited state is
  labelled with the first step of a CBS plan from there (unsolved within the budget: the state is kept,
  labelled stay and flagged).

Files: ``DIR/<source>/<cell>/shard-<k>.npz`` (atomic, resumable: existing shards are skipped) with, per
state, ``positions`` int16 (S, N, 2), ``llm_actions`` int8 (S, N), ``valid`` bool (S, N), ``theta`` float16
(S, N, W), ``cbs_actions`` int8 (S, N), ``labelled`` bool (S,), ``instance`` int32 (S,) (the seed; the map
comes from ``generate_instance`` again), ``step`` int16 (S,); and the transcripts of the shard's episodes
beside it as ``shard-<k>.jsonl.gz`` (gzip: the repeated system prompts shrink about tenfold).
``DIR/manifest.json`` lists the shards, the Theta kind and width, and the backend; it is rewritten after every
shard, so the data of an interrupted run is usable as it stands. X_L is not stored: the frozen GNN-NAR
recomputes it from the positions.
"""

from __future__ import annotations

import gzip
import json
import os
import sys
from dataclasses import replace
from pathlib import Path
from typing import Sequence

import numpy as np

from ..core.cbs import CBSOptions, solve_cbs
from ..core.env import MAPFEnv
from ..core.errors import ConfigError
from ..core.instance import cell_name, generate_instance
from ..core.plan import plan_actions
from .local_session import open_session
from .theta import theta, theta_width

SOURCES = ("cbs", "llm")
COLLECT_SEED_BASE = 3_000_000  # not the evaluation's seeds, nor the NAR's expert data


def _cbs_label(instance, positions, time_limit: float):
    res = solve_cbs(replace(instance, starts=tuple(positions)), CBSOptions(time_limit_s=time_limit))
    return (plan_actions(res.paths, 0), True) if res.solved else ([0] * instance.num_agents, False)


def collect_episode(backend, instance, source: str, kind: str, hidden_width: int, time_limit: float,
                    transcript, prompt: str = "auto") -> dict[str, list]:
    """One episode's rows (lists, one entry per state). ``prompt`` as the planner's (``local_session``):
    ``auto`` is the paper's prompt wherever its session fits the model's context, so Theta is what the
    evaluated planner sees on the same cell."""
    rows: dict[str, list] = {k: [] for k in ("positions", "llm_actions", "valid", "theta", "cbs_actions",
                                             "labelled", "step")}
    session = open_session(backend, instance.grid, instance.starts, instance.goals, instance.t_max, prompt=prompt,
                           transcript=transcript, episode=instance.source)
    if source == "cbs":
        plan = solve_cbs(instance, CBSOptions(time_limit_s=time_limit))
        if not plan.solved:
            return rows
        states = [[p[min(t, len(p) - 1)] for p in plan.paths] for t in range(max(len(p) for p in plan.paths) - 1)]
        for t, positions in enumerate(states):
            r = session.step(positions, t)
            _add(rows, positions, r, kind, hidden_width, plan_actions(plan.paths, t), True, t)
    elif source == "llm":
        env = MAPFEnv(instance)
        while not env.done:
            positions = list(env.positions)
            r = session.step(positions, env.t)
            label, ok = _cbs_label(instance, positions, time_limit)
            _add(rows, positions, r, kind, hidden_width, label, ok, env.t)
            env.step(r.actions)
    else:
        raise ConfigError(f"source: unknown {source!r} (known: {', '.join(SOURCES)})")
    return rows


def _add(rows, positions, r, kind, hidden_width, label, labelled, t) -> None:
    rows["positions"].append(positions)
    rows["llm_actions"].append(r.actions)
    rows["valid"].append(r.parse.valid)
    rows["theta"].append(theta(kind, r.parse, r.reply, hidden_width))
    rows["cbs_actions"].append(label)
    rows["labelled"].append(labelled)
    rows["step"].append(t)


def collect(root: str | Path, backend, cells: Sequence[tuple[int, float, int]], episodes: int, *,
            sources: Sequence[str] = SOURCES, kind: str = "onehot", hidden_width: int = 0,
            episodes_per_shard: int = 5, seed: int = COLLECT_SEED_BASE, time_limit: float = 5.0,
            backend_label: str = "", prompt: str = "auto", progress: bool = True) -> dict:
    """Write the missing shards; returns the manifest."""
    from tqdm import tqdm

    root = Path(root)
    width = theta_width(kind, hidden_width)
    _check_resumes_alike(root, kind, width, prompt)
    jobs = []
    for source in sources:
        for ci, (side, ratio, n) in enumerate(cells):
            cell = cell_name(side, ratio, n)
            for k in range(0, episodes, episodes_per_shard):
                out = root / source / cell / f"shard-{k // episodes_per_shard:04d}.npz"
                if not out.exists():
                    seeds = range(seed + 10_000 * ci + k, seed + 10_000 * ci + min(k + episodes_per_shard, episodes))
                    jobs.append((source, cell, side, ratio, n, list(seeds), out))
    if not jobs and (root / "manifest.json").is_file():
        # Nothing to collect changes nothing: the manifest stays what the collecting runs wrote.
        print(f"nothing to collect: every shard is already in {root}; nothing written", file=sys.stderr)
        return json.loads((root / "manifest.json").read_text())
    with tqdm(total=sum(len(j[5]) for j in jobs), desc="collect-llm episodes", disable=not progress) as bar:
        for source, _cell, side, ratio, n, seeds, out in jobs:
            out.parent.mkdir(parents=True, exist_ok=True)
            acc: dict[str, list] = {}
            inst_ids: list[int] = []
            tmp_log = out.with_suffix(".jsonl.gz.tmp")
            with gzip.open(tmp_log, "wt", encoding="utf-8") as log:
                for s in seeds:
                    rows = collect_episode(backend, generate_instance(side, ratio, n, s), source, kind,
                                           hidden_width, time_limit, log, prompt)
                    for key, vals in rows.items():
                        acc.setdefault(key, []).extend(vals)
                    inst_ids += [s] * len(rows["step"])
                    bar.update()
            tmp = out.with_name(out.stem + ".tmp.npz")
            np.savez_compressed(
                tmp, positions=np.asarray(acc.get("positions", []), np.int16).reshape(-1, n, 2),
                llm_actions=np.asarray(acc.get("llm_actions", []), np.int8).reshape(-1, n),
                valid=np.asarray(acc.get("valid", []), bool).reshape(-1, n),
                theta=np.asarray(acc.get("theta", []), np.float16).reshape(-1, n, width),
                cbs_actions=np.asarray(acc.get("cbs_actions", []), np.int8).reshape(-1, n),
                labelled=np.asarray(acc.get("labelled", []), bool), instance=np.asarray(inst_ids, np.int32),
                step=np.asarray(acc.get("step", []), np.int16))
            os.replace(tmp_log, out.with_suffix(".jsonl.gz"))
            os.replace(tmp, out)  # last: a shard file exists only with its transcript
            write_manifest(root, kind, width, backend_label, seed, episodes, prompt)
    return write_manifest(root, kind, width, backend_label, seed, episodes, prompt)


def _check_resumes_alike(root: Path, kind: str, width: int, prompt: str) -> None:
    """A resumed directory must get shards of the same Theta and prompt, or the fusion would train on a mix."""
    path = root / "manifest.json"
    if not path.is_file():
        return
    old = json.loads(path.read_text())
    for field, value in (("theta_kind", kind), ("theta_width", width), ("prompt", prompt)):
        if field in old and old[field] != value:  # manifests before the prompt was recorded have none
            raise ConfigError(f"{path}: {field} is {old[field]!r}, this run's is {value!r}; collect into another "
                              f"directory")


def write_manifest(root: Path, kind: str, width: int, backend_label: str, seed: int, episodes: int,
                   prompt: str = "auto") -> dict:
    """List every complete shard under ``root`` in ``root/manifest.json`` (atomically); return it."""
    shards = []
    for path in sorted(root.glob("*/*/shard-*.npz")):
        if ".tmp" in path.name:
            continue
        with np.load(path) as z:
            shards.append({"file": str(path.relative_to(root)), "source": path.parts[-3], "cell": path.parts[-2],
                           "states": int(len(z["step"])), "valid_rate": float(z["valid"].mean()) if z["valid"].size
                           else None})
    manifest = {"theta_kind": kind, "theta_width": width, "backend": backend_label, "prompt": prompt, "seed": seed,
                "episodes_per_cell": episodes, "shards": shards, "states": sum(s["states"] for s in shards)}
    tmp = root / "manifest.json.tmp"
    tmp.write_text(json.dumps(manifest, indent=1))
    os.replace(tmp, root / "manifest.json")
    return manifest
