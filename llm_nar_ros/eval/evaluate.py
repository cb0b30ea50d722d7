"""The evaluation of a planner on the paper's 30 cells (and larger ones), compared with the paper's tables.

One episode per (cell, seed), seeds 0..E-1 (evaluation seeds; training data starts at 1000000). Each
episode's result is one JSON line appended to ``OUT/<name>.jsonl`` as soon as it ends, so an interrupted
run resumes where it stopped: episodes already in the file are skipped. A line records the planner's
configuration (planner, acting mode, checkpoint hash, CBS budget); resuming with another configuration is
refused instead of mixing results. From all lines of the file the run then writes ``OUT/<name>.md`` (one
row per cell, our numbers against the paper's LLM-NAR row), ``OUT/<name>.png`` (curves per map) and
``OUT/<name>-trajectory.png`` (the executed paths of one 16-agent episode).

Cells: ``paper`` = the paper's six maps x (2, 4, 8, 10, 16) agents, instances from
``generate_instance(side, ratio, agents, seed)``; ``large`` = the MovingAI map random-32-32-10 with 64 and
128 agents, starts and goals from ``random_instance(map, agents, default_rng(seed))``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from ..core.errors import LlmNarError
from ..core.instance import (PAPER_AGENTS, PAPER_MAPS, MAPFInstance, cell_name, generate_instance,
                             random_instance)
from ..core.movingai import read_map
from .episodes import paths_of, run_episode
from .execution import DEFAULT_WINDOW, make_delays, run_execution_episode
from .formats import mark, num, pct
from .jsonl import read_json_lines
from .paper import paper_average_step, paper_success_rate

MAPS_DIR = Path(__file__).resolve().parent / "maps"
LARGE_MAP = MAPS_DIR / "random-32-32-10.map"
LARGE_AGENTS = (64, 128)
# The scale suite: MovingAI maps (copied from the benchmark into the package) with large fleets.
SCALE_MAPS = ("random-32-32-10", "warehouse-10-20-10-2-1", "maze-32-32-2")
SCALE_AGENTS = (32, 64, 128, 256)
# Fleet cells: 512 and 1,000 robots on the larger maps (room-32-32-4 has 682 free cells: 512 only).
FLEET_CELLS = (("random-64-64-10", 512), ("random-64-64-10", 1000), ("den312d", 512), ("den312d", 1000),
               ("room-32-32-4", 512))
CELL_SETS = ("paper", "large", "scale", "fleet", "all")
EVAL_PLANNERS = ("nar", "expert", "pibt", "llm", "llm_nar", "lacam", "lacam_nar")
# --horizon: "paper" is T_max = 3 x side; "instance" is core.instance.MAPFInstance.horizon (4 x the longest
# shortest path, at least 3 x side); "auto" is paper on the paper's cells and instance on the MovingAI cells.
HORIZONS = ("auto", "paper", "instance")
TRAJECTORY_AGENTS = 16


class EvalError(LlmNarError):
    """An evaluation that cannot run as asked (unknown cells, a results file of another configuration)."""


@dataclass(frozen=True)
class EvalCell:
    side: int
    ratio: float
    agents: int
    map_file: str = ""  # a MovingAI map (the large cells); empty for the paper's generated maps

    @property
    def map_name(self) -> str:
        return Path(self.map_file).stem if self.map_file else ""

    @property
    def name(self) -> str:
        if self.map_file:
            return f"{self.map_name}-{self.agents}a"
        return cell_name(self.side, self.ratio, self.agents)

    @property
    def map_label(self) -> str:
        if self.map_file:
            return self.map_name
        return f"{self.side}x{self.side} " + ("empty" if self.ratio == 0 else f"{round(self.ratio * 100)}% obst.")

    def instance(self, seed: int) -> MAPFInstance:
        if not self.map_file:
            return generate_instance(self.side, self.ratio, self.agents, seed)
        grid = read_map(self.map_file)
        return random_instance(grid, self.agents, np.random.default_rng(seed),
                               source=f"{self.map_name}-{self.agents}a-seed{seed}")

    def paper(self) -> tuple[Optional[float], Optional[float]]:
        """The paper's LLM-NAR (success rate, average step); (None, None) for a cell it does not report."""
        if self.map_file:
            return None, None
        return (paper_success_rate(self.side, self.ratio, self.agents),
                paper_average_step(self.side, self.ratio, self.agents))


def paper_cells() -> list[EvalCell]:
    return [EvalCell(s, r, n) for s, r in PAPER_MAPS for n in PAPER_AGENTS]


def large_cells() -> list[EvalCell]:
    return [EvalCell(32, 0.1, n, str(LARGE_MAP)) for n in LARGE_AGENTS]


def scale_cells() -> list[EvalCell]:
    """SCALE_MAPS x SCALE_AGENTS; ``side`` is the map's longer side (T_max = 3 x side), ``ratio`` its blocked share."""
    return [_map_cell(name, n) for name in SCALE_MAPS for n in SCALE_AGENTS]


