"""POGEMA as the judge: our lifelong planners in POGEMA's own lifelong environment, scored by its avg_throughput.

    make pogema && source scripts/env.sh
    .venv-pogema/bin/python bench/pogema/judge.py bench/pogema/lifelong/01-random.yaml \\
        bench/pogema/lifelong/01-random-maps.yaml --planner pibt --agents 8,64 --first 8
    .venv-pogema/bin/python bench/pogema/judge.py EXP.yaml MAPS.yaml --planner lacam -- --commit 5 --time-limit 0.2

EXPERIMENT.yaml is a pogema-benchmark experiment file as published: its ``environment`` block holds
``num_agents``, ``map_name`` and ``seed`` (each a value or ``{grid_search: [...]}``) and GridConfig fields
(``on_target: restart``, ``max_episode_steps``, ``observation_type``, ``collision_system``); ``name`` and
``with_animation`` are ignored, and so are the other blocks (algorithms, results_views). MAPS.yaml maps a map
name to its text. Per agent count, the first ``--first`` (map, seed) pairs of the grid in file order run.

This script runs under .venv-pogema (POGEMA 1.4.0 pins numpy 1.26 and pydantic 1) and imports nothing of
llm_nar_ros: each step's actions come from ``llm-nar policy-server`` (or ``--server CMD``), a subprocess
spoken to in JSON lines; arguments after ``--`` go to it. It converts POGEMA's cells, (row, col) with row 0 on
top, to the server's (x, y) with y to the north; the action indices (stay, up, down, left, right) are the same.

Beside POGEMA's figure it counts executed collisions itself (two agents in one cell, or two swapping cells)
and the moves POGEMA did not execute as asked (a planner whose rules differ from POGEMA's would show there).
Each finished episode is one line of DIR/episodes.jsonl (default out/pogema/<set>-<planner>, or
bench/results/pogema/<set>-<planner> with --record); a rerun skips those. It prints a table by agent count with
the published RHCR / Follower / MATS-LP figures beside ours (published.json: their means over the same
episodes as ours, and the best mean over all they ran), and ends with one JSON line keyed by agent count.
Exit 2: a bad experiment or maps file, an agent count not in it, a server that dies.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import queue
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import yaml
from tqdm import tqdm

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
RECORD = ROOT / "bench" / "results"
PUBLISHED = HERE / "published.json"

GRID_KEYS = ("num_agents", "map_name", "seed")               # a value or {grid_search: [...]}
CONFIG_KEYS = ("on_target", "max_episode_steps", "observation_type", "collision_system")
IGNORED_KEYS = ("name", "with_animation")
REQUIRED_KEYS = ("num_agents", "map_name", "seed", "max_episode_steps", "on_target")
# POGEMA's moves in (row, col), by action index: stay, up (row - 1), down, left (col - 1), right.
MOVES = ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1))


class JudgeError(Exception):
    """What stops the judge with exit 2: its message names the file, key or process at fault."""


# -- the experiment ------------------------------------------------------------------------------------------
def _read_yaml(path: Path, what: str):
    try:
        return yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise JudgeError(f"{what} {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise JudgeError(f"{what} {path}: not YAML ({exc})") from None


def load_experiment(path: Path) -> tuple[dict, dict]:
    """(the GridConfig fields, {num_agents, map_name, seed: their values in file order}) of an experiment file."""
    doc = _read_yaml(path, "experiment")
    env = doc.get("environment") if isinstance(doc, dict) else None
    if not isinstance(env, dict):
        raise JudgeError(f"{path}: environment: missing (a pogema-benchmark experiment has an environment block)")
    fixed, grid = {}, {}
    for key, value in env.items():
        where = f"{path}: environment.{key}"
        if key in IGNORED_KEYS:
            continue
        if key not in GRID_KEYS + CONFIG_KEYS:
            raise JudgeError(f"{where}: unknown key (known: {', '.join(GRID_KEYS + CONFIG_KEYS + IGNORED_KEYS)})")
        if isinstance(value, dict):
            if key not in GRID_KEYS or set(value) != {"grid_search"} or not isinstance(value["grid_search"], list):
                raise JudgeError(f"{where}: expected a value" + (" or {grid_search: [...]}" if key in GRID_KEYS
                                                                 else " (grid_search: only over "
                                                                 f"{', '.join(GRID_KEYS)})"))
            values = value["grid_search"]
            if not values:
                raise JudgeError(f"{where}: grid_search is empty")
        else:
            values = [value]
        if key in GRID_KEYS:
            grid[key] = values
        else:
            fixed[key] = value
    for key in REQUIRED_KEYS:
        if key not in grid and key not in fixed:
            raise JudgeError(f"{path}: environment.{key}: missing")
    _check_values(path, grid, fixed)
    return fixed, grid


def _check_values(path: Path, grid: dict, fixed: dict) -> None:
    def whole(v, low):
        return isinstance(v, int) and not isinstance(v, bool) and v >= low

    for key, low in (("num_agents", 1), ("seed", 0)):
        bad = [v for v in grid[key] if not whole(v, low)]
        if bad:
            raise JudgeError(f"{path}: environment.{key}: expected whole numbers >= {low}, got {bad[0]!r}")
    if not all(isinstance(v, str) for v in grid["map_name"]):
        raise JudgeError(f"{path}: environment.map_name: expected map names")
    if not whole(fixed["max_episode_steps"], 1):
        raise JudgeError(f"{path}: environment.max_episode_steps: expected a whole number >= 1, "
                         f"got {fixed['max_episode_steps']!r}")
    if fixed["on_target"] != "restart":
        raise JudgeError(f"{path}: environment.on_target: the judge scores lifelong runs ('restart'), "
                         f"got {fixed['on_target']!r}")


def load_maps(path: Path) -> dict[str, str]:
    doc = _read_yaml(path, "maps")
    if not isinstance(doc, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in doc.items()):
        raise JudgeError(f"maps {path}: expected a mapping of map name to map text")
    return doc


def select_episodes(grid: dict, agents: list[int] | None, first: int | None) -> dict[int, list[tuple[str, int]]]:
    """Per agent count (file order, or --agents' order), its first ``first`` (map, seed) pairs in file order."""
    counts = grid["num_agents"]
    if agents:
        missing = [n for n in agents if n not in counts]
        if missing:
            raise JudgeError(f"--agents {missing[0]}: not in the experiment's num_agents {counts}")
        counts = agents
    pairs = list(itertools.product(grid["map_name"], grid["seed"]))[:first]
    return {n: pairs for n in counts}


def grid_config(fixed: dict, maps: dict, map_name: str, num_agents: int, seed: int, where: str):
    from pogema import GridConfig

    if map_name not in maps:
        raise JudgeError(f"{where}: environment.map_name: {map_name!r} is not in the maps file "
                         f"({len(maps)} maps, e.g. {next(iter(maps), '-')!r})")
    try:
        return GridConfig(map=maps[map_name], num_agents=num_agents, seed=seed, **fixed)
    except ValueError as exc:   # pydantic 1's ValidationError, whose errors() name the field
        if not hasattr(exc, "errors"):
            raise JudgeError(f"{where}: {exc} (map {map_name}, {num_agents} agents, seed {seed})") from None
        err = exc.errors()[0]
        key = ".".join(str(p) for p in err["loc"])
        raise JudgeError(f"{where}: environment.{key}: {err['msg']} (map {map_name}, {num_agents} agents, "
                         f"seed {seed})") from None


# -- the planner process --------------------------------------------------------------------------------------
class PolicyServer:
    """``llm-nar policy-server`` as a subprocess: one request line in, one reply line out. Its stderr goes to a
    log file whose tail is quoted when it dies; ``close`` (also on an interrupt) leaves no process behind."""

    def __init__(self, command: list[str], log: Path, reply_timeout_s: float):
        self.command, self.log_path, self.reply_timeout_s = command, log, reply_timeout_s
        self.log = open(log, "ab")
        self.log.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} {shlex.join(command)}\n".encode())
        self.log.flush()
        try:
            self.proc = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.log,
                                         text=True, bufsize=1)
        except OSError as exc:
            self.log.close()
            raise JudgeError(f"server {shlex.join(command)}: cannot start ({exc.strerror})") from None
        self.replies: queue.Queue = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.replies.put(line)
        self.replies.put(None)   # EOF: the server is gone

    def stderr_tail(self, lines: int = 15) -> str:
        self.log.flush()
        tail = self.log_path.read_text(errors="replace").splitlines()[-lines:]
        return "\n".join("    " + t for t in tail)

    def _died(self, why: str) -> JudgeError:
        try:
            rc = self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            rc = None
        return JudgeError(f"server {shlex.join(self.command)}: {why}" + (f" (exit {rc})" if rc is not None else "")
                          + f"; the tail of its stderr ({self.log_path}):\n{self.stderr_tail()}")

    def request(self, message: dict) -> dict:
        try:
            self.proc.stdin.write(json.dumps(message) + "\n")
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError):
            raise self._died("died (its stdin is closed)") from None
        try:
            line = self.replies.get(timeout=self.reply_timeout_s)
        except queue.Empty:
            raise self._died(f"no reply to {message['op']!r} within {self.reply_timeout_s:g} s") from None
        if line is None:
            raise self._died(f"died before answering {message['op']!r}")
        try:
            reply = json.loads(line)
        except json.JSONDecodeError:
            raise self._died(f"answered {message['op']!r} with a line that is not JSON: {line.strip()[:200]!r}") \
                from None
        if not isinstance(reply, dict):
            raise self._died(f"answered {message['op']!r} with {line.strip()[:200]!r}, not a JSON object")
        if "error" in reply:
            raise JudgeError(f"server {shlex.join(self.command)} refused {message['op']!r}: {reply['error']}")
        return reply

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write(json.dumps({"op": "close"}) + "\n")
                self.proc.stdin.close()
                self.proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                pass
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()


