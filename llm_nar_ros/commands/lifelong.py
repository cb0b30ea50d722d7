"""``llm-nar lifelong``: a planner on a stream of tasks (a LoRR problem, or a map with POGEMA-style restart
goals) for ``--steps`` steps; metrics, a LoRR-like output JSON and a throughput plot.

    llm-nar lifelong --problem LORR.json --planner pibt --steps 500 --seed 0 [--agents N] [--json]
    llm-nar lifelong --map FILE --agents N --planner nar --steps 256 --seed 0 [--out DIR] [--json]
    llm-nar lifelong --problem LORR.json --planner pibt --steps 500 --seeds 8 --workers 2   # 8 runs on Dask
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np

from ..core.assignment import ASSIGNERS
from ..core.distance_cache import DistanceCache
from ..core.errors import MapError
from ..core.grid import GridMap
from ..core.instance import random_instance
from ..core.lifelong_env import LifelongEnv
from ..core.task_source import RestartGoals, TaskPool
from ..nar.acting import ACTING_MODES
from ..planners.lifelong import LIFELONG_PLANNERS, make_lifelong_planner
from .argtypes import (UsageError, add_cluster_arguments, add_execution_arguments, nonnegative_int, positive_float,
                       positive_int)
from .options import add_llm_arguments, lifelong_planner_options, llm_backend_options


def add_lifelong(sub) -> None:
    p = sub.add_parser("lifelong", help="run a planner on a stream of tasks (lifelong MAPF)",
                       description="Run a planner on tasks that keep coming: a LoRR problem file (its tasks, "
                       "revealed numTasksReveal x teamSize at a time, assigned to the nearest idle robot), or a map "
                       "where every robot gets a new random goal when it reaches one (POGEMA's on_target: restart). "
                       "No end on all-at-goal: the run lasts --steps steps.")
    src = p.add_argument_group("tasks (give --problem or --map)")
    src.add_argument("--problem", help="LoRR problem JSON (mapFile, agentFile, taskFile, teamSize, numTasksReveal)")
    src.add_argument("--map", help="a map: MovingAI .map or an ASCII file ('.' free, '@' blocked)")
    p.add_argument("--agents", type=positive_int, help="robots (with --map: required, starts drawn with --seed; "
                   "with --problem: the first N of its agent file instead of teamSize)")
    p.add_argument("--planner", choices=LIFELONG_PLANNERS, required=True,
                   help="pibt, nar, llm_nar (step by step), pibt_lns (a windowed PIBT plan repaired by LNS every "
                   "step) or lacam, lacam_nar, cbs (windowed)")
    p.add_argument("--steps", type=positive_int, required=True, help="steps to run")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of starts, goals, ties (default 0)")
    p.add_argument("--seeds", type=positive_int, default=1, metavar="K",
                   help="K runs, seeds --seed .. --seed+K-1, each in OUT/s<seed> (resumed there; OUT defaults to "
                   "out/lifelong/<tasks>-<planner>), then their mean (default 1: the one run in OUT)")
    add_cluster_arguments(p, "the --seeds runs")
    p.add_argument("--assign", choices=ASSIGNERS, default="nearest",
                   help="LoRR tasks: nearest idle robot per task (default) or a batch assignment")
    p.add_argument("--commit", type=positive_int, metavar="H",
                   help="windowed planners: steps of each plan executed before replanning (default 5)")
    p.add_argument("--time-limit", type=positive_float, metavar="S",
                   help="windowed planners: time limit of each window's search (default 1 s); pibt_lns: its search "
                   "budget per step (default 0.2 s, and at most 100 LNS rounds)")
    p.add_argument("--checkpoint", help="GNN-NAR checkpoint (nar, lacam_nar, llm_nar)")
    p.add_argument("--fusion-checkpoint", help="fusion weights (llm_nar)")
    p.add_argument("--acting", choices=ACTING_MODES, default="shielded", help="nar, llm_nar acting mode")
    p.add_argument("--step-s", type=positive_float, default=1.0, metavar="S",
                   help="robot seconds per step, for tasks per hour (default 1, LoRR's)")
    p.add_argument("--out", help="output folder (default out/lifelong/<tasks>-<planner>-s<seed>); a second run "
                   "with the same --out resumes from its last snapshot")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_execution_arguments(p)   # with tpg or delays: --steps are ticks; metrics.json only, no snapshots
    add_llm_arguments(p)
    p.add_argument("--json", action="store_true", help="end with one JSON object of the metrics")
    p.set_defaults(func=_cmd_lifelong)


def load_map(path: str) -> GridMap:
    from ..core.movingai import read_map

    if path.endswith(".map"):
        return read_map(path)
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"{path}: cannot read map file ({exc})") from exc
    return GridMap.from_ascii(text, name=Path(path).stem)


def build_env(args) -> tuple[LifelongEnv, str]:
    if bool(args.problem) == bool(args.map):
        raise UsageError("give --problem LORR.json or --map FILE (one of them)")
    if args.problem:
        from ..core.lorr import read_lorr_problem

        prob = read_lorr_problem(args.problem, team_size=args.agents)
        cache = DistanceCache(prob.grid)
        pool = TaskPool(prob.grid, prob.tasks, prob.reveal_count, cache, assignment=args.assign, seed=args.seed)
        return LifelongEnv(prob.grid, prob.starts, pool, cache), Path(args.problem).stem
    if args.agents is None:
        raise UsageError("--map needs --agents N")
    grid = load_map(args.map)
    starts = random_instance(grid, args.agents, np.random.default_rng(args.seed), source=args.map).starts
    return LifelongEnv(grid, starts, RestartGoals(grid, args.agents, seed=args.seed)), \
        f"{grid.name or Path(args.map).stem}-{args.agents}a"


def _cmd_lifelong(args) -> int:
    if args.seeds > 1 or args.scheduler or args.workers > 1:
        return _cmd_lifelong_seeds(args)
    metrics = run_one(args)
    if args.json:
        print(json.dumps(metrics))
    else:
        for k in ("tasks_finished", "errands_finished", "throughput_per_step", "throughput_per_hour",
                  "plan_time_p50_s", "plan_time_p95_s", "plan_time_max_s", "idle_share", "task_latency_p50_steps",
                  "task_latency_p95_steps", "executed_collisions", "seed"):
            print(f"{k:24s} {metrics[k]}")
        for k in ("execution", "delays", "window_remakes", "rotation_groups_moved", "dependency_wait_ticks",
                  "holds"):
            if k in metrics:
                print(f"{k:24s} {metrics[k]}")
    return 0


def run_one(args, backend=None) -> dict:
    """One run of ``args`` (its ``--seed``, into its ``--out``): the metrics. ``backend``: an LLM backend built
    already (a Dask worker's, shared by its runs)."""
    from ..eval.lifelong import run_lifelong

    env, name = build_env(args)
    options = lifelong_planner_options(args)
    if args.planner == "llm_nar":
        options["t_max"] = args.steps     # the horizon the LLM's prompt names
        if backend is not None:
            options["backend"] = backend
            options.pop("backend_options", None)
    planner = make_lifelong_planner(args.planner, seed=args.seed, **options)
    out = Path(args.out) if args.out else Path("out/lifelong") / f"{name}-{args.planner}-s{args.seed}"
    ticked = args.execution != "lockstep" or args.delays is not None and not args.delays.none
    print(f"lifelong: {name}, {env.num_robots} robots, planner {args.planner}, {args.steps} steps, "
          f"seed {args.seed}, out {out}" + (f", execution {args.execution}, delays "
                                           f"{_delays(args)} (steps are ticks)" if ticked else ""), file=sys.stderr)
    try:
        if ticked:
            metrics = _run_ticked(env, planner, args, out)
        else:
            metrics = run_lifelong(env, planner, args.steps, out, label=f"{name}-{args.planner}-s{args.seed}",
                                   seed=args.seed, progress=not args.no_progress, step_s=args.step_s)
    finally:
        if hasattr(planner, "close"):
            planner.close()
    metrics.update({"planner": args.planner, "tasks_from": args.problem or args.map, "out": str(out)})
    return metrics


_worker: dict = {}


def _seeds_worker_start(args) -> None:
    """A Dask worker's LLM backend, loaded once for all its runs (the other planners are light to build)."""
    if args.planner == "llm_nar":
        from ..llm.backends import make_backend

        name, options = llm_backend_options(args)
        _worker["backend"] = make_backend(name, **options)


def _seeds_worker_run(args) -> dict:
    return run_one(args, _worker.get("backend"))


def _cmd_lifelong_seeds(args) -> int:
    """``--seeds`` runs, serially or on Dask (``eval.cluster``): each into OUT/s<seed>, then their mean."""
    _, name = build_env(args)           # a bad map or problem stops here, before any run
    base = Path(args.out) if args.out else Path("out/lifelong") / f"{name}-{args.planner}"
    plain = {k: v for k, v in vars(args).items() if not callable(v)}
    jobs = [argparse.Namespace(**{**plain, "seed": s, "seeds": 1, "out": str(base / f"s{s}"), "no_progress": True,
                                  "json": True}) for s in range(args.seed, args.seed + args.seeds)]
    print(f"lifelong: {name}, planner {args.planner}, seeds {args.seed}..{args.seed + args.seeds - 1}, out {base}",
          file=sys.stderr)
    from tqdm import tqdm

    results = []
    with tqdm(total=len(jobs), desc=f"{name} {args.planner}", unit="run", file=sys.stderr,
              disable=args.no_progress) as bar:
        if args.scheduler or args.workers > 1:
            from ..eval.cluster import cluster_client, run_on_cluster

            with cluster_client(min(args.workers, len(jobs)), args.scheduler) as client:
                results = list(run_on_cluster(client, _seeds_worker_start, jobs[0], _seeds_worker_run, jobs,
                                              [f"seed {j.seed}" for j in jobs], progress=bar))
        else:
            for job in jobs:
                results.append(run_one(job))
                bar.update(1)
    results.sort(key=lambda m: m["seed"])
    mean = {k: statistics.fmean(float(m[k]) for m in results)
            for k in ("tasks_finished", "throughput_per_step", "throughput_per_hour", "executed_collisions")}
    summary = {"planner": args.planner, "tasks_from": args.problem or args.map, "seeds": [m["seed"] for m in results],
               "mean": mean, "runs": [{k: m[k] for k in ("seed", "tasks_finished", "throughput_per_step",
                                                          "executed_collisions", "out")} for m in results]}
    base.mkdir(parents=True, exist_ok=True)
    (base / "seeds.json").write_text(json.dumps(summary, indent=1))
    if not args.json:
        for m in results:
            print(f"seed {m['seed']:<4d} tasks_finished {m['tasks_finished']:<6} throughput_per_step "
                  f"{m['throughput_per_step']:.4f}  executed_collisions {m['executed_collisions']}  {m['out']}")
        print(f"mean      tasks_finished {mean['tasks_finished']:.1f}  throughput_per_step "
              f"{mean['throughput_per_step']:.4f}  ({base / 'seeds.json'})")
    else:
        print(json.dumps(summary))
    return 0


def _delays(args) -> str:
    from ..eval.execution import delay_text

    return "0" if args.delays is None else delay_text(args.delays)


def _run_ticked(env, planner, args, out: Path) -> dict:
    """The run in ticks (``eval.execution``): ``--execution`` on ``--delays`` seeded by ``--seed``; writes
    ``out/metrics.json`` (no snapshots: such a run starts from the beginning)."""
    from ..eval.execution import make_delays, run_execution_lifelong

    metrics = run_execution_lifelong(env, planner, args.steps, args.execution,
                                     make_delays(env.num_robots, _delays(args), args.seed), args.window,
                                     step_s=args.step_s)
    metrics.update({"seed": args.seed, "window": args.window})
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1))
    return metrics
