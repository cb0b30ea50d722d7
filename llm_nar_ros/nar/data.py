"""Expert data for the GNN-NAR: CBS solutions of seeded instances, one sample per state and step.

A *cell* is a setting (side, obstacle ratio, agents). For every instance of a cell, CBS (deterministic
tie-breaking: the same instance always gives the same plan) is solved once and the plan replayed; at each
step t < makespan the state is recorded: every agent's field of view, the agent graph and the CBS action.
Unsolved instances (budget) are skipped and counted.

Files: ``DIR/<cell>/shard-<k>.npz`` holding ``instances_per_shard`` instances each, written atomically, so an
interrupted run resumes where it stopped; ``DIR/manifest.json`` lists every shard with its counts and the
feature spec. Arrays in a shard (S states, N agents):

    fov      int8  (S, N, C, F, F)  binary channels as 0/1; cost-to-go multiplied by (r + 1) (whole steps)
    adj      uint8 (S, N, N)
    actions  int8  (S, N)           CBS action per agent (core.grid.ACTIONS order)
    instance int32 (S,)             seed of the instance the state came from
    step     int16 (S,)
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from ..core.cbs import CBSOptions, solve_cbs
from ..core.errors import LlmNarError
from ..core.grid import Cell
from ..core.instance import PAPER_AGENTS, PAPER_MAPS, MAPFInstance, cell_name, generate_instance
from ..core.plan import plan_actions
from .features import FeatureSpec, GoalDistances, state_features

TRAIN_SEED_BASE = 1_000_000  # training instances never share a seed with the evaluation's 0, 1, 2, ...


class NarDataError(LlmNarError, ValueError):
    """A missing, malformed or mismatched expert-data directory; the message names the directory or file.

    A ValueError too, as these errors were before the package had its own family.
    """


@dataclass(frozen=True)
class DataCell:
    side: int
    ratio: float
    agents: int

    @property
    def name(self) -> str:
        return cell_name(self.side, self.ratio, self.agents)


def paper_cells(extra: bool = True) -> list[DataCell]:
    """The paper's 30 cells, plus (``extra``) larger ones for generalisation to bigger fleets and maps."""
    cells = [DataCell(s, r, n) for s, r in PAPER_MAPS for n in PAPER_AGENTS]
    if extra:
        cells += [DataCell(16, 0.1, 24), DataCell(24, 0.1, 32), DataCell(32, 0.1, 32)]
    return cells


def encode_fov(fov: np.ndarray, spec: FeatureSpec) -> np.ndarray:
    out = fov.copy()
    if spec.cost_to_go:
        out[..., 3, :, :] *= spec.fov // 2 + 1  # channel 3 of (..., C, F, F)
    return np.rint(out).astype(np.int8)


def decode_fov(fov: np.ndarray, spec: FeatureSpec) -> np.ndarray:
    out = fov.astype(np.float32)
    if spec.cost_to_go:
        out[..., 3, :, :] /= spec.fov // 2 + 1
    return out


def expert_samples(instance: MAPFInstance, paths: Sequence[Sequence[Cell]], spec: FeatureSpec
                   ) -> Iterator[tuple[int, np.ndarray, np.ndarray, list[int]]]:
    """(step, fov, adjacency, CBS actions) for every step of a conflict-free plan before the makespan."""
    dist = GoalDistances(instance.grid, instance.goals)
    makespan = max(len(p) for p in paths) - 1
    for t in range(makespan):
        positions = [p[min(t, len(p) - 1)] for p in paths]
        fov, adj = state_features(instance.grid, positions, instance.goals, spec, dist)
        yield t, fov, adj, plan_actions(paths, t)


def _shard_job(job: tuple) -> dict:
    cell, seeds, spec, time_limit, out = job
    fovs, adjs, acts, inst_ids, steps = [], [], [], [], []
    unsolved = 0
    for seed in seeds:
        inst = generate_instance(cell.side, cell.ratio, cell.agents, seed)
        res = solve_cbs(inst, CBSOptions(time_limit_s=time_limit))
        if not res.solved:
            unsolved += 1
            continue
        for t, fov, adj, a in expert_samples(inst, res.paths, spec):
            fovs.append(encode_fov(fov, spec))
            adjs.append(adj.astype(np.uint8))
            acts.append(a)
            inst_ids.append(seed)
            steps.append(t)
    write_shard(out, cell.agents, spec, fovs, adjs, acts, inst_ids, steps)
    return {"cell": cell.name, "file": str(out), "seeds": [int(seeds[0]), int(seeds[-1])],
            "states": int(len(acts)), "unsolved": unsolved}


def write_shard(out: str | Path, agents: int, spec: FeatureSpec, fovs: list, adjs: list, acts: list,
                inst_ids: list, steps: list) -> Path:
    """Write one shard atomically (a temporary name, then a rename): a killed run never leaves half a shard."""
    n, c, f = agents, spec.channels, spec.fov
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".tmp.npz")
    np.savez_compressed(tmp, fov=np.asarray(fovs, np.int8).reshape(-1, n, c, f, f),
                        adj=np.asarray(adjs, np.uint8).reshape(-1, n, n),
                        actions=np.asarray(acts, np.int8).reshape(-1, n),
                        instance=np.asarray(inst_ids, np.int32), step=np.asarray(steps, np.int16))
    os.replace(tmp, out)
    return out


