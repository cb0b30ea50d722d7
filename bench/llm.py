#!/usr/bin/env python3
"""Time per step of the embedded LLM backend on episode-like prompt sequences; print and save a table.

Two scenes: 4 agents on 8x8 and 16 agents on 20x20 (10% obstacles, ``generate_instance`` seed 0). The
agents walk along the CBS expert's plan, so every step's prompt differs the way an episode's do. Two
prompt layouts (a local stand-in of the prompt builder, same shape and size):

- ``session``: the conversation the LLM session sends: the system prompt holds the rules and the map
  (rows, legend, obstacle coordinates); each step adds the user turn (agents' positions and goals, agent
  coordinates, the answer request) after the earlier rounds and the model's replies, restarting from the
  system prompt every 5 rounds (the paper's reset, m = 5);
- ``stateless``: the system prompt holds only the rules; every step is one user turn with the whole scene
  (positions first, then the map, the obstacle and agent coordinates): only the rules are a common prefix.

Each configuration is ``layout/cache/decoding[/dtype[/tTHREADS]]``: cache ``warm`` (the prefix cache kept
between steps, as in use) or ``cold`` (reset before every step); decoding ``greedy`` (plain greedy, one
token per forward pass), ``draft`` (the backend's default: greedy with guessed continuations verified in
the same pass; the same text) or ``constrained`` (scaffold forced, each move the best of the five words);
dtype ``fp32`` (default) or ``bf16``; threads (default ``--threads``). It reports p50/p95 of the wall time
per step and where the time goes (prefill vs decode). The session's reply budget is used:
``max_tokens = 8 + 8 * agents``.

    python bench/llm.py                         # -> bench/results/llm.md
    python bench/llm.py --steps 4 --scenes 8x8:4 --configs session/warm/draft,session/cold/draft/bf16/t2
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

from llm_nar_ros.core.cbs import CBSOptions, solve_cbs
from llm_nar_ros.core.instance import generate_instance
from llm_nar_ros.llm.backends.embedded import EmbeddedBackend

TARGETS = {(8, 4): 1.5, (20, 16): 3.0}   # seconds per step (the targets on this 2-core machine)
RULES = ("You are the path planner of a team of robots (agents) on a grid map: a multi-agent path finding "
         "solver. Each step you choose one move for every agent so that every agent reaches its goal in as "
         "few steps as possible.\n"
         "Moves: up (y + 1), down (y - 1), left (x - 1), right (x + 1), stay.\n"
         "Rules: an agent cannot leave the map or enter an obstacle; two agents cannot enter the same cell "
         "and cannot swap cells. An agent on its goal should stay.\n"
         "Answer with exactly one line per agent, in order, and nothing else, for example:\n"
         "Agent 1: up\nAgent 2: stay")
# The answer request of the prompt builder (``prompts.step_prompt``); SmolLM2 answers "Agent i: <move>" lines
# to it (after a short preamble), where "Answer with one line per agent: ..." makes it echo the scene.
ANSWER = "Give the next move of each of the {n} agents, one line each: Agent i: up, down, left, right or stay."
DEFAULT_CONFIGS = ("session/warm/draft,session/cold/draft,session/warm/greedy,session/warm/constrained,"
                   "stateless/warm/constrained,session/warm/draft/bf16,session/warm/constrained/bf16,"
                   "session/warm/constrained/fp32/t2")
DTYPES = {"fp32": "float32", "bf16": "bfloat16"}


def _c(cell) -> str:
    return f"({cell[0]}, {cell[1]})"


def map_block(grid) -> str:
    w, h = grid.width, grid.height
    obstacles = " ".join(_c(c) for c in sorted(grid.obstacles(), key=lambda c: (c[1], c[0]))) or "none"
    return "\n".join([
        f"The map has {w} columns and {h} rows, top row (y = {h - 1}) first; '@' is an obstacle, '.' a free "
        f"cell; x counts from 0 at the left edge, y from 0 at the bottom edge.",
        *grid.to_rows(),
        f"The coordinates of the obstacles: {obstacles}.",
    ])


def scene_lines(positions, goals) -> list[str]:
    return [f"Agent {i} is at {_c(p)}, wants to go to {_c(g)}." for i, (p, g) in enumerate(zip(positions, goals), 1)]


def stateless_messages(grid, positions, goals) -> list[dict]:
    user = "\n".join([*scene_lines(positions, goals), map_block(grid),
                      "The coordinates of the agents: " + " ".join(_c(p) for p in positions) + ".",
                      ANSWER.format(n=len(positions))])
    return [{"role": "system", "content": RULES}, {"role": "user", "content": user}]


def session_user(positions, goals, step: int, t_max: int) -> dict:
    return {"role": "user", "content": "\n".join([
        f"Step {step} of at most {t_max}.", *scene_lines(positions, goals),
        "The map is the one given above.",
        "The coordinates of the agents: " + " ".join(_c(p) for p in positions) + ".",
                      ANSWER.format(n=len(positions))])}


def expert_positions(inst, steps: int) -> list[list[tuple[int, int]]]:
    res = solve_cbs(inst, CBSOptions(time_limit_s=30.0))
    if not res.solved:
        return [list(inst.starts)] * steps
    return [[tuple(p[min(t, len(p) - 1)]) for p in res.paths] for t in range(steps)]


def calibrate(backend: EmbeddedBackend) -> str:
    """The machine's speed right now (it is shared): a 512-token prefill and 16 one-token passes."""
    import torch
    backend.reset_cache()
    ids = [1000 + (7 * i) % 30000 for i in range(512)]
    with torch.inference_mode():
        torch.set_num_threads(backend.threads)
        t0 = time.perf_counter()
        backend._forward(ids)
        t1 = time.perf_counter()
        for i in range(16):
            backend._forward([ids[i]])
        t2 = time.perf_counter()
    backend.reset_cache()
    return f"512-token prefill {t1 - t0:.2f} s, one-token pass {1000 * (t2 - t1) / 16:.0f} ms"


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