def _map_cell(name: str, agents: int) -> EvalCell:
    """A packaged MovingAI map with ``agents`` robots; ``side`` is the longer side, ``ratio`` the blocked share."""
    path = MAPS_DIR / f"{name}.map"
    grid = read_map(path)
    blocked = float(np.count_nonzero(grid.blocked)) / grid.blocked.size
    return EvalCell(max(grid.width, grid.height), round(blocked, 3), agents, str(path))


def fleet_cells() -> list[EvalCell]:
    return [_map_cell(name, n) for name, n in FLEET_CELLS]


def select_cells(spec: str) -> list[EvalCell]:
    """``paper``, ``large``, ``scale``, ``fleet``, ``all`` (paper + large), or a comma-separated list of cell
    names (``8x8-0pct-2a``, ``warehouse-10-20-10-2-1-64a``, ``den312d-1000a``, ...)."""
    if spec == "paper":
        return paper_cells()
    if spec == "large":
        return large_cells()
    if spec == "scale":
        return scale_cells()
    if spec == "fleet":
        return fleet_cells()
    if spec == "all":
        return paper_cells() + large_cells()
    known = {c.name: c for c in paper_cells() + large_cells() + scale_cells() + fleet_cells()}
    names = [s.strip() for s in spec.split(",") if s.strip()]
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise EvalError(f"--cells: unknown cell(s) {unknown or [spec]} (give paper, large, all or names "
                        f"such as {', '.join(list(known)[:3])}, ..., {list(known)[-1]})")
    return [known[n] for n in names]


class _PlanOnce:
    """A search planner (``inner``) that plans once per episode within its budget and follows the plan; where
    the search finds none the agents stay (the episode is recorded as unsolved) instead of searching again at
    every step."""

    inner = None

    def reset(self, instance: MAPFInstance) -> None:
        self.inner.reset(instance)

    def act(self, positions, step: int) -> list[int]:
        if self.inner.paths is None:
            return [0] * len(positions)
        return self.inner.act(positions, step)


class CbsReference(_PlanOnce):
    """The CBS expert (``planners.expert.ExpertPlanner``) for reference numbers."""

    name = "expert"

    def __init__(self, time_limit_s: float):
        from ..planners import make_planner

        self.inner = make_planner("expert", time_limit_s=time_limit_s)

    def stats(self) -> dict:
        r = self.inner.last_result
        return {"cbs_status": r.status if r else None, "cbs_soc": r.soc if r else None,
                "cbs_runtime_s": round(r.runtime_s, 6) if r else None, "replans": self.inner.replans}


class SearchReference(_PlanOnce):
    """LaCAM* (``lacam``) or LaCAM* with the GNN-NAR ordering PIBT's moves (``lacam_nar``): the first
    solution, then refinement until the budget ends."""

    def __init__(self, name: str, time_limit_s: float, checkpoint: Optional[str] = None, threads: int = 1,
                 guide_share: Optional[float] = None):
        from ..planners import make_planner

        self.name = name
        extra = {} if guide_share is None else {"guide_share": guide_share}
        self.inner = make_planner(name, time_limit_s=time_limit_s, checkpoint=checkpoint, threads=threads, **extra)

    def stats(self) -> dict:
        r = self.inner.last_result
        if r is None:
            return {"search_status": None, "replans": self.inner.replans}
        return {"search_status": r.status, "search_soc": r.soc, "search_runtime_s": round(r.runtime_s, 6),
                "first_solution_s": None if r.first_solution_s is None else round(r.first_solution_s, 6),
                "first_soc": r.first_soc, "search_optimal": r.optimal, "replans": self.inner.replans}


@dataclass
class EvalOptions:
    planner: str = "nar"
    checkpoint: Optional[str] = None      # None: the shipped weights
    acting: str = "shielded"
    episodes: int = 50
    cells: str = "paper"
    out: str = "bench/results"
    time_limit_s: float = 10.0            # search budget per episode (planners expert, lacam, lacam_nar)
    threads: int = 1
    horizon: str = "auto"                 # HORIZONS, or a number of steps
    workers: int = 1                      # episodes on a local Dask cluster of this many processes (1: serial)
    scheduler: Optional[str] = None       # episodes on the Dask cluster of this scheduler (tcp://HOST:PORT)
    spare_parked: bool = True             # shielded acting: the parked-agent tie-break
    livelock_noise: float = 0.0           # shielded acting: noise when the fleet repeats a joint state
    escape: bool = True                   # shielded acting: detours out of a repeated joint state
    llm_planner: object = None            # planner llm: an LlmPlanner built by the CLI from its options
    llm_args: object = None               # planner llm: those options (argparse.Namespace), for Dask workers
    llm_factory: object = None            # planner llm: builds it from llm_args on a worker (a module function)
    llm_config: dict = None               # planner llm: what identifies the backend (stored per episode)
    tag: str = ""                         # appended to the result name (ablations: e.g. llm_nar-gate-closed)
    guide_share: Optional[float] = None   # lacam_nar: the guide's share of the budget (None: GUIDE_SHARE)
    execution: str = "lockstep"           # eval.execution.EXECUTIONS; lockstep without delays: run_episode
    delays: str = "0"                     # "P,LO,HI" per robot per tick (eval.execution.delay_text), "0": none
    window: int = DEFAULT_WINDOW          # --execution tpg: steps per plan window
    progress: bool = True
    plots: bool = True
    note: str = ""
    command: str = ""                     # the command line, for the report header