def shard_path(root: Path, cell: DataCell, k: int) -> Path:
    return root / cell.name / f"shard-{k:04d}.npz"


def shard_info(path: Path) -> dict:
    with np.load(path) as z:
        inst = z["instance"]
        return {"states": int(len(z["actions"])), "instances": int(len(np.unique(inst)))}


def generate(root: str | Path, cells: Sequence[DataCell], instances: int, spec: FeatureSpec, *,
             seed: int = TRAIN_SEED_BASE, instances_per_shard: int = 20, time_limit: float = 5.0,
             workers: int | None = None, progress: bool = True) -> dict:
    """Write (or complete) the shards of every cell; returns the manifest."""
    from tqdm import tqdm

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    manifest_path = root / "manifest.json"
    spec_d = asdict(spec)
    if manifest_path.exists():
        try:
            old = json.loads(manifest_path.read_text())
            if not isinstance(old, dict):
                raise ValueError("not a JSON object")
        except ValueError as exc:
            raise NarDataError(f"{manifest_path}: not an expert-data manifest ({exc}); "
                               "use another directory") from None
        if old.get("features") != spec_d:
            raise NarDataError(f"{root}: holds data of another feature spec {old.get('features')}; "
                               f"use another directory for {spec_d}")
    jobs, skipped = [], 0
    for ci, cell in enumerate(cells):
        base = seed + 10_000 * ci  # each cell its own seed range
        for k in range(0, instances, instances_per_shard):
            seeds = list(range(base + k, base + min(k + instances_per_shard, instances)))
            out = shard_path(root, cell, k // instances_per_shard)
            if out.exists():
                skipped += 1
                continue
            jobs.append((cell, seeds, spec, time_limit, str(out)))
    workers = workers or max(1, os.cpu_count() or 1)
    # Largest cells first so that the slow tail runs while small shards keep the other core busy.
    jobs.sort(key=lambda j: -j[0].agents * j[0].side)
    unsolved = 0
    with tqdm(total=len(jobs), desc="gen-data shards", unit="shard", disable=not progress) as bar:
        if workers == 1:
            results = map(_shard_job, jobs)
            for r in results:
                unsolved += r["unsolved"]
                bar.update()
        else:
            with get_context("spawn").Pool(workers) as pool:
                for r in pool.imap_unordered(_shard_job, jobs):
                    unsolved += r["unsolved"]
                    bar.set_postfix(unsolved=unsolved)
                    bar.update()
    shards = []
    for cell in cells:
        for path in sorted((root / cell.name).glob("shard-*.npz")):
            if ".tmp" in path.name:
                continue
            info = shard_info(path)
            shards.append({"cell": cell.name, "side": cell.side, "ratio": cell.ratio, "agents": cell.agents,
                           "file": str(path.relative_to(root)), **info})
    manifest = {"features": spec_d, "seed": seed, "instances_per_cell": instances,
                "states": sum(s["states"] for s in shards), "shards": shards,
                "resumed_shards": skipped, "unsolved_this_run": unsolved}
    tmp = manifest_path.with_suffix(".tmp")
    tmp.write_text(json.dumps(manifest, indent=1))
    tmp.replace(manifest_path)
    return manifest


def read_manifest(root: str | Path) -> tuple[dict, FeatureSpec]:
    """The manifest of a data directory and its feature spec; ``NarDataError`` naming the file if either is bad."""
    path = Path(root) / "manifest.json"
    if not path.is_file():
        raise NarDataError(f"{path}: no expert data (run `llm-nar gen-data --out {root}` first)")
    try:
        manifest = json.loads(path.read_text())
        spec = FeatureSpec(**manifest["features"])
        shards = manifest["shards"]
        if not isinstance(shards, list) or not all(isinstance(x, dict) and {"cell", "file"} <= x.keys()
                                                   for x in shards):
            raise TypeError("'shards' is not a list of {'cell': ..., 'file': ...}")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        detail = f"no field {exc}" if isinstance(exc, KeyError) else f"{type(exc).__name__}: {exc}"
        raise NarDataError(f"{path}: not an expert-data manifest ({detail})") from None
    return manifest, spec


def load_shards(root: str | Path, cells: Sequence[str] | None = None) -> tuple[dict, list[dict]]:
    """(manifest, [arrays of one shard, ...]) — arrays decoded to float32 fov."""
    root = Path(root)
    manifest, spec = read_manifest(root)
    out = []
    for s in manifest["shards"]:
        if cells is not None and s["cell"] not in cells:
            continue
        try:
            with np.load(root / s["file"]) as z:
                d = {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise NarDataError(f"{root / s['file']}: unreadable shard ({type(exc).__name__}: {exc}); "
                               "delete it and rerun the command that wrote it") from None
        d["cell"] = s["cell"]
        d["spec"] = spec
        out.append(d)
    return manifest, out