# -- one episode ----------------------------------------------------------------------------------------------
def to_ours(cells, height: int) -> list[list[int]]:
    """POGEMA's (row, col), row 0 on top, to our [x, y], y to the north."""
    return [[int(c), height - 1 - int(r)] for r, c in cells]


def executed_collisions(before, after) -> int:
    """Pairs of agents in one cell after a step, plus pairs that swapped cells in it."""
    n = len(before)
    cells: dict[tuple, int] = {}
    for p in after:
        cells[tuple(p)] = cells.get(tuple(p), 0) + 1
    vertex = sum(k * (k - 1) // 2 for k in cells.values())
    came_from = {tuple(before[i]): i for i in range(n)}
    swaps = 0
    for i in range(n):
        j = came_from.get(tuple(after[i]))
        if j is not None and j > i and tuple(after[j]) == tuple(before[i]) and tuple(before[i]) != tuple(after[i]):
            swaps += 1
    return vertex + swaps


def check_actions(reply: dict, n: int) -> list[int]:
    actions = reply.get("actions")
    if (not isinstance(actions, list) or len(actions) != n
            or not all(isinstance(a, int) and not isinstance(a, bool) and 0 <= a < len(MOVES) for a in actions)):
        raise JudgeError(f"server: 'act' reply holds no {n} actions in 0..4: {json.dumps(reply)[:200]}")
    return actions


def run_episode(server: PolicyServer, config) -> dict:
    from pogema import pogema_v0

    env = pogema_v0(grid_config=config)
    env.reset()
    grid = env.unwrapped.grid
    obstacles = np.asarray(grid.get_obstacles(ignore_borders=True))
    height = obstacles.shape[0]
    rows = ["".join("@" if v else "." for v in row) for row in obstacles]
    n = config.num_agents
    server.request({"op": "reset", "rows": rows, "agents": to_ours(grid.get_agents_xy(ignore_borders=True), height)})
    plan_times, collisions, not_executed, step, t0 = [], 0, 0, 0, time.perf_counter()
    while True:
        before = grid.get_agents_xy(ignore_borders=True)
        targets = grid.get_targets_xy(ignore_borders=True)
        reply = server.request({"op": "act", "step": step, "agents": to_ours(before, height),
                                "goals": to_ours(targets, height)})
        actions = check_actions(reply, n)
        plan_times.append(float(reply.get("plan_time_s", math.nan)))
        _, _, terminated, truncated, infos = env.step(list(actions))   # POGEMA rewrites the list it is given
        after = grid.get_agents_xy(ignore_borders=True)
        collisions += executed_collisions(before, after)
        not_executed += sum((a[0] - b[0], a[1] - b[1]) != MOVES[m] for b, a, m in zip(before, after, actions))
        step += 1
        if all(terminated) or all(truncated):
            break
    times = np.asarray(plan_times)
    return {"avg_throughput": float(infos[0]["metrics"]["avg_throughput"]), "steps": step,
            "plan_time_p50_s": float(np.percentile(times, 50)), "plan_time_p95_s": float(np.percentile(times, 95)),
            "plan_time_max_s": float(times.max()), "plan_times_s": [round(t, 5) for t in plan_times],
            "executed_collisions": collisions, "moves_not_executed": not_executed,
            "wall_s": round(time.perf_counter() - t0, 3)}


# -- results --------------------------------------------------------------------------------------------------
def out_dir(args, set_name: str) -> Path:
    """--out (not inside bench/results/ without --record), else out/pogema/<set>-<planner> or, with --record,
    bench/results/pogema/<set>-<planner> (bench/record.py: measuring and recording are apart)."""
    name = f"{set_name}-{args.planner}"
    if args.out is not None:
        path = Path(args.out)
        inside = path.resolve() == RECORD or RECORD in path.resolve().parents
        if inside and not args.record:
            raise JudgeError(f"--out {args.out}: bench/results/ is the record; add --record to write into it")
    else:
        path = (RECORD if args.record else ROOT / "out") / "pogema" / name
    path.mkdir(parents=True, exist_ok=True)
    return path


def load_done(path: Path, run: dict) -> dict[tuple, dict]:
    """The finished episodes of episodes.jsonl by (agents, map, seed). A torn last line (an interrupted
    write) is cut off; episodes of another planner, seed or server are refused: they would mix."""
    if not path.exists():
        return {}
    text = path.read_text()
    if text and not text.endswith("\n"):
        text = text[:text.rfind("\n") + 1]
        path.write_text(text)
    done = {}
    for number, line in enumerate(text.splitlines(), 1):
        rec = json.loads(line)
        other = {k: rec.get(k) for k in run if rec.get(k) != run[k]}
        if other:
            mine = {k: run[k] for k in other}
            raise JudgeError(f"{path}:{number}: an episode of {other}, not of this run's {mine}; give another --out")
        done[(rec["num_agents"], rec["map_name"], rec["seed"])] = rec
    return done


def summarise(records: list[dict]) -> dict:
    times = np.concatenate([np.asarray(r["plan_times_s"], float) for r in records])
    return {"avg_throughput": float(np.mean([r["avg_throughput"] for r in records])), "episodes": len(records),
            "plan_time_p95_s": float(np.percentile(times, 95)), "plan_time_max_s": float(times.max()),
            "executed_collisions": int(sum(r["executed_collisions"] for r in records)),
            "moves_not_executed": int(sum(r["moves_not_executed"] for r in records))}


def published_beside(set_name: str, n: int, pairs: list[tuple[str, int]]) -> dict:
    """The published figures of one agent count: each method's mean over the same (map, seed) episodes as ours
    (``same``, with how many of them it ran: MATS-LP has 50 of the 128 warehouse seeds) and over all it ran
    (``all``). Empty for a set published.json does not hold."""
    published = json.loads(PUBLISHED.read_text())
    cell = published["sets"].get(set_name)
    if cell is None or str(n) not in cell["mean"]:
        return {}
    index = {tuple(p): i for i, p in enumerate(cell["episodes"])}
    same, ran = {}, {}
    for method in published["methods"]:
        figures = cell["avg_throughput"][method][str(n)]
        have = [figures[index[tuple(p)]] for p in pairs if tuple(p) in index]
        have = [f for f in have if f is not None]
        if have:
            same[method], ran[method] = sum(have) / len(have), len(have)
    return {"same": same, "same_episodes": ran, "all": cell["mean"][str(n)]}


def print_table(set_name: str, planner: str, summary: dict[int, dict], published: dict[int, dict]) -> None:
    methods = json.loads(PUBLISHED.read_text())["methods"]
    print(f"POGEMA {set_name}: avg_throughput, mean over the episodes run; the published methods on the same "
          f"episodes, and the best of them over all they ran (bench/pogema/published.json)")
    head = (f"| agents | episodes | {planner} | " + " | ".join(methods)
            + " | best, same episodes | best, all episodes | plan p95 (s) | collisions |")
    print(head)
    print("|" + "---|" * (head.count("|") - 1))

    def best(figures: dict) -> str:
        return "-" if not figures else "{1:.3f} ({0})".format(*max(figures.items(), key=lambda kv: kv[1]))

    for n, s in summary.items():
        pub = published.get(n, {})
        same, ran = pub.get("same", {}), pub.get("same_episodes", {})
        cells = [("-" if m not in same else f"{same[m]:.3f}" + ("" if ran[m] == s["episodes"] else
                                                               f" ({ran[m]} of {s['episodes']})")) for m in methods]
        print(f"| {n} | {s['episodes']} | {s['avg_throughput']:.3f} | " + " | ".join(cells)
              + f" | {best(same)} | {best(pub.get('all', {}))} | {s['plan_time_p95_s']:.4f} | "
              f"{s['executed_collisions']} |")


# -- the command ----------------------------------------------------------------------------------------------
def _agent_counts(text: str) -> list[int]:
    try:
        counts = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected agent counts separated by commas, got {text!r}") from None
    if not counts or min(counts) < 1:
        raise argparse.ArgumentTypeError(f"expected agent counts of at least 1, got {text!r}")
    return counts


def _positive(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number of at least 1, got {text!r}")
    return int(text)


def parse_args(argv: list[str]) -> argparse.Namespace:
    own, server_args = (argv[:argv.index("--")], argv[argv.index("--") + 1:]) if "--" in argv else (argv, [])
    ap = argparse.ArgumentParser(prog="judge.py", description=__doc__.split("\n\n")[0],
                                 epilog="Arguments after -- go to the policy server (e.g. -- --commit 5).")
    ap.add_argument("experiment", type=Path, help="pogema-benchmark experiment file (e.g. 01-random.yaml)")
    ap.add_argument("maps", type=Path, help="its maps file (e.g. 01-random-maps.yaml)")
    ap.add_argument("--planner", required=True, help="the server's --planner (pibt, nar, llm_nar, lacam, ...)")
    ap.add_argument("--agents", type=_agent_counts, help="agent counts to run, e.g. 8,64 (default: all of the file)")
    ap.add_argument("--first", type=_positive, help="per agent count, the first K (map, seed) pairs in file order "
                    "(default: all)")
    ap.add_argument("--seed", type=int, default=0, help="the planner's seed (the server's --seed; default 0)")
    ap.add_argument("--out", help="results directory (default out/pogema/<set>-<planner>; resumed when it exists)")
    ap.add_argument("--record", action="store_true", help="write into bench/results/pogema/<set>-<planner>, the "
                    "record")
    ap.add_argument("--server", default="llm-nar policy-server",
                    help="the policy server command (default: %(default)s, llm-nar from PATH: source scripts/env.sh)")
    ap.add_argument("--reply-timeout", type=float, default=600.0, metavar="S",
                    help="longest wait for one reply of the server (default %(default)g s)")
    ap.add_argument("--workers", type=_positive, default=1, help="episodes on a local Dask cluster of N worker "
                    "processes, each with its own policy server (default 1: serially, one server)")
    ap.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="episodes on the Dask cluster of this scheduler "
                    "(its workers run under .venv-pogema with `llm-nar` on PATH); --workers is then ignored")
    args = ap.parse_args(own)
    args.server_args = server_args
    return args


def server_command(args) -> list[str]:
    command = shlex.split(args.server)
    if not command:
        raise JudgeError("--server: empty command")
    if shutil.which(command[0]) is None:
        raise JudgeError(f"--server: {command[0]!r} is not on PATH (source scripts/env.sh after make build, "
                         "or give --server CMD)")
    return command + ["--planner", args.planner, "--seed", str(args.seed)] + args.server_args


def judge(args) -> int:
    fixed, grid = load_experiment(args.experiment)
    maps = load_maps(args.maps)
    selected = select_episodes(grid, args.agents, args.first)
    # Every configuration is checked before the first episode runs: a bad key stops the run at once.
    configs = {(n, m, s): grid_config(fixed, maps, m, n, s, str(args.experiment))
               for n, pairs in selected.items() for m, s in pairs}
    set_name = args.experiment.stem
    out = out_dir(args, set_name)
    command = server_command(args)
    run = {"set": set_name, "planner": args.planner, "planner_seed": args.seed, "server_args": args.server_args}
    episodes_path = out / "episodes.jsonl"
    done = load_done(episodes_path, run)
    todo = [key for key in configs if key not in done]
    print(f"judge: {set_name}, planner {args.planner}: {len(configs)} episodes, {len(configs) - len(todo)} already "
          f"in {episodes_path}", file=sys.stderr)
    if todo and (args.scheduler or (args.workers > 1 and len(todo) > 1)):
        with open(episodes_path, "a") as sink, tqdm(total=len(todo), desc=f"{set_name} {args.planner}", unit="ep",
                                                    file=sys.stderr, dynamic_ncols=True) as bar:
            from judge_dask import episodes_on_dask   # bench/pogema/judge_dask.py: imported only for Dask

            for key, result in episodes_on_dask(args, command, out, [(k, configs[k]) for k in todo], JudgeError):
                n, m, s = key
                rec = {**run, "num_agents": n, "map_name": m, "seed": s,
                       **{k: fixed[k] for k in CONFIG_KEYS if k in fixed}, **result}
                sink.write(json.dumps(rec) + "\n")
                sink.flush()
                done[key] = rec
                bar.set_postfix_str(f"{n} agents, {m}, seed {s}")
                bar.update(1)
    elif todo:
        server = PolicyServer(command, out / "server.log", args.reply_timeout)
        try:
            with open(episodes_path, "a") as sink, tqdm(todo, desc=f"{set_name} {args.planner}", unit="ep",
                                                        file=sys.stderr, dynamic_ncols=True) as bar:
                for n, m, s in bar:
                    bar.set_postfix_str(f"{n} agents, {m}, seed {s}")
                    rec = {**run, "num_agents": n, "map_name": m, "seed": s,
                           **{k: fixed[k] for k in CONFIG_KEYS if k in fixed},
                           **run_episode(server, configs[n, m, s])}
                    sink.write(json.dumps(rec) + "\n")
                    sink.flush()
                    done[n, m, s] = rec
        finally:
            server.close()
    summary = {n: summarise([done[n, m, s] for m, s in pairs]) for n, pairs in selected.items()}
    published = {n: published_beside(set_name, n, pairs) for n, pairs in selected.items()}
    print_table(set_name, args.planner, summary, published)
    print(json.dumps({str(n): {**s, "published_same_episodes": published[n].get("same", {})}
                      for n, s in summary.items()}))
    return 0


def _interrupt(signum, frame):
    # SIGTERM ends the run as Ctrl-C does: the finally blocks close the server.
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        return judge(args)
    except JudgeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: the finished episodes are kept; run the same command again to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