def result_name(planner: str, acting: str, tag: str = "", execution: str = "lockstep", delays: str = "0") -> str:
    base = f"{planner}-{acting}" if planner == "nar" else planner
    base = f"{base}-{tag}" if tag else base
    if execution != "lockstep":
        base += f"-{execution}"
    if delays != "0":
        base += "-delays-" + delays.replace(",", "-")
    return base


def ticked(opts: EvalOptions) -> bool:
    """Episodes run by the tick executors (``eval.execution``), not by today's ``run_episode``."""
    return opts.execution != "lockstep" or opts.delays != "0"


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def make_eval_planner(opts: EvalOptions):
    """(planner, configuration stamp stored with every episode)."""
    if opts.planner == "expert":
        return CbsReference(opts.time_limit_s), {"planner": "expert", "time_limit_s": float(opts.time_limit_s)}
    if opts.planner == "nar":
        from ..nar.checkpoint import DEFAULT_CHECKPOINT
        from ..planners import make_planner

        ckpt = Path(opts.checkpoint) if opts.checkpoint else DEFAULT_CHECKPOINT
        planner = make_planner("nar", checkpoint=ckpt, acting=opts.acting, threads=opts.threads,
                               spare_parked=opts.spare_parked, livelock_noise=opts.livelock_noise,
                               escape=opts.escape)
        config = {"planner": "nar", "acting": opts.acting, "checkpoint": str(ckpt),
                  "checkpoint_sha256": sha256_of(ckpt)}
        if opts.acting == "shielded":
            config.update(spare_parked=opts.spare_parked, livelock_noise=opts.livelock_noise, escape=opts.escape)
        return planner, config
    if opts.planner in ("llm", "llm_nar"):
        if opts.llm_planner is None:
            raise EvalError(f"--planner {opts.planner}: no LLM planner was configured")
        return opts.llm_planner, {"planner": opts.planner, **(opts.llm_config or {})}
    if opts.planner == "pibt":
        from ..planners import make_planner

        return make_planner("pibt"), {"planner": "pibt"}
    if opts.planner in ("lacam", "lacam_nar"):
        config = {"planner": opts.planner, "time_limit_s": float(opts.time_limit_s)}
        ckpt = None
        if opts.planner == "lacam_nar":
            from ..nar.checkpoint import DEFAULT_CHECKPOINT

            from ..planners.lacam import GUIDE_SHARE

            ckpt = Path(opts.checkpoint) if opts.checkpoint else DEFAULT_CHECKPOINT
            share = GUIDE_SHARE if opts.guide_share is None else float(opts.guide_share)
            config.update(checkpoint=str(ckpt), checkpoint_sha256=sha256_of(ckpt), guide_share=share)
            return SearchReference(opts.planner, opts.time_limit_s, ckpt, opts.threads, share), config
        return SearchReference(opts.planner, opts.time_limit_s, ckpt, opts.threads), config
    raise EvalError(f"--planner: unknown planner {opts.planner!r} (known: {', '.join(EVAL_PLANNERS)})")


def horizon_rule(cell: EvalCell, horizon: str) -> str:
    """The horizon a cell is run with: ``paper``, ``instance`` or a number of steps (as text)."""
    if horizon == "auto":
        return "instance" if cell.map_file else "paper"
    if horizon in ("paper", "instance"):
        return horizon
    if not str(horizon).isdigit() or int(horizon) < 1:
        raise EvalError(f"--horizon: give {', '.join(HORIZONS)} or a positive number of steps, not {horizon!r}")
    return str(int(horizon))


def episode_t_max(instance: MAPFInstance, rule: str) -> int:
    if rule == "paper":
        return instance.t_max
    if rule == "instance":
        return instance.horizon()
    return int(rule)


def _same_config(a: dict, b: dict) -> bool:
    skip = {"checkpoint", "fusion_checkpoint"}  # the same weights under another path are the same weights
    return {k: v for k, v in a.items() if k not in skip} == {k: v for k, v in b.items() if k not in skip}


def load_results(path: Path) -> list[dict]:
    """The episodes of a results file; a torn last line (an interrupted write) is dropped from the file."""
    if not path.is_file():
        return []
    rows, bad = read_json_lines(path)
    good = [r for r in rows if "cell" in r and "seed" in r]
    bad += len(rows) - len(good)  # JSON objects, but not episodes
    if bad:
        print(f"warning: {path}: dropping {bad} unreadable line(s) (an interrupted write?)", file=sys.stderr)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text("".join(json.dumps(r) + "\n" for r in good))
        tmp.replace(path)
    return good


