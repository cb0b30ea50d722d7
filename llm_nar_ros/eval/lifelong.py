"""A lifelong run: a planner on a stream of tasks for a number of steps, with metrics, LoRR-like output, a
throughput plot, a progress bar, and snapshots to resume from.

``run_lifelong`` owns the loop: ask the planner (timed), step the environment, count. Every ``snapshot_every``
steps it pickles the environment and the planner into ``out/snapshot.pkl``; a second call with the same
``out`` goes on from there. A planner that cannot be pickled (llm_nar: an LLM backend holds threads and a
model) is reset at the snapshot's state instead, and the metrics say so (``resumed_planner_reset``).
"""

from __future__ import annotations

import json
import pickle
import time
from pathlib import Path
from typing import Optional

import numpy as np

from ..core.lifelong_env import LifelongEnv
from ..core.lorr import cell_location

SNAPSHOT = "snapshot.pkl"
SNAPSHOT_FORMAT = 1


def _percentile(values, q) -> Optional[float]:
    return round(float(np.percentile(values, q)), 6) if len(values) else None


def lifelong_metrics(env: LifelongEnv, plan_times: list[float], step_s: float = 1.0) -> dict:
    """The summary of a run so far (``step_s``: seconds of robot time one step stands for, LoRR's 1 s)."""
    c = env.counters
    steps = max(c.steps, 1)
    return {
        "steps": c.steps,
        "robots": env.num_robots,
        "tasks_finished": c.tasks_finished,
        "errands_finished": c.errands_finished,
        "throughput_per_step": round(c.tasks_finished / steps, 6),
        "throughput_per_hour": round(c.tasks_finished / steps * 3600.0 / step_s, 1),
        "plan_time_p50_s": _percentile(plan_times, 50),
        "plan_time_p95_s": _percentile(plan_times, 95),
        "plan_time_max_s": round(max(plan_times), 6) if plan_times else None,
        "idle_share": round(c.idle_robot_steps / (steps * env.num_robots), 6),
        "task_latency_p50_steps": _percentile(c.latencies, 50),
        "task_latency_p95_steps": _percentile(c.latencies, 95),
        "executed_collisions": c.executed_collisions,
        "invalid_moves": c.invalid,
        "reverted_moves": c.reverted,
        "tasks_refused": len(env.source.refused),
    }


ACTION_MODEL = "MAPF (holonomic: up, down, left, right, wait)"


def lorr_task(grid, task_id, released: int, errands) -> list:
    """One row of LoRR's ``tasks``: [id, step released, [row, col, row, col, ...]] (row 0 on top)."""
    seq = []
    for x, y in errands:
        seq += [grid.height - 1 - y, x]
    return [task_id, released, seq]


def lorr_start(grid, starts) -> dict:
    """LoRR's ``start`` ([row, col] per robot, row 0 on top) and our ``startLocations`` (row * width + col)."""
    return {"start": [[grid.height - 1 - y, x] for x, y in starts],
            "startLocations": [cell_location(grid, s) for s in starts]}


def lorr_output(env: LifelongEnv, plan_times: list[float]) -> dict:
    """The run in LoRR's output shape, where it applies. Locations are LoRR's ``row * width + col`` (row 0 on
    top); the action model is holonomic (up/down/left/right/wait), not LoRR's turn-aware MAPF_T."""
    grid = env.grid
    c = env.counters
    tasks = [lorr_task(grid, t.id, t.released, t.errands) for t in env.source.revealed]
    errors = [[-1, robot, -1, step, "invalid move (became wait)"] for step, robot in env.invalid_log]
    return {
        "actionModel": ACTION_MODEL,
        "teamSize": env.num_robots,
        **lorr_start(grid, env.starts),
        "numTaskFinished": c.tasks_finished,
        "sumOfCost": c.steps * env.num_robots - c.idle_robot_steps,
        "makespan": c.steps,
        "plannerTimes": [round(t, 6) for t in plan_times],
        "errors": errors,
        "numPlannerErrors": len(errors) + c.executed_collisions,
        "events": c.events,
        "tasks": tasks,
    }


