"""``llm-nar make-params``: the per-map ROS 2 params files (the paper's settings, its robot room, or a MovingAI map)."""

from __future__ import annotations

from ..core.instance import MAPFInstance, generate_instance
from .argtypes import UsageError, nonnegative_int, positive_float, positive_int

# The params files of params/: the paper's six settings (one seeded instance each) and its robot room.
PAPER_PARAMS = ((8, 0.0, 4), (20, 0.0, 8), (28, 0.0, 8), (8, 0.1, 4), (16, 0.1, 8), (20, 0.1, 10))


def add_make_params(sub) -> None:
    p = sub.add_parser("make-params", help="write the per-map ROS 2 params files",
                       description="Write params/<map>_agents-<N>.yaml for the paper's six settings (seeded "
                                   "instances) and params/room-5x4_agents-4.yaml for its 5x4 robot room; with "
                                   "--map, one file for a fleet of --agents robots on a MovingAI map (starts "
                                   "and goals from --scen, else seeded random ones, as the scale suite).")
    p.add_argument("--out", default="params", help="directory (default params/)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="instance seed (default 0)")
    p.add_argument("--cell-size", type=positive_float, default=0.5, help="cell edge in metres for the paper maps")
    p.add_argument("--map", help="a MovingAI .map: write one params file for it (needs --agents)")
    p.add_argument("--scen", help="with --map: the MovingAI .scen whose first --agents agents are used")
    p.add_argument("--agents", type=positive_int, help="with --map: the fleet size (robots limo1..limoN); with "
                   "--lorr: the first N robots of its agent file instead of its teamSize")
    p.add_argument("--lorr", metavar="PROBLEM", help="a LoRR problem JSON: one lifelong params file for its map and "
                   "start cells (scripts/bringup.sh ... --lifelong --tasks PROBLEM runs its tasks)")
    p.add_argument("--lifelong", action="store_true", help="with --map: a lifelong params file, the starts drawn "
                   "exactly as `llm-nar lifelong --map MAP --agents N --seed S` draws them")
    p.set_defaults(func=_cmd_make_params)


def _cmd_make_params(args) -> int:
    from pathlib import Path

    from ..core.grid import GridMap
    from ..core.params_file import params_document, write_params

    print(f"seed {args.seed}")
    out = Path(args.out)
    if args.scen and not args.map:
        raise UsageError("make-params: --scen needs --map")
    if args.lorr:
        from ..core.lorr import read_lorr_problem

        if args.map:
            raise UsageError("make-params: give --lorr or --map, not both")
        prob = read_lorr_problem(args.lorr, team_size=args.agents)
        inst = MAPFInstance(prob.grid, prob.starts, prob.starts, source=Path(args.lorr).stem)
        robots = [f"limo{i + 1}" for i in range(len(prob.starts))]
        doc = params_document(inst, robots, args.cell_size, mode="lifelong")
        path = write_params(out / f"{Path(args.lorr).stem}_lifelong.yaml", doc,
                            f"{Path(args.lorr).name}: its map and {len(robots)} start cells, lifelong (tasks from "
                            f"the problem's task file through task_manager); written by `llm-nar make-params --lorr`")
        print(f"wrote {path}")
        return 0
    if args.map:
        import numpy as np

        from ..core.instance import load_instance, random_instance
        from ..core.movingai import read_map

        if args.agents is None:
            raise UsageError("make-params: --map needs --agents")
        if args.lifelong:
            from .lifelong import load_map

            if args.scen:
                raise UsageError("make-params: --lifelong draws its starts (--seed); --scen does not apply")
            grid = load_map(args.map)
            starts = random_instance(grid, args.agents, np.random.default_rng(args.seed), source=args.map).starts
            inst = MAPFInstance(grid, starts, starts, source=f"{Path(args.map).stem}-{args.agents}a-seed{args.seed}")
            doc = params_document(inst, [f"limo{i + 1}" for i in range(args.agents)], args.cell_size, mode="lifelong")
            path = write_params(out / f"{Path(args.map).stem}_agents-{args.agents}_lifelong.yaml", doc,
                                f"{Path(args.map).name}, {args.agents} robots, lifelong; starts drawn with seed "
                                f"{args.seed} as `llm-nar lifelong --map` draws them; written by `llm-nar "
                                "make-params --map --lifelong`")
            print(f"wrote {path}")
            return 0
        if args.scen:
            inst = load_instance(args.map, args.scen, args.agents)
            how = f"the first {args.agents} agents of {Path(args.scen).name}"
        else:
            grid = read_map(args.map)
            inst = random_instance(grid, args.agents, np.random.default_rng(args.seed),
                                   source=f"{Path(args.map).stem}-{args.agents}a-seed{args.seed}")
            how = f"random starts and goals, seed {args.seed}"
        doc = params_document(inst, [f"limo{i + 1}" for i in range(args.agents)], args.cell_size)
        path = write_params(out / f"{Path(args.map).stem}_agents-{args.agents}.yaml", doc,
                            f"{Path(args.map).name}, {args.agents} robots ({how}); written by `llm-nar "
                            f"make-params --map`; the expert plans with LaCAM* where CBS gives up")
        print(f"wrote {path}")
        return 0
    for side, ratio, n in PAPER_PARAMS:
        inst = generate_instance(side, ratio, n, args.seed)
        name = f"{'empty' if ratio == 0 else 'random'}-{side}-{side}{'' if ratio == 0 else f'-{round(ratio * 100)}'}"
        doc = params_document(inst, [f"limo{i + 1}" for i in range(n)], args.cell_size)
        path = write_params(out / f"{name}_agents-{n}.yaml", doc,
                            f"{inst.source}: {n} robots; written by `llm-nar make-params --seed {args.seed}`")
        print(f"wrote {path}")
    # The paper's robot room: 5 x 4 cells, 4 LIMO robots crossing to the opposite corners.
    room = MAPFInstance(GridMap.empty(5, 4, name="room-5x4"), ((0, 0), (4, 0), (0, 3), (4, 3)),
                        ((4, 3), (0, 3), (4, 0), (0, 0)), source="room-5x4")
    doc = params_document(room, ["limo1", "limo2", "limo3", "limo4"], 0.6)
    path = write_params(out / "room-5x4_agents-4.yaml", doc,
                        "the paper's 5x4 robot room with 4 LIMO robots; written by `llm-nar make-params`")
    print(f"wrote {path}")
    return 0