def _episode_record(cell: EvalCell, seed: int, config: dict, res: dict, extra: dict, horizon: str = "paper",
                    lower_bound: Optional[int] = None) -> dict:
    rec = {"cell": cell.name, "map": cell.map_label, "side": cell.side, "ratio": cell.ratio,
           "agents": cell.agents, "seed": seed, "config": config, "horizon": horizon}
    if lower_bound is not None:
        rec["soc_lower_bound"] = lower_bound  # sum of the agents' shortest paths: no plan costs less
    for k in ("success_rate", "average_step", "csr", "soc", "makespan", "steps", "t_max", "planner_invalid",
              "planner_reverted", "executed_collisions", "collision_details", "planner_ms", "time_source",
              "reset_ms", "wall_s", "step_ms"):
        rec[k] = res[k]
    rec["execution"], rec["delays"] = res.get("execution", "lockstep"), res.get("delays", "0")
    for k in ("ticks", "plan_calls", "window_remakes", "rotation_groups_moved", "dependency_wait_ticks",
              "robot_wait_ticks", "holds", "held_robot_ticks"):
        if k in res:    # the tick executors' counters (steps, makespan and soc are in ticks there)
            rec[k] = res[k]
    rec.update(extra)
    if seed == 0:  # one executed trajectory per cell, for pictures
        rec["positions"] = res["positions"]
    return rec


def _guide_share_text(opts: EvalOptions) -> str:
    from ..planners.lacam import GUIDE_SHARE

    return f"{GUIDE_SHARE if opts.guide_share is None else opts.guide_share:g}"


def run_evaluation(opts: EvalOptions) -> dict:
    """Run the missing episodes, then write the report files. Returns paths and the per-cell summary."""
    if opts.episodes < 1:
        raise EvalError(f"--episodes must be >= 1, got {opts.episodes}")
    cells = select_cells(opts.cells)
    out = Path(opts.out)
    out.mkdir(parents=True, exist_ok=True)
    name = result_name(opts.planner, opts.acting, opts.tag, opts.execution, opts.delays)
    jsonl = out / f"{name}.jsonl"
    if opts.workers < 1:
        raise EvalError(f"--workers must be >= 1, got {opts.workers}")
    if parallel(opts) and opts.planner in ("llm", "llm_nar") and (opts.llm_args is None or opts.llm_factory is None):
        raise EvalError(f"--planner {opts.planner} on workers: the LLM options are needed to build it there")
    rules = {horizon_rule(c, opts.horizon) for c in cells}
    if parallel(opts) and opts.planner in ("llm", "llm_nar") and opts.llm_planner is None:
        planner, config = None, {"planner": opts.planner, **(opts.llm_config or {})}   # built on the workers only
    else:
        planner, config = make_eval_planner(opts)
    if rules != {"paper"}:  # the paper's horizon is what every results file before --horizon was run with
        config["horizon"] = opts.horizon
    if ticked(opts):        # lockstep without delays is what every results file before --execution was run with
        config.update(execution=opts.execution, delays=opts.delays)
        if opts.execution == "tpg":
            config["window"] = opts.window
    records = load_results(jsonl)
    for r in records:
        if not _same_config(r.get("config", {}), config):
            raise EvalError(f"{jsonl}: holds episodes of another configuration ({r.get('config')}, now "
                            f"{config}); use another --out or remove the file")
    done = {(r["cell"], int(r["seed"])) for r in records}
    todo = [(c, s) for c in cells for s in range(opts.episodes) if (c.name, s) not in done]
    md = out / f"{name}.md"
    if not todo and md.is_file():
        # Measuring nothing changes nothing: the rendered files stay what the measuring runs wrote.
        print(f"nothing to measure: all {len(cells) * opts.episodes} episode(s) are already in {jsonl}; "
              "nothing written", file=sys.stderr)
        return {"name": name, "files": {"jsonl": str(jsonl), "md": str(md)},
                "summary": summarise(records, cells, opts.episodes), "ran": 0, "run_s": 0.0}
    print(f"seeds 0..{opts.episodes - 1}: {len(todo)} episode(s) to run, "
          f"{len(cells) * opts.episodes - len(todo)} already in {jsonl}", file=sys.stderr)
    bar = None
    if opts.progress and todo:
        try:
            from tqdm import tqdm

            bar = tqdm(total=len(todo), desc=name, unit="ep", file=sys.stderr, mininterval=1.0)
        except ImportError:  # pragma: no cover - tqdm is a listed dependency
            bar = None
    t0 = time.perf_counter()
    with open(jsonl, "a") as f:
        for rec in _episodes(opts, planner, config, todo):
            f.write(json.dumps(rec) + "\n")
            f.flush()
            records.append(rec)
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"{rec['cell']} R={rec['success_rate']:.2f}")
    if bar is not None:
        bar.close()
    run_s = time.perf_counter() - t0
    # The rendered files cover every row of the file, not only this run's cells and seeds, and keep the
    # provenance lines of the runs before (a file's rows may come from several commands and machines).
    cells, opts = rows_in_file(records, cells, opts)
    summary = summarise(records, cells, opts.episodes)
    reference = None
    if opts.planner != "expert":
        ref_path = out / "expert.jsonl"
        if ref_path.is_file():
            reference = summarise(load_results(ref_path), cells, opts.episodes)
            for row in summary:
                ref = next((r for r in reference if r["cell"] == row["cell"]), None)
                if ref and ref["episodes"]:
                    row["cbs_avg_step"] = ref["avg_step"]
                    row["cbs_success"] = ref["success"]
                    row["cbs_episodes"] = ref["episodes"]
                    row["cbs_solved"] = ref["cbs_solved"]
    earlier = provenance(md)
    md.write_text(render_markdown(summary, opts, config, name, run_s, len(todo), reference is not None,
                                  earlier=earlier))
    files = {"jsonl": str(jsonl), "md": str(md)}
    if opts.plots:
        from .plots import plot_eval_curves

        label = "CBS (ours)" if opts.planner == "expert" else f"{name} (ours)"
        files["png"] = str(plot_eval_curves(summary, out / f"{name}.png", title=f"{name}: seeds 0..{opts.episodes - 1}",
                                            label=label))
        traj = plot_trajectory(records, cells, out / f"{name}-trajectory.png", name)
        if traj:
            files["trajectory_png"] = str(traj)
    return {"name": name, "files": files, "summary": summary, "ran": len(todo), "run_s": run_s}