def plot_throughput(finished_per_step: list[int], out: Path, title: str, window: int = 50,
                    finished_at_s: Optional[list[float]] = None) -> Path:
    """Tasks per step (moving mean) and tasks finished, over steps; with ``finished_at_s`` (the graph: the graph
    time, seconds from the start, of each finished task) a third panel, tasks finished over graph minutes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = np.asarray(finished_per_step, float)
    t = np.arange(1, len(f) + 1)
    if finished_at_s is None:
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.2))
    else:
        fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(13, 3.2))
        minutes = np.sort(np.asarray(finished_at_s, float)) / 60.0
        a3.step(np.concatenate([[0.0], minutes]), np.arange(len(minutes) + 1), where="post", lw=1.5)
        a3.set_xlabel("graph time (min)")
        a3.set_ylabel("tasks finished")
    w = max(1, min(window, len(f)))
    moving = np.convolve(f, np.ones(w) / w, mode="valid") if len(f) else f
    a1.plot(t[w - 1:], moving, lw=1.5)
    a1.set_xlabel("step")
    a1.set_ylabel(f"tasks per step ({w}-step mean)")
    a2.plot(t, np.cumsum(f), lw=1.5)
    a2.set_xlabel("step")
    a2.set_ylabel("tasks finished")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=110, metadata={"Title": title})  # the title readable without OCR
    plt.close(fig)
    return out


def _save(out: Path, state: dict) -> None:
    tmp = out / (SNAPSHOT + ".tmp")
    with open(tmp, "wb") as f:
        pickle.dump(state, f)
    tmp.replace(out / SNAPSHOT)


def run_lifelong(env: LifelongEnv, planner, steps: int, out: Optional[Path], *, label: str = "", seed: int = 0,
                 snapshot_every: int = 50, progress: bool = True, step_s: float = 1.0) -> dict:
    """Run ``planner`` (``reset``/``act``) on ``env`` until ``steps`` steps; returns the metrics. Writes
    ``out/lorr_output.json``, ``out/metrics.json`` and ``out/throughput.png`` at the end."""
    from tqdm import tqdm

    plan_times: list[float] = []
    resumed_at, planner_reset = 0, False
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        snap = out / SNAPSHOT
        if snap.exists():
            with open(snap, "rb") as f:
                state = pickle.load(f)
            if state.get("format") != SNAPSHOT_FORMAT or state.get("label") != label:
                raise ValueError(f"{snap}: a snapshot of another run ({state.get('label')!r}); use another --out")
            env, plan_times, resumed_at = state["env"], state["plan_times"], state["env"].counters.steps
            if state.get("planner") is not None:
                planner = state["planner"]
            else:
                planner.reset(env.grid, env.positions)
                planner_reset = True
    if resumed_at == 0 and not (out is not None and (out / SNAPSHOT).exists()):
        planner.reset(env.grid, env.starts)
    picklable = True
    with tqdm(total=steps, initial=min(resumed_at, steps), desc=f"lifelong {label}", unit="step",
              disable=not progress) as bar:
        while env.counters.steps < steps:
            t0 = time.perf_counter()
            actions = planner.act(env.positions, env.goals(), env.step_count)
            plan_times.append(time.perf_counter() - t0)
            env.step(actions)
            bar.update(1)
            bar.set_postfix(tasks=env.counters.tasks_finished, refresh=False)
            if out is not None and snapshot_every and env.counters.steps % snapshot_every == 0:
                state = {"format": SNAPSHOT_FORMAT, "label": label, "env": env, "plan_times": plan_times,
                         "planner": planner if picklable else None}
                try:
                    _save(out, state)
                except (TypeError, pickle.PicklingError, AttributeError):
                    picklable = False
                    _save(out, {**state, "planner": None})
    metrics = lifelong_metrics(env, plan_times, step_s)
    metrics.update({"seed": seed, "resumed_at_step": resumed_at, "resumed_planner_reset": planner_reset})
    if hasattr(planner, "stats"):
        metrics["planner_stats"] = planner.stats()
    if out is not None:
        (out / "lorr_output.json").write_text(json.dumps(lorr_output(env, plan_times)))
        (out / "metrics.json").write_text(json.dumps(metrics, indent=1))
        plot_throughput(env.counters.finished_per_step, out / "throughput.png",
                        f"{label}: {metrics['tasks_finished']} tasks in {metrics['steps']} steps "
                        f"({metrics['throughput_per_step']:.3f} per step)")
    return metrics
