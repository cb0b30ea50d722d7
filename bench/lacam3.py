#!/usr/bin/env python3
"""LaCAM3 (Okumura 2024, C++, github Kei18/lacam3 commit 1a269b7, default settings) on one of our MAPF instances.

``run_lacam3`` writes a ``MAPFInstance`` as a MovingAI ``.map`` / ``.scen`` pair, runs the binary that
``bench/build_lacam3.sh`` builds (``.cache/lacam3/src/build/main``), reads its result file back into our cells,
recomputes the sum of costs in our convention and replays the plan with ``core.plan.check_plan``.

    python bench/lacam3.py --cell random-32-32-10-32a --seed 0 --time 3

Facts about the binary, from its source: ``-t`` is read with ``std::stoi`` (whole seconds: 2.5 -> 2), so the
limit is rounded up here; its result file gives ``x`` = column and ``y`` = text row counted from the TOP (our
``y`` counts to the north); ``comp_time`` and ``comp_time_initial_solution`` (time to the first solution) are
whole milliseconds since its deadline started (after reading the files, before its pre-processing); its
``soc`` counts like ours (sum over agents of the last arrival on the goal), while ``cost_initial_solution`` is
the first plan's sum of loss (steps not resting on the goal), not its sum of costs.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import tempfile
import time
from pathlib import Path

from llm_nar_ros.core.grid import Cell
from llm_nar_ros.core.instance import MAPFInstance
from llm_nar_ros.core.movingai import write_map, write_scen
from llm_nar_ros.core.plan import check_plan

DEFAULT_BINARY = str(Path(__file__).resolve().parents[1] / ".cache" / "lacam3" / "src" / "build" / "main")
_CELL = re.compile(r"\((\d+),(\d+)\)")


def _parse_result(text: str) -> tuple[dict[str, str], list[list[tuple[int, int]]]]:
    """The ``key=value`` lines before ``solution=``, and the configurations after it (file coordinates)."""
    info: dict[str, str] = {}
    configs: list[list[tuple[int, int]]] = []
    lines = iter(text.splitlines())
    for line in lines:
        if line.strip() == "solution=":
            break
        key, sep, value = line.partition("=")
        if sep:
            info[key.strip()] = value.strip()
    for line in lines:
        t, sep, body = line.partition(":")
        if not sep:
            continue
        if int(t) != len(configs):
            raise ValueError(f"LaCAM3 result: timestep {t} out of order (expected {len(configs)})")
        configs.append([(int(x), int(y)) for x, y in _CELL.findall(body)])
    return info, configs


def _paths(instance: MAPFInstance, configs: list[list[tuple[int, int]]]) -> list[list[Cell]]:
    """Per-agent paths in our cells, each trimmed after its last arrival on the goal."""
    height = instance.grid.height
    paths = []
    for i, goal in enumerate(instance.goals):
        path = [(x, height - 1 - y) for x, y in (config[i] for config in configs)]
        end = len(path) - 1
        while end > 0 and path[end - 1] == goal:
            end -= 1
        paths.append(path[:end + 1])
    return paths


def run_lacam3(instance: MAPFInstance, time_limit_s: float, binary: str, seed: int = 0, workdir=None) -> dict:
    """Run LaCAM3 on ``instance`` for ``time_limit_s`` (rounded up to whole seconds) with solver seed ``seed``.

    Returns ``solved``, ``soc`` / ``makespan`` (our convention, from the parsed plan; None when unsolved),
    ``soc_lacam3`` / ``makespan_lacam3`` (its own figures), ``first_solution_s`` and ``runtime_s`` (as LaCAM3
    measures them; None / its total when it found no plan), ``wall_s`` (the whole subprocess), ``paths`` (per
    agent, our cells, trimmed), ``time_limit_s`` (the whole seconds passed) and ``command``. ``workdir``: where
    the .map/.scen/result files go (kept); a temporary directory when None. An invalid plan raises RuntimeError.
    """
    limit = max(1, math.ceil(time_limit_s - 1e-9))
    n = instance.num_agents
    with tempfile.TemporaryDirectory(prefix="lacam3-") as tmp:
        work = Path(workdir) if workdir is not None else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        map_path, scen_path, out_path = work / "instance.map", work / "instance.scen", work / "result.txt"
        out_path.unlink(missing_ok=True)
        write_map(instance.grid, map_path)
        write_scen(scen_path, instance.grid, list(instance.starts), list(instance.goals), map_name="instance.map")
        command = [str(binary), "--map", str(map_path), "--scen", str(scen_path), "--num", str(n),
                   "--time_limit_sec", str(limit), "--seed", str(seed), "--verbose", "1", "--output", str(out_path)]
        t0 = time.perf_counter()
        proc = subprocess.run(command, capture_output=True, text=True, timeout=limit + 120, check=False)
        wall_s = time.perf_counter() - t0
        if proc.returncode != 0 or not out_path.exists():
            raise RuntimeError(f"LaCAM3 exited {proc.returncode} on {instance.source or 'the instance'}: "
                               f"{(proc.stdout + proc.stderr)[-2000:]}")
        info, configs = _parse_result(out_path.read_text())
    if int(info.get("agents", -1)) != n:
        raise RuntimeError(f"LaCAM3 read {info.get('agents')} agents, the instance has {n}")
    solved = info.get("solved") == "1" and bool(configs)
    first_ms = float(info.get("comp_time_initial_solution", -1))
    result = {
        "solved": solved, "soc": None, "makespan": None,
        "soc_lacam3": int(info["soc"]), "makespan_lacam3": int(info["makespan"]),
        "first_solution_s": first_ms / 1000 if first_ms >= 0 else None,
        "runtime_s": float(info["comp_time"]) / 1000, "wall_s": wall_s, "paths": [],
        "time_limit_s": limit, "seed": seed, "command": command,
    }
    if not solved:
        return result
    if any(len(config) != n for config in configs):
        raise RuntimeError(f"LaCAM3 result: a configuration without {n} agents")
    paths = _paths(instance, configs)
    problems = check_plan(instance, paths)
    if problems:
        raise RuntimeError(f"LaCAM3's plan fails check_plan: {problems[:5]}")
    result.update(soc=sum(len(p) - 1 for p in paths), makespan=max(len(p) - 1 for p in paths), paths=paths)
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cell", default="random-32-32-10-32a", help="one cell name (as evaluate --cells)")
    ap.add_argument("--seed", type=int, default=0, help="instance seed (EvalCell.instance)")
    ap.add_argument("--lacam-seed", type=int, default=0, help="LaCAM3's own seed (-s)")
    ap.add_argument("--time", type=float, default=3.0, help="time limit, seconds (whole seconds)")
    ap.add_argument("--binary", default=DEFAULT_BINARY, help="LaCAM3 executable (bench/build_lacam3.sh)")
    ap.add_argument("--workdir", default=None, help="keep the .map/.scen/result files here")
    args = ap.parse_args()

    from llm_nar_ros.core.plan import lower_bound
    from llm_nar_ros.eval.evaluate import select_cells

    cells = select_cells(args.cell)
    if len(cells) != 1:
        ap.error(f"--cell: one cell name, got {args.cell!r}")
    instance = cells[0].instance(args.seed)
    res = run_lacam3(instance, args.time, args.binary, seed=args.lacam_seed, workdir=args.workdir)
    summary = {k: v for k, v in res.items() if k != "paths"}
    summary.update(cell=args.cell, instance_seed=args.seed, agents=instance.num_agents,
                   lower_bound=lower_bound(instance), check_plan="ok" if res["solved"] else "unsolved")
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