def rows_in_file(records: Sequence[dict], cells: Sequence[EvalCell], opts: EvalOptions):
    """(cells, options) that cover every row of a results file: this run's cells, then the file's others, and
    seeds up to the file's highest."""
    names = [c.name for c in cells]
    others = [r["cell"] for r in records if r["cell"] not in names]
    extra = []
    for n in dict.fromkeys(others):
        try:
            extra += select_cells(n)
        except EvalError:
            pass   # a cell this version no longer knows: its rows stay in the file, unrendered
    seeds = max([int(r["seed"]) + 1 for r in records] + [opts.episodes])
    if not extra and seeds == opts.episodes:
        return list(cells), opts
    every = list(cells) + extra
    return every, dataclasses.replace(opts, episodes=seeds, cells=",".join(c.name for c in every))


def provenance(md: Path) -> dict[str, list[str]]:
    """The ``- command:`` and ``- machine:`` lines of an earlier rendering of ``md`` (empty if none)."""
    out: dict[str, list[str]] = {"command": [], "machine": []}
    if not md.is_file():
        return out
    for line in md.read_text().splitlines()[:40]:
        m = re.match(r"- (command|machine): (.*)$", line)
        if m and m.group(2) not in out[m.group(1)]:
            out[m.group(1)].append(m.group(2))
    return out


def run_cell_episode(planner, config: dict, cell: EvalCell, seed: int, horizon: str,
                     opts: Optional[EvalOptions] = None) -> dict:
    """One episode of ``cell`` with ``seed`` under the horizon option, as its results line; with ``opts``
    asking for TPG execution or delays, run in ticks (the delays seeded by the episode's seed)."""
    inst = cell.instance(seed)
    rule = horizon_rule(cell, horizon)
    if hasattr(planner, "seed"):
        planner.seed = seed  # the sampled acting mode draws from a per-episode seeded generator
    if opts is not None and ticked(opts):
        res = run_execution_episode(planner, inst, opts.execution, make_delays(inst.num_agents, opts.delays, seed),
                                    episode_t_max(inst, rule), opts.window)
    else:
        res = run_episode(planner, inst, episode_t_max(inst, rule))
    extra = planner.stats() if hasattr(planner, "stats") else {}
    lower = sum(inst.shortest_path_lengths()) if cell.map_file else None
    return _episode_record(cell, seed, config, res, extra, rule, lower)


_worker: dict = {}


def _worker_start(opts: EvalOptions) -> None:
    """A worker process's planner, built once (a Dask worker plugin calls this before its first episode)."""
    if opts.planner in ("llm", "llm_nar") and opts.llm_planner is None:
        opts = dataclasses.replace(opts, llm_planner=opts.llm_factory(opts.llm_args))
    _worker["planner"], _worker["config"] = make_eval_planner(opts)
    _worker["horizon"] = opts.horizon
    _worker["opts"] = opts
    # Only a planner with a network brings torch in; the others (expert, pibt, lacam) spare its import.
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(opts.threads)


def _worker_episode(job: tuple[EvalCell, int]) -> dict:
    cell, seed = job
    return run_cell_episode(_worker["planner"], _worker["config"], cell, seed, _worker["horizon"], _worker["opts"])


def parallel(opts: EvalOptions) -> bool:
    """Episodes go to Dask: a scheduler named, or more than one local worker."""
    return bool(opts.scheduler) or opts.workers > 1


def _episodes(opts: EvalOptions, planner, config: dict, todo: list[tuple[EvalCell, int]]):
    """The records of ``todo``, in order serially, as they finish on Dask workers (``eval.cluster``: each
    worker builds its own planner once; the parent writes every line, so resuming works as serially)."""
    if not parallel(opts) or (planner is not None and not opts.scheduler and len(todo) <= 1):
        for cell, seed in todo:
            yield run_cell_episode(planner, config, cell, seed, opts.horizon, opts)
        return
    from .cluster import cluster_client, run_on_cluster

    worker_opts = dataclasses.replace(opts, llm_planner=None, progress=False)
    with cluster_client(min(opts.workers, len(todo)), opts.scheduler) as client:
        names = [f"{cell.name} seed {seed}" for cell, seed in todo]
        for rec in run_on_cluster(client, _worker_start, worker_opts, _worker_episode, todo, names):
            rec["config"] = config
            yield rec


