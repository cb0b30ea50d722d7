"""Data aggregation in lifelong operation: label the lifelong GNN-NAR's own states with CBS.

``nar.aggregate`` labels the states the policy visits on one-shot instances. In lifelong operation (POGEMA's
``on_target: restart``) the fleet never settles: goals change whenever one is reached, robots are always in
each other's way, and the shielded planner's jam rescue (windowed LaCAM) takes over now and then. Those are
states the one-shot CBS data never shows. Here the lifelong planner, exactly as deployed
(``planners.lifelong.make_lifelong_planner("nar")``), runs on generated training maps of the benchmark's
kinds, random maps of POGEMA-like density and seeded mazes (never the benchmark's own maps); every
``every``-th step from ``warmup`` on, CBS solves the state from the current cells to the current goals (made
pairwise distinct by ``planners.lifelong.distinct_goals``, the windowed planners' rule) and the first
``plan_steps`` states of that optimal plan, each with its CBS actions, become samples (the first is the state
the policy visited; the next few are where CBS would take the fleet from there, bought by the same search).

Shards have the format of ``nar.data`` (``write_shard``; manifest with ``features`` and ``shards``), so
``llm-nar train-nar --data data/nar,data/nar-lifelong`` trains on both. One shard per (map kind, fleet size,
block of episodes), written atomically: an interrupted run resumes.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ..core.cbs import CBSOptions, solve_cbs
from ..core.distance_cache import DistanceCache, GoalDistanceView
from ..core.grid import GridMap
from ..core.instance import MAPFInstance, random_grid
from ..core.lifelong_env import LifelongEnv
from ..core.plan import plan_actions
from ..core.task_source import RestartGoals
from ..nar.data import NarDataError, encode_fov, shard_info, write_shard
from ..nar.features import state_features

LIFELONG_SEED_BASE = 4_000_000  # apart from the expert data (1e6), DAgger (2e6), the LLM data (3e6), evaluation (0..)
MAP_KINDS = ("random", "maze")
RANDOM_SIDES = (17, 21)          # POGEMA's validation maps are 17..21 cells a side
RANDOM_DENSITY = (0.1, 0.3)      # their obstacle shares


def maze_grid(side: int, rng: np.random.Generator, loops: float = 0.35, name: str = "") -> GridMap:
    """A seeded maze of one-cell corridors with loops, like POGEMA's ``mazes`` maps: a depth-first maze on the
    odd lattice of a ``side`` x ``side`` map (``side`` odd, no outer wall: the border row and column are
    corridor cells), then a share ``loops`` of the remaining inner walls knocked out so corridors meet."""
    if side < 5 or side % 2 == 0:
        raise ValueError(f"maze side must be odd and >= 5, got {side}")
    k = (side + 1) // 2                        # lattice cells per row: corridors at even coordinates
    blocked = np.ones((side, side), dtype=bool)
    blocked[::2, ::2] = False
    seen = np.zeros((k, k), dtype=bool)
    stack = [(int(rng.integers(k)), int(rng.integers(k)))]
    seen[stack[0][1], stack[0][0]] = True
    while stack:
        x, y = stack[-1]
        nxt = [(x + dx, y + dy) for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1))
               if 0 <= x + dx < k and 0 <= y + dy < k and not seen[y + dy, x + dx]]
        if not nxt:
            stack.pop()
            continue
        nx, ny = nxt[int(rng.integers(len(nxt)))]
        seen[ny, nx] = True
        blocked[y + ny, x + nx] = False        # the wall between (2x, 2y) and (2nx, 2ny)
        stack.append((nx, ny))
    walls = [(r, c) for r in range(side) for c in range(side)
             if blocked[r, c] and (r % 2) != (c % 2)]   # walls between two lattice cells (not the pillars)
    for i in rng.permutation(len(walls))[:int(round(loops * len(walls)))]:
        blocked[walls[i]] = False
    return GridMap(blocked, name=name)


def training_map(kind: str, seed: int) -> GridMap:
    """A seeded training map of one of ``MAP_KINDS``; sides and densities drawn in POGEMA's ranges."""
    rng = np.random.default_rng(seed)
    side = int(rng.integers(RANDOM_SIDES[0] // 2, RANDOM_SIDES[1] // 2 + 1)) * 2 + 1   # odd: 17, 19 or 21
    if kind == "random":
        ratio = float(rng.uniform(*RANDOM_DENSITY))
        return random_grid(side, ratio, rng, name=f"ll-random-{side}-{int(round(100 * ratio))}-seed{seed}")
    if kind == "maze":
        return maze_grid(side, rng, loops=float(rng.uniform(0.2, 0.5)), name=f"ll-maze-{side}-seed{seed}")
    raise ValueError(f"map kind {kind!r} unknown (known: {', '.join(MAP_KINDS)})")


def episode_starts(grid: GridMap, agents: int, rng: np.random.Generator) -> list:
    """Distinct free start cells in the map's largest connected part (so every robot can meet every other)."""
    label = grid.components()
    biggest = int(np.argmax(np.bincount(label[label >= 0])))
    cells = [c for c in grid.free_cells() if label[c[1], c[0]] == biggest]
    if agents > len(cells):
        raise ValueError(f"{grid.name}: {agents} robots but only {len(cells)} free connected cells")
    return [cells[i] for i in rng.choice(len(cells), size=agents, replace=False)]


@dataclass(frozen=True)
class LifelongCell:
    kind: str
    agents: int

    def __post_init__(self) -> None:
        if self.kind not in MAP_KINDS:
            raise ValueError(f"map kind {self.kind!r} unknown (known: {', '.join(MAP_KINDS)})")

    @property
    def name(self) -> str:
        return f"lifelong-{self.kind}-{self.agents}a"


def cell_seed(cell: LifelongCell, base: int = LIFELONG_SEED_BASE) -> int:
    """First episode seed of a cell: its own range of 1000 by kind and fleet size, whatever cells a run lists."""
    if not 1 <= cell.agents < 100:
        raise ValueError(f"lifelong data: 1..99 robots per cell, got {cell.agents}")
    return base + 100_000 * MAP_KINDS.index(cell.kind) + 1_000 * cell.agents


def lifelong_cells(agents: Sequence[int] = (8, 16, 24, 32), kinds: Sequence[str] = MAP_KINDS) -> list[LifelongCell]:
    return [LifelongCell(k, n) for k in kinds for n in agents]


def label_episode(planner, grid: GridMap, agents: int, seed: int, spec, *, steps: int, every: int, warmup: int,
                  per_episode: int, plan_steps: int, time_limit: float) -> tuple[dict, dict]:
    """Run one lifelong episode with ``planner`` and label its states; (arrays, counts)."""
    rng = np.random.default_rng(seed)
    starts = episode_starts(grid, agents, rng)
    env = LifelongEnv(grid, starts, RestartGoals(grid, agents, seed=seed))
    planner.reset(grid, starts)
    from ..planners.lifelong import distinct_goals

    cache = DistanceCache(grid)
    out = {"fov": [], "adj": [], "actions": [], "instance": [], "step": []}
    visited = labelled = 0
    for t in range(steps):
        positions, goals = list(env.positions), env.goals()
        if t >= warmup and (t - warmup) % every == 0 and visited < per_episode:
            visited += 1
            targets, _ = distinct_goals(grid, positions, goals)
            res = solve_cbs(MAPFInstance(grid, tuple(positions), tuple(targets), source=grid.name),
                            CBSOptions(time_limit_s=time_limit))
            if res.solved:
                labelled += 1
                view = GoalDistanceView(cache, targets)
                makespan = max(len(p) for p in res.paths) - 1
                for k in range(min(plan_steps, max(makespan, 1))):
                    cells = [p[min(k, len(p) - 1)] for p in res.paths]
                    fov, adj = state_features(grid, cells, targets, spec, view)
                    out["fov"].append(encode_fov(fov, spec))
                    out["adj"].append(adj.astype(np.uint8))
                    out["actions"].append(plan_actions(res.paths, k))
                    out["instance"].append(seed)
                    out["step"].append(t + k)
        env.step(planner.act(positions, goals, t))
    return out, {"visited": visited, "labelled": labelled, "tasks_finished": env.counters.tasks_finished}


def aggregate_lifelong(root: str | Path, cells: Sequence[LifelongCell], episodes: int, checkpoint: str | Path, *,
                       steps: int = 128, every: int = 8, warmup: int = 8, per_episode: int = 12,
                       plan_steps: int = 4, time_limit: float = 1.0, seed: int = LIFELONG_SEED_BASE,
                       episodes_per_shard: int = 10, progress: bool = True, log=None) -> dict:
    """Write (or complete) lifelong shards under ``root`` (one process); returns the manifest.

    Episode ``e`` of a cell uses seed ``cell_seed(cell, seed) + e`` for its map, starts and goals."""
    from tqdm import tqdm

    from ..planners.lifelong import make_lifelong_planner
    from ..nar.checkpoint import load_checkpoint

    model, _ = load_checkpoint(checkpoint)
    spec = model.cfg.features
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    manifest_path = root / "manifest.json"
    if manifest_path.exists():
        try:
            old = json.loads(manifest_path.read_text())
        except ValueError as exc:
            raise NarDataError(f"{manifest_path}: not a data manifest ({exc}); use another directory") from None
        if not isinstance(old, dict) or old.get("features") != asdict(spec):
            raise NarDataError(f"{root}: holds data of another feature spec; use another directory")
    if episodes > 1_000:
        raise ValueError(f"at most 1000 episodes per cell (each cell has its own seed range), got {episodes}")
    jobs = []
    for cell in cells:
        base = cell_seed(cell, seed)
        for k in range(0, episodes, episodes_per_shard):
            out = root / cell.name / f"shard-{k // episodes_per_shard:04d}.npz"
            if not out.exists():
                jobs.append((cell, list(range(base + k, base + min(k + episodes_per_shard, episodes))), out))
    counts = {"visited": 0, "labelled": 0, "tasks_finished": 0}
    planner = None
    with tqdm(total=len(jobs), desc="lifelong shards", unit="shard", disable=not progress) as bar:
        for cell, seeds, out in jobs:
            parts = {"fov": [], "adj": [], "actions": [], "instance": [], "step": []}
            for s in seeds:
                planner = make_lifelong_planner("nar", checkpoint=str(checkpoint), seed=s)
                arrays, c = label_episode(planner, training_map(cell.kind, s), cell.agents, s, spec, steps=steps,
                                          every=every, warmup=warmup, per_episode=per_episode,
                                          plan_steps=plan_steps, time_limit=time_limit)
                for key in parts:
                    parts[key] += arrays[key]
                for key in counts:
                    counts[key] += c[key]
            write_shard(out, cell.agents, spec, parts["fov"], parts["adj"], parts["actions"], parts["instance"],
                        parts["step"])
            bar.set_postfix(labelled=counts["labelled"], visited=counts["visited"])
            bar.update()
            if log:
                log(f"{out}: {len(parts['actions'])} states")
    shards = []   # every shard under root, so runs of other cells into the same directory add up
    for path in sorted(root.glob("lifelong-*/shard-*.npz")):
        if ".tmp" not in path.name:
            shards.append({"cell": path.parent.name, "file": str(path.relative_to(root)), **shard_info(path)})
    manifest = {"features": asdict(spec), "seed": seed, "episodes_per_cell": episodes, "policy": str(checkpoint),
                "mode": "lifelong", "steps": steps, "every": every, "warmup": warmup, "per_episode": per_episode,
                "plan_steps": plan_steps, "time_limit_s": time_limit,
                "states": sum(s["states"] for s in shards), "shards": shards,
                **{f"{k}_this_run": v for k, v in counts.items()}}
    tmp = manifest_path.with_suffix(".tmp")
    tmp.write_text(json.dumps(manifest, indent=1))
    tmp.replace(manifest_path)
    return manifest
