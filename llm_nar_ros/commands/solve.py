"""``llm-nar solve``: one MAPF instance (MovingAI files or a seeded random one) solved, its result printed.

    llm-nar solve --map F.map --scen F.scen --agents N [--planner cbs] [--time-limit S] --json
    llm-nar solve --random SIDE --obstacles RATIO --agents N --seed S [--plot paths.png]
    llm-nar solve --random 20 --agents 10 --planner nar [--checkpoint PT] [--acting shielded] --json
"""

from __future__ import annotations

import json
import sys
from typing import Sequence

from ..core.cbs import CBSOptions, solve_cbs
from ..core.env import MAPFEnv
from ..core.grid import Cell
from ..core.instance import MAPFInstance, generate_instance, load_instance
from ..core.movingai import file_cell
from ..core.plan import lower_bound, plan_actions
from ..fusion.settings import DEFAULT_CHECKPOINT_NAME as FUSION_CHECKPOINT_NAME
from ..nar.acting import ACTING_MODES
from ..nar.settings import DEFAULT_CHECKPOINT_NAME as NAR_CHECKPOINT_NAME
from .argtypes import UsageError, fraction, nonnegative_int, positive_float, positive_int
from .options import add_llm_arguments, planner_from_args

PLANNERS = ("cbs", "lacam", "lacam_nar", "nar", "llm", "llm_nar")