def summarise(records: Sequence[dict], cells: Sequence[EvalCell], episodes: int) -> list[dict]:
    """One row per cell over the episodes with seed < ``episodes``."""
    rows = []
    for cell in cells:
        recs = [r for r in records if r["cell"] == cell.name and int(r["seed"]) < episodes]
        p_sr, p_as = cell.paper()
        row = {"cell": cell.name, "map": cell.map_label, "agents": cell.agents, "episodes": len(recs),
               "paper_success": p_sr, "paper_avg_step": p_as}
        if recs:
            steps = [ms for r in recs for ms in r.get("step_ms", [])]
            row.update({
                "success": float(np.mean([r["success_rate"] for r in recs])),
                "csr": float(np.mean([bool(r["csr"]) for r in recs])),
                "avg_step": float(np.mean([r["average_step"] for r in recs])),
                "collisions": int(sum(r["executed_collisions"] for r in recs)),
                "rule_fixes": int(sum(r["planner_invalid"] + r["planner_reverted"] for r in recs)),
                "step_ms_p50": float(np.percentile(steps, 50)) if steps else None,
                "step_ms_p95": float(np.percentile(steps, 95)) if steps else None,
                "reset_ms_p50": float(np.median([r["reset_ms"] for r in recs])),
                "cbs_solved": sum(r.get("cbs_status") == "solved" for r in recs)
                if any("cbs_status" in r for r in recs) else None,
                "t_max": max(int(r["t_max"]) for r in recs),
                "soc_vs_lower_bound": _soc_ratio(recs),
            })
            if any("search_status" in r for r in recs):
                firsts = [r["first_solution_s"] for r in recs if r.get("first_solution_s") is not None]
                row.update({"search_solved": sum(r.get("search_status") == "solved" for r in recs),
                            "first_solution_s_max": max(firsts) if firsts else None,
                            "first_solution_s_p50": float(np.median(firsts)) if firsts else None})
            llm = [r["llm"] for r in recs if r.get("llm")]
            if llm:
                answers = sum(x["answers"] for x in llm)
                row.update({"llm_invalid_rate": sum(x["invalid_answers"] for x in llm) / answers if answers else None,
                            "llm_resets": float(np.mean([x["resets"] for x in llm])),
                            "llm_fallbacks": int(sum(x["fallbacks"] for x in llm))})
            fus = [r["fusion"] for r in recs if r.get("fusion")]
            if fus:
                dec = sum(x["decisions"] for x in fus)
                row.update({"nar_only_steps": int(sum(x["nar_only_steps"] for x in fus)),
                            "agree_nar": sum(x["agree_nar"] for x in fus) / dec if dec else None})
            # Compared at the paper's printed precision: percent with 2 decimals, average step with 2.
            row["success_ok"] = None if p_sr is None else round(row["success"] * 100, 2) >= round(p_sr * 100, 2)
            row["avg_step_ok"] = None if p_as is None else round(row["avg_step"], 2) <= p_as
        else:
            row.update({"success": None, "csr": None, "avg_step": None, "collisions": None, "rule_fixes": None,
                        "step_ms_p50": None, "step_ms_p95": None, "reset_ms_p50": None, "cbs_solved": None,
                        "success_ok": None, "avg_step_ok": None, "t_max": None, "soc_vs_lower_bound": None})
        rows.append(row)
    return rows


def _soc_ratio(recs: Sequence[dict]) -> Optional[float]:
    """Mean sum of costs / its lower bound (the sum of shortest paths) over the episodes where every agent
    got home (only there is the executed sum of costs a plan's cost); None without such episodes."""
    ratios = [r["soc"] / r["soc_lower_bound"] for r in recs
              if r.get("csr") and r.get("soc_lower_bound") and r.get("soc") is not None]
    return float(np.mean(ratios)) if ratios else None


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), or the platform's word for it where that is not readable."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_line(threads: int) -> str:
    """The machine as a results file's header names it (timings hold on it, not on another)."""
    return (f"{os.cpu_count()} CPU cores ({cpu_model()}, {platform.machine()}, {platform.system()}), one "
            f"process, torch threads {threads}, Python {platform.python_version()}; no GPU used")


def _paper_llms(cell_name: str) -> str:
    """The paper's LLM-only success rates of a cell (Table I), for the LLM planner's table."""
    cell = next((c for c in paper_cells() if c.name == cell_name), None)
    if cell is None:
        return "–"
    rates = [paper_success_rate(cell.side, cell.ratio, cell.agents, m)
             for m in ("Qwen2", "Gemma2", "LLaMA3", "GPT-3.5-turbo")]
    return " / ".join("–" if v is None else f"{100 * v:.0f}%" for v in rates)


_HORIZON_WORDS = {"paper": "T_max = 3 x map side (the paper's)",
                  "instance": "T_max = 4 x the longest shortest path, at least 3 x side (the instance horizon)"}


def _provenance_lines(field: str, now: str, earlier: Optional[dict]) -> list[str]:
    """The earlier runs' lines of ``field``, then this run's (once)."""
    values = list((earlier or {}).get(field, []))
    return [f"- {field}: {v}" for v in values + ([now] if now not in values else [])]