def run_config(backend: EmbeddedBackend, inst, positions, layout: str, cache: str, decoding: str,
               rounds_per_session: int = 5) -> dict:
    backend.draft = decoding in ("draft", "constrained")
    backend.constrained_moves = decoding == "constrained"
    backend.reset_cache()
    n, goals, t_max = inst.num_agents, list(inst.goals), inst.t_max
    system = {"role": "system", "content": RULES + "\n\n" + map_block(inst.grid)}
    history: list[dict] = []
    rows = []
    for step, pos in enumerate(positions):
        if layout == "session":
            if len(history) >= 2 * rounds_per_session:
                history = []
            user = session_user(pos, goals, step, t_max)
            messages = [system, *history, user]
        else:
            messages = stateless_messages(inst.grid, pos, goals)
        if cache == "cold":
            backend.reset_cache()
        r = backend.chat(messages, max_tokens=8 + 8 * n, stop_after_agents=n)
        if layout == "session":
            history += [user, {"role": "assistant", "content": r.text}]
        m = r.meta
        rows.append({"step": step, "latency_s": r.latency_s, "prompt_tokens": r.prompt_tokens,
                     "cached_tokens": m["cached_tokens"], "prefill_tokens": m["prefill_tokens"],
                     "prefill_s": m["prefill_s"], "decode_s": m["decode_s"], "reply_tokens": r.completion_tokens,
                     "forward_passes": m["forward_passes"], "finish": m["finish_reason"],
                     "agents_answered": sum(f"Agent {i}:" in r.text for i in range(1, n + 1)), "text": r.text})
    return {"layout": layout, "cache": cache, "decoding": decoding, "steps": rows}