def add_solve(sub) -> None:
    p = sub.add_parser("solve", help="solve one MAPF instance and print its result",
                       description="Solve one MAPF instance (a MovingAI map + scenario, or a seeded random "
                                   "instance of the paper's settings) and print the result.")
    src = p.add_argument_group("instance (give --map/--scen or --random)")
    src.add_argument("--map", help="MovingAI .map file")
    src.add_argument("--scen", help="MovingAI .scen file (its first --agents agents are used)")
    src.add_argument("--random", type=positive_int, metavar="SIDE", help="side of a generated square map")
    src.add_argument("--obstacles", type=fraction, default=0.0, metavar="RATIO",
                     help="obstacle ratio of the generated map (default 0)")
    src.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the generated instance (default 0)")
    p.add_argument("--agents", type=positive_int, required=True, help="number of agents")
    p.add_argument("--planner", choices=PLANNERS, default="cbs",
                   help="cbs (optimal plan), lacam (LaCAM*: complete, anytime, for large fleets), lacam_nar "
                   "(LaCAM* with the GNN-NAR ordering its moves), nar (GNN-NAR), llm (the LLM alone) or llm_nar "
                   "(the two fused), the last three rolled out step by step, T_max = 3 x side")
    p.add_argument("--fusion-checkpoint", help="fusion weights for --planner llm_nar (default: the shipped "
                   f"{FUSION_CHECKPOINT_NAME})")
    p.add_argument("--time-limit", type=positive_float, default=10.0, metavar="S",
                   help="time limit of cbs and lacam (default 10 s); lacam refines its first plan until then")
    p.add_argument("--first-solution", action="store_true",
                   help="lacam, lacam_nar: stop at the first plan (no refinement)")
    p.add_argument("--scatter", choices=("anytime", "first", "off"), default="anytime",
                   help="lacam, lacam_nar: spread-out paths with best-of-10 PIBT searches after the first plan "
                        "(anytime, the default), before it as LaCAM3 does (first), or never (off)")
    p.add_argument("--checkpoint", help="GNN-NAR checkpoint for --planner nar (default: the shipped "
                   f"{NAR_CHECKPOINT_NAME})")
    p.add_argument("--acting", choices=ACTING_MODES, default="shielded",
                   help="acting mode for --planner nar and llm_nar (default shielded)")
    add_llm_arguments(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a summary")
    p.add_argument("--plot", metavar="PNG", help="save a picture of the paths")
    p.set_defaults(func=_cmd_solve)


def _instance_from_args(args) -> tuple[MAPFInstance, bool]:
    """The instance and whether it came from MovingAI files (whose rows count from the top)."""
    if args.random is not None:
        if args.map or args.scen:
            raise UsageError("give either --random or --map/--scen, not both")
        return generate_instance(args.random, args.obstacles, args.agents, args.seed), False
    if not (args.map and args.scen):
        raise UsageError("give --map and --scen, or --random SIDE")
    return load_instance(args.map, args.scen, args.agents), True


def rollout_metrics(instance: MAPFInstance, paths: Sequence[Sequence[Cell]]) -> dict:
    """Execute a joint plan in the environment (T_max = 3 x side) and return the paper's metrics."""
    env = MAPFEnv(instance)
    t = 0
    while not env.done:
        env.step(plan_actions(paths, t))
        t += 1
    return env.metrics().as_dict()


def _solve_header(args, instance: MAPFInstance, from_files: bool) -> dict:
    return {
        "planner": args.planner,
        "instance": instance.source,
        # the run's --seed: it seeds the generated instance (--random) and the planner's sampling and LLM
        "seed": args.seed,
        "agents": instance.num_agents,
        "width": instance.grid.width,
        "height": instance.grid.height,
        "coordinates": "movingai (x = column, y = row from the top)" if from_files
        else "map frame (x east, y north, (0, 0) lower left)",
    }


def _solve_rollout(args, instance: MAPFInstance, from_files: bool) -> int:
    """Roll the GNN-NAR or the LLM out on the instance and print what ``--planner cbs`` prints, for its
    executed paths."""
    from ..eval.episodes import paths_of, run_episode

    planner = planner_from_args(args)
    if args.planner == "llm":
        label, short = f"LLM ({args.backend})", f"llm ({args.backend})"
    elif args.planner == "llm_nar":
        label, short = f"LLM-NAR ({args.backend}, {args.acting})", f"llm_nar ({args.backend}, {args.acting})"
    else:
        label, short = f"GNN-NAR ({args.acting})", f"nar ({args.acting})"
    try:
        ep = run_episode(planner, instance)
    finally:
        if hasattr(planner, "close"):
            planner.close()
    paths = paths_of(ep["positions"], instance.goals)
    to_out = (lambda c: list(file_cell(instance.grid, c))) if from_files else (lambda c: list(c))
    solved = bool(ep["csr"])
    out = _solve_header(args, instance, from_files)
    out.update({
        "solved": solved,
        # Out of steps: the episode hit T_max before every agent stood on its goal.
        "status": "solved" if solved else "time_limit",
        "soc": ep["soc"] if solved else None,
        "makespan": ep["makespan"] if solved else None,
        "lower_bound": lower_bound(instance),
        "runtime_s": round(ep["wall_s"], 6),
        "nodes_expanded": 0,   # no search
        "nodes_generated": 0,
        "paths": [[to_out(c) for c in p] for p in paths],
        "success_rate": ep["success_rate"],
        "average_step": ep["average_step"],
        "steps": ep["steps"],
        "t_max": ep["t_max"],
        "acting": args.acting if args.planner in ("nar", "llm_nar") else None,
        "inference_ms_p50": ep["planner_ms"]["p50"],
        "inference_ms_p95": ep["planner_ms"]["p95"],
        "executed_collisions": ep["executed_collisions"],
        "rule_fixes": ep["planner_invalid"] + ep["planner_reverted"],
    })
    if args.planner in ("llm", "llm_nar"):
        out.update(planner.stats())
    if args.plot:
        from ..eval.plots import plot_paths

        plot_paths(instance, paths, args.plot,
                   title=f"{label}, {instance.num_agents} agents, {instance.source}: success "
                         f"{ep['success_rate']:.0%}, average step {ep['average_step']:.3f}")
    if args.json:
        print(f"seed: {out['seed']}", file=sys.stderr)
        print(json.dumps(out))
    else:
        p50 = out["inference_ms_p50"]
        print(f"seed {out['seed']}  instance {instance.source}  agents {instance.num_agents}  "
              f"map {instance.grid.width}x{instance.grid.height}")
        print(f"planner {short}  status {out['status']}  steps {ep['steps']} (T_max {ep['t_max']})  "
              f"inference p50 {'-' if p50 is None else f'{p50:.2f}'} ms")
        print(f"success rate {ep['success_rate']:.2%}  average step {ep['average_step']:.4f}  "
              f"executed collisions {ep['executed_collisions']}")
        if solved:
            print(f"sum of costs {ep['soc']} (lower bound {out['lower_bound']})  makespan {ep['makespan']}")
        if args.plot:
            print(f"paths drawn to {args.plot}")
    return 0 if solved else 1


def _cmd_solve(args) -> int:
    instance, from_files = _instance_from_args(args)
    if args.planner in ("nar", "llm", "llm_nar"):
        return _solve_rollout(args, instance, from_files)
    if args.planner in ("lacam", "lacam_nar"):
        from ..core.lacam import LaCAMOptions, solve_lacam

        options = LaCAMOptions(time_limit_s=args.time_limit, anytime=not args.first_solution,
                               seed=args.seed, scatter=args.scatter)
        if args.planner == "lacam_nar":
            from ..planners.lacam import solve_lacam_nar

            result = solve_lacam_nar(instance, options, args.checkpoint)
        else:
            result = solve_lacam(instance, options)
    else:
        result = solve_cbs(instance, CBSOptions(time_limit_s=args.time_limit))
    to_out = (lambda c: list(file_cell(instance.grid, c))) if from_files else (lambda c: list(c))
    out = _solve_header(args, instance, from_files)
    out.update({
        "solved": result.solved,
        "status": result.status,
        "soc": result.soc,
        "makespan": result.makespan,
        "lower_bound": lower_bound(instance),
        "runtime_s": round(result.runtime_s, 6),
        "nodes_expanded": getattr(result, "nodes_expanded", getattr(result, "iterations", 0)),
        "nodes_generated": result.nodes_generated,
        "paths": [[to_out(c) for c in p] for p in result.paths] if result.paths else None,
    })
    if args.planner in ("lacam", "lacam_nar"):
        out.update({"first_solution_s": None if result.first_solution_s is None else round(result.first_solution_s, 6),
                    "first_soc": result.first_soc, "optimal": result.optimal,
                    "refinement_rounds": result.stats.get("lns", {}).get("rounds", 0),
                    "second_soc": (result.stats.get("scatter") or {}).get("second_soc")})
        closest = result.stats.get("closest")
        if not result.solved and closest is not None:
            # Where the search got stuck: the configuration of least h it reached (bench/lacam_stuck.py draws it).
            out["closest"] = {"h": closest["h"], "robots_away": closest["away"],
                              "after_s": round(closest["seconds"], 6)}
    if result.solved:
        m = rollout_metrics(instance, result.paths)
        out.update({"success_rate": m["success_rate"], "average_step": m["average_step"],
                    "steps": m["steps"], "t_max": m["t_max"]})
    if args.plot and result.solved:
        from ..eval.plots import plot_paths

        label = {"cbs": "CBS", "lacam": "LaCAM*", "lacam_nar": "LaCAM* + GNN-NAR"}[args.planner]
        plot_paths(instance, result.paths, args.plot,
                   title=f"{label}, {instance.num_agents} agents, {instance.source} (SOC {result.soc})")
    if args.json:
        print(f"seed: {out['seed']}", file=sys.stderr)
        print(json.dumps(out))
    else:
        print(f"seed {out['seed']}  instance {instance.source}  agents {instance.num_agents}  "
              f"map {instance.grid.width}x{instance.grid.height}")
        print(f"planner {args.planner}  status {result.status}  runtime {1000 * result.runtime_s:.1f} ms  "
              f"HL nodes {result.nodes_generated}")
        if args.planner in ("lacam", "lacam_nar") and result.solved:
            print(f"first plan after {1000 * result.first_solution_s:.1f} ms: sum of costs {result.first_soc}")
            if out["second_soc"] is not None:
                print(f"best-of-10 PIBT searches: sum of costs {out['second_soc']}")
        if "closest" in out:
            c = out["closest"]
            print(f"no plan: nearest the goals after {c['after_s']:.1f} s, {c['robots_away']} of "
                  f"{instance.num_agents} robots away from their goals (sum of distances {c['h']})")
        if result.solved:
            print(f"sum of costs {result.soc} (lower bound {out['lower_bound']})  makespan {result.makespan}")
            print(f"success rate {out['success_rate']:.2%}  average step {out['average_step']:.4f}  "
                  f"(T_max {out['t_max']})")
        if args.plot and result.solved:
            print(f"paths drawn to {args.plot}")
    return 0 if result.solved else 1