def render_markdown(rows: Sequence[dict], opts: EvalOptions, config: dict, name: str, run_s: float, ran: int,
                    with_cbs: bool, earlier: Optional[dict] = None) -> str:
    e = opts.episodes
    with_paper = [r for r in rows if r["paper_success"] is not None and r["episodes"]]
    sr_pass = sum(bool(r["success_ok"]) for r in with_paper)
    as_pass = sum(bool(r["avg_step_ok"]) for r in with_paper)
    complete = all(r["episodes"] == e for r in rows)
    what = ("the CBS expert (optimal sum of costs, "
            f"{opts.time_limit_s:g} s budget per episode)" if opts.planner == "expert"
            else "the learning-free PIBT baseline (true-distance preferences, the NAR's shield)"
            if opts.planner == "pibt" else
            f"the LLM alone ({(opts.llm_config or {}).get('backend', '?')} backend: "
            f"{(opts.llm_config or {}).get('model', '?')})" if opts.planner == "llm"
            else f"LLM-NAR (fusion `{(opts.llm_config or {}).get('fusion_checkpoint', '?')}`, "
            f"{(opts.llm_config or {}).get('model', '?')}, acting `{opts.acting}`"
            + (", cross-attention gates closed" if (opts.llm_config or {}).get("close_gates") else "") + ")"
            if opts.planner == "llm_nar"
            else f"LaCAM* ({opts.time_limit_s:g} s budget per episode: first solution, then refinement)"
            if opts.planner == "lacam"
            else f"LaCAM* with the GNN-NAR ordering PIBT's moves ({opts.time_limit_s:g} s budget per episode, "
            f"guide share {_guide_share_text(opts)})"
            if opts.planner == "lacam_nar"
            else f"the GNN-NAR, acting `{opts.acting}`")
    search = opts.planner in ("lacam", "lacam_nar")
    horizons = sorted({horizon_rule(c, opts.horizon) for c in select_cells(opts.cells)})
    lines = [
        f"# Evaluation `{name}`: {what}, against the paper's LLM-NAR",
        "",
        *_provenance_lines("command", f"`{opts.command}`" if opts.command else "(called from Python)", earlier),
        f"- seeds: 0..{e - 1} per cell (evaluation seeds; training data uses seeds >= 1000000)"
        + ("" if complete else " — **incomplete**: some cells have fewer episodes, see the table"),
        "- instances: paper cells `generate_instance(side, ratio, agents, seed)` (seeded map, starts and goals "
        "distinct, in one connected component); large cells: MovingAI `random-32-32-10.map` with "
        "`random_instance(map, agents, default_rng(seed))`",
        "- episode: " + ", ".join(_HORIZON_WORDS.get(h, f"T_max = {h} steps") for h in horizons)
        + " (column *T_max*); every executed step re-checked (no vertex/swap collision, no jump, no blocked cell)",
    ]
    if config.get("checkpoint"):
        lines.append(f"- checkpoint: `{config['checkpoint']}` (sha256 {config['checkpoint_sha256'][:12]})")
    lines += [
        *_provenance_lines("machine", machine_line(opts.threads) + (f"; {opts.note}" if opts.note else ""), earlier),
        f"- this run: {ran} new episode(s) in {run_s:.1f} s (the rest resumed from `{name}.jsonl`)",
        "",
        f"Paper LLM-NAR row met: success rate {sr_pass}/{len(with_paper)} cells (ours >= paper), "
        f"average step {as_pass}/{len(with_paper)} cells (ours <= paper), compared at the paper's precision "
        "(2 decimals).",
        "",
    ]
    head = ["cell", "episodes", "success", "paper", "", "CSR", "avg step", "paper", ""]
    if with_cbs:
        head += ["CBS avg step", "CBS solved"]
    elif opts.planner == "expert":
        head += ["CBS solved"]
    if search:
        head += ["solved", "first solution s p50", "max"]
    head += ["T_max", "SoC / lower bound", "collisions", "rule fixes", "step ms p50", "step ms p95", "reset ms p50"]
    if opts.planner in ("llm", "llm_nar"):
        head += ["invalid answers", "resets / episode", "fallbacks"]
    if opts.planner == "llm":
        head += ["paper's LLMs: success (Qwen2 / Gemma2 / LLaMA3 / GPT-3.5)"]
    if opts.planner == "llm_nar":
        head += ["NAR-only steps", "fused = NAR's choice"]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join("---" if i == 0 else "---:" for i in range(len(head))) + "|")
    below_cbs = []
    for r in rows:
        cells = [r["cell"], f"{r['episodes']}", pct(r["success"]), pct(r["paper_success"]), mark(r["success_ok"]),
                 pct(r["csr"]), num(r["avg_step"]), num(r["paper_avg_step"], 2), mark(r["avg_step_ok"])]
        if with_cbs:
            cbs = r.get("cbs_avg_step")
            flag = ""
            if (cbs is not None and r["paper_avg_step"] is not None and r.get("cbs_solved") == r.get("cbs_episodes")
                    and r["paper_avg_step"] < round(cbs, 2)):
                flag = " †"
                below_cbs.append(r["cell"])
            solved = "–" if r.get("cbs_solved") is None else f"{r['cbs_solved']}/{r.get('cbs_episodes')}"
            cells += [num(cbs) + flag, solved]
        elif opts.planner == "expert":
            cells.append("–" if r["cbs_solved"] is None else f"{r['cbs_solved']}/{r['episodes']}")
        if search:
            cells += ["–" if r.get("search_solved") is None else f"{r['search_solved']}/{r['episodes']}",
                      num(r.get("first_solution_s_p50"), 2), num(r.get("first_solution_s_max"), 2)]
        cells += ["–" if r.get("t_max") is None else str(r["t_max"]), num(r.get("soc_vs_lower_bound")),
                  "–" if r["collisions"] is None else str(r["collisions"]),
                  "–" if r["rule_fixes"] is None else str(r["rule_fixes"]),
                  num(r["step_ms_p50"], 2), num(r["step_ms_p95"], 2), num(r["reset_ms_p50"], 1)]
        if opts.planner in ("llm", "llm_nar"):
            cells += [pct(r.get("llm_invalid_rate")), num(r.get("llm_resets"), 2),
                      "–" if r.get("llm_fallbacks") is None else str(r["llm_fallbacks"])]
        if opts.planner == "llm":
            cells.append(_paper_llms(r["cell"]))
        if opts.planner == "llm_nar":
            cells += ["–" if r.get("nar_only_steps") is None else str(r["nar_only_steps"]), pct(r.get("agree_nar"))]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "Columns: *success* is the paper's success rate (agents on their goal at the end / agents, averaged "
        "over the episodes); *CSR* the fraction of episodes with every agent on its goal; *avg step* the paper's "
        "average step (sum over agents of the arrival step, T_max for an agent not on its goal, / (agents x "
        "T_max), averaged over the episodes); *paper* the paper's LLM-NAR row (Tables I and II); *collisions* "
        "executed vertex/swap collisions found by the independent re-check (must be 0); *rule fixes* moves of "
        "the planner's answers that the environment's rules sent back to stay (invalid or conflicting), summed "
        "over the episodes; *step ms* the planner's time per step (the network's forward pass and acting, from "
        "`last_inference_s`, or the wall time of `act`), pooled over all steps; *reset ms* the per-episode "
        "set-up (for CBS and LaCAM*: the whole search); *T_max* the episode's horizon (the largest in the cell); "
        "*SoC / lower bound* the executed sum of costs over the sum of the agents' shortest paths, averaged over "
        "the episodes that got every agent home (MovingAI cells).",
    ]
    if opts.planner == "llm":
        lines += ["", "*paper's LLMs* are the LLM-only success rates of the paper's Table I (Qwen2, Gemma2, LLaMA3 — "
                  "billions of parameters — and GPT-3.5-turbo), quoted for comparison: the embedded default here is "
                  "SmolLM2 with 135M parameters. *invalid answers* are agent answers that became stay (unparsable, "
                  "off the map, into an obstacle); *resets* count the paper's reset mechanism (every 5 rounds, or "
                  "after 3 rounds of only invalid answers); *fallbacks* rounds the backend failed or timed out."]
    if opts.planner == "llm_nar":
        lines += ["", "*NAR-only steps* are steps where the LLM failed or timed out and the fused planner acted on "
                  "the GNN-NAR alone; *fused = NAR's choice* the share of agent decisions where the fusion's best "
                  "action equals the NAR's."]
    if with_cbs:
        lines += [
            "",
            "*CBS avg step* is the optimal (minimum sum of costs) value of the same instances, from `expert.jsonl` "
            "in this directory: no planner can have a lower average step on an instance CBS solved. † marks cells "
            "where the paper's LLM-NAR average step lies below the CBS optimum of our instance distribution"
            + (f" ({', '.join(below_cbs)}): there a pass on average step is impossible, the paper's instances "
               "must differ from ours (e.g. closer starts and goals)." if below_cbs else " (none here)."),
        ]
    if opts.planner == "expert":
        lines += ["", "This is the CBS reference: where CBS solved every episode of a cell (*CBS solved*), average "
                  "step here is the optimum of our instances, the lower bound for any planner; where the paper's "
                  "LLM-NAR number is lower, its instances differ from ours. An episode CBS did not solve within "
                  "its budget is executed as everyone staying (success counts only agents starting on their goal)."]
    lines.append("")
    return "\n".join(lines)


def plot_trajectory(records: Sequence[dict], cells: Sequence[EvalCell], out: Path, name: str) -> Optional[Path]:
    """The executed paths of one episode with 16 agents (else the largest fleet up to 16, else any)."""
    by_cell = {c.name: c for c in cells}
    stored = [r for r in records if r.get("positions") and r["cell"] in by_cell]
    if not stored:
        return None

    def rank(r):
        n = r["agents"]
        return (n == TRAJECTORY_AGENTS, n <= TRAJECTORY_AGENTS, n if n <= TRAJECTORY_AGENTS else -n, r["ratio"],
                r["side"], -int(r["seed"]))

    rec = max(stored, key=rank)
    cell = by_cell[rec["cell"]]
    inst = cell.instance(int(rec["seed"]))
    from .plots import plot_paths

    title = (f"{name}: {rec['cell']} seed {rec['seed']}: success {rec['success_rate']:.0%}, "
             f"avg step {rec['average_step']:.3f}, {rec['steps']} steps")
    return plot_paths(inst, paths_of(rec["positions"], inst.goals), out, title=title)