def summarize(res: dict, n: int, target: float | None) -> dict:
    lat = [s["latency_s"] for s in res["steps"]]
    mean = lambda key: statistics.fmean(s[key] for s in res["steps"])  # noqa: E731
    p50 = statistics.median(lat)
    name = f"{res['layout']}/{res['cache']}/{res['decoding']}/{res['dtype']}"
    if res["threads"] != 1:
        name += f"/t{res['threads']}"
    return {"config": name, "p50": p50, "p95": pct(lat, 0.95),
            "prompt": mean("prompt_tokens"), "cached": mean("cached_tokens"), "prefill": mean("prefill_tokens"),
            "prefill_s": mean("prefill_s"), "decode_s": mean("decode_s"), "reply": mean("reply_tokens"),
            "passes": mean("forward_passes"),
            "answered": statistics.fmean(s["agents_answered"] for s in res["steps"]) / n,
            "ok": "" if target is None else ("yes" if p50 <= target else f"no (+{p50 - target:.2f} s)")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=8, help="steps per configuration (default 8)")
    ap.add_argument("--scenes", default="8x8:4,20x20:16", help="SIDExSIDE:AGENTS,... (10%% obstacles)")
    ap.add_argument("--configs", default=DEFAULT_CONFIGS, help="layout/cache/decoding,... (see the docstring)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", default=None, help="a GGUF file or model directory (default: SmolLM2-135M)")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "llm.md")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    backends = {("fp32", args.threads): EmbeddedBackend(model_path=args.model, threads=args.threads,
                                                         seed=args.seed)}
    load_s = time.perf_counter() - t0
    backend = backends[("fp32", args.threads)]
    speed_before = calibrate(backend)
    lines = [f"# Embedded LLM backend: time per step ({backend.model_name}, fp32, {args.threads} thread(s))", "",
             f"`python bench/llm.py --steps {args.steps} --threads {args.threads}` on this 2-core machine "
             f"(shared, so absolute times are noisy). Model load: {load_s:.1f} s "
             f"({'from the safetensors cache' if backend.load_info.get('from_cache') else 'from the GGUF'}).",
             "Per step: p50 / p95 wall time of `chat` over the steps of an expert-driven episode; mean prompt, "
             "cached and prefilled tokens; mean prefill and decode seconds; reply tokens and forward passes; "
             "share of agents with an `Agent i:` line. Target: the issue's limit on the p50.",
             "Rows: layout (`session`: rules + map in the system prompt, earlier rounds kept, reset every 5 rounds; "
             "`stateless`: the whole scene in one user turn) / prefix cache (`warm` kept between steps, `cold` "
             "reset before each) / decoding (`greedy`: one token per pass; `draft`: the default, guessed "
             "continuations verified in the same pass, the same text as greedy; `constrained`: `Agent i:` forced, "
             "each move the best of the five words) / dtype [/ `t2`: 2 threads]. Reply budget: the session's "
             "`8 + 8 * agents` tokens.", ""]
    raw = []
    for spec in args.scenes.split(","):
        side, n = spec.split(":")
        side, n = int(side.split("x")[0]), int(n)
        inst = generate_instance(side, 0.1, n, args.seed)
        positions = expert_positions(inst, args.steps)
        target = TARGETS.get((side, n))
        lines += [f"## {side}x{side}, 10% obstacles, {n} agents (target {target} s per step)" if target else
                  f"## {side}x{side}, 10% obstacles, {n} agents", "",
                  "| layout/cache/decoding/dtype | p50 s | p95 s | prompt | cached | prefilled | prefill s | decode s "
                  "| reply tok | passes | answered | target |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
        for cfg in args.configs.split(","):
            layout, cache, decoding, *rest = cfg.split("/")
            dt = rest[0] if rest else "fp32"
            threads = int(rest[1][1:]) if len(rest) > 1 else args.threads
            if (dt, threads) not in backends:
                backends[(dt, threads)] = EmbeddedBackend(model_path=args.model, threads=threads, seed=args.seed,
                                                          dtype=DTYPES[dt])
            res = run_config(backends[(dt, threads)], inst, positions, layout, cache, decoding)
            res["dtype"], res["threads"] = dt, threads
            s = summarize(res, n, target)
            raw.append({"scene": spec, **res})
            lines.append(f"| {s['config']} | {s['p50']:.2f} | {s['p95']:.2f} | {s['prompt']:.0f} | {s['cached']:.0f} "
                         f"| {s['prefill']:.0f} | {s['prefill_s']:.2f} | {s['decode_s']:.2f} | {s['reply']:.0f} "
                         f"| {s['passes']:.0f} | {100 * s['answered']:.0f}% | {s['ok']} |")
            print(lines[-1], file=sys.stderr, flush=True)
        lines.append("")
        last = raw[-1]["steps"][-1]["text"] if raw else ""
        lines += ["Last reply of the last configuration:", "", "```", last, "```", ""]
    lines += [f"Machine speed (fp32, {args.threads} thread(s)) before the runs: {speed_before}; after: "
              f"{calibrate(backend)}. The machine is shared: with other work running the same code ran "
              "2-3x slower than on the quiet machine (one-token pass about 40 ms there); compare rows of one run, "
              "not across runs.", ""]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    args.out.with_suffix(".jsonl").write_text("".join(json.dumps(r) + "\n" for r in raw))
    print("\n".join(lines))
    for b in backends.values():
        b.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
