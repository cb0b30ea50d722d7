"""Data aggregation (DAgger, Ross et al. 2011) for the GNN-NAR: label the policy's own states with CBS.

Imitation data holds only states on optimal plans; a trained policy drifts off them and has never seen
how to recover. Here the current policy (as deployed: its acting mode, the environment's rules) is rolled
out on fresh training instances; every ``every``-th state it visits where some agent is not yet home is
solved with CBS from the current cells, and the first step of that optimal plan becomes the label of
each agent (at most ``per_episode`` states per episode, so jammed episodes of big fleets do not
dominate the CBS budget). Shards use the format of ``data`` (same manifest keys), so training reads both directories.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Sequence

import numpy as np

from ..core.cbs import CBSOptions, solve_cbs
from ..core.env import MAPFEnv
from ..core.instance import generate_instance
from ..core.plan import plan_actions
from .data import DataCell, encode_fov, shard_info, shard_path, write_shard
from .features import state_features

DAGGER_SEED_BASE = 2_000_000  # fresh training instances: not the expert data's, not the evaluation's


def _job(job: tuple) -> dict:
    cell, seeds, checkpoint, acting, every, per_episode, time_limit, out = job
    import torch

    torch.set_num_threads(1)
    from .planner import NarPlanner

    planner = NarPlanner(checkpoint, acting=acting, threads=1)
    spec = planner.spec
    fovs, adjs, acts, inst_ids, steps = [], [], [], [], []
    visited = labelled = 0
    for seed in seeds:
        inst = generate_instance(cell.side, cell.ratio, cell.agents, seed)
        env = MAPFEnv(inst)
        planner.seed = seed  # a sampled policy draws differently per instance, reproducibly
        planner.reset(inst)
        taken = 0
        while not env.done:
            positions = env.positions
            if env.t % every == 0 and positions != inst.goals and taken < per_episode:
                taken += 1
                visited += 1
                res = solve_cbs(replace(inst, starts=positions), CBSOptions(time_limit_s=time_limit))
                if res.solved:
                    labelled += 1
                    fov, adj = state_features(inst.grid, positions, inst.goals, spec, planner.dist)
                    fovs.append(encode_fov(fov, spec))
                    adjs.append(adj.astype(np.uint8))
                    acts.append(plan_actions(res.paths, 0))
                    inst_ids.append(seed)
                    steps.append(env.t)
            env.step(planner.act(positions, env.t))
    write_shard(out, cell.agents, spec, fovs, adjs, acts, inst_ids, steps)
    return {"visited": visited, "labelled": labelled}


def aggregate(root: str | Path, cells: Sequence[DataCell], instances: int, checkpoint: str | Path,
              acting: str = "shielded", *, every: int = 2, per_episode: int = 8, seed: int = DAGGER_SEED_BASE,
              instances_per_shard: int = 20, time_limit: float = 2.0, workers: int | None = None,
              progress: bool = True) -> dict:
    """Write (or complete) aggregation shards under ``root``; returns the manifest."""
    from tqdm import tqdm

    from .checkpoint import load_checkpoint

    model, _ = load_checkpoint(checkpoint)
    spec = model.cfg.features
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    jobs = []
    for ci, cell in enumerate(cells):
        base = seed + 10_000 * ci
        for k in range(0, instances, instances_per_shard):
            out = shard_path(root, cell, k // instances_per_shard)
            if not out.exists():
                seeds = list(range(base + k, base + min(k + instances_per_shard, instances)))
                jobs.append((cell, seeds, str(checkpoint), acting, every, per_episode, time_limit, str(out)))
    jobs.sort(key=lambda j: -j[0].agents * j[0].side)
    visited = labelled = 0
    with tqdm(total=len(jobs), desc="aggregate shards", unit="shard", disable=not progress) as bar:
        with get_context("spawn").Pool(workers or os.cpu_count() or 1) as pool:
            for r in pool.imap_unordered(_job, jobs):
                visited += r["visited"]
                labelled += r["labelled"]
                bar.set_postfix(states=labelled)
                bar.update()
    shards = []
    for cell in cells:
        for path in sorted((root / cell.name).glob("shard-*.npz")):
            if ".tmp" not in path.name:
                shards.append({"cell": cell.name, "side": cell.side, "ratio": cell.ratio, "agents": cell.agents,
                               "file": str(path.relative_to(root)), **shard_info(path)})
    manifest = {"features": asdict(spec), "seed": seed, "instances_per_cell": instances, "policy": str(checkpoint),
                "acting": acting, "every": every, "per_episode": per_episode,
                "states": sum(s["states"] for s in shards), "shards": shards,
                "visited_this_run": visited, "labelled_this_run": labelled}
    (root / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return manifest
