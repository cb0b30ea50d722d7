"""The figures of docs/RESULTS.md (matplotlib, Agg): success and average step against the fleet per paper
map, the trajectory episode, the learning curves, the scale suite. Same data, same bytes (no metadata)."""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Optional

from ...core.instance import PAPER_AGENTS
from ..episodes import paths_of
from ..evaluate import EvalCell, paper_cells
from ..paper import AVERAGE_STEP, SUCCESS_RATE
from .results import (CBS, LLM, LLM_NAR, NAR, NAR_GREEDY, OURS, PIBT, TRAJECTORY_CELL, TRAJECTORY_SEED, Results,
                      label_of)
from .scale import recorded_cells
from .figure_files import pyplot as _pyplot, save as _save
from .stats import map_groups, map_label, per_cell

TRAJECTORY_SOURCES = (CBS, NAR, NAR_GREEDY, PIBT, LLM, LLM_NAR)
COLOURS = {CBS.file: "tab:green", NAR.file: "tab:blue", PIBT.file: "tab:orange", LLM.file: "tab:purple",
           LLM_NAR.file: "tab:red", NAR_GREEDY.file: "tab:cyan", "lacam.jsonl": "tab:brown",
           "lacam_nar.jsonl": "tab:pink", "lacam_nar-full-guide.jsonl": "tab:gray"}


def plot_curves(res: Results, out: Path, key: str, paper: dict, ylabel: str) -> Path:
    """``key`` (success or avg_step) against the agent count, one panel per paper map, one line per planner."""
    plt = _pyplot()
    groups = map_groups()
    fig, axes = plt.subplots(len(groups), 3, figsize=(11, 3.2 * len(groups)), squeeze=False, sharey=True)
    cells = paper_cells()
    summaries = [(src, per_cell(res.rows(src), cells)) for src in OURS if res.has(src)]
    for g, (_, maps) in enumerate(groups):
        for k, (side, ratio) in enumerate(maps):
            ax = axes[g][k]
            mine = [EvalCell(side, ratio, n) for n in PAPER_AGENTS]
            for src, summary in summaries:
                pts = [(c.agents, summary[c.name][key]) for c in mine if summary[c.name][key] is not None]
                if pts:
                    ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", ms=3, lw=1.5,
                            color=COLOURS.get(src.file), label=f"{label_of(res, src)} (ours)")
            ax.plot(list(PAPER_AGENTS), [paper["LLM-NAR"][(side, ratio, n)] for n in PAPER_AGENTS], "s--", ms=3,
                    lw=1.3, color="black", label="LLM-NAR (paper)")
            ax.set_title(map_label(side, ratio), fontsize=9)
            ax.set_xticks(list(PAPER_AGENTS))
            ax.set_ylim(-0.03, 1.03)
            ax.grid(True, color="#dddddd", lw=0.5)
            ax.tick_params(labelsize=7)
            if k == 0:
                ax.set_ylabel(ylabel, fontsize=8)
            if g == len(groups) - 1:
                ax.set_xlabel("agents", fontsize=8)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(6, len(labels)), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return _save(fig, out)


def plot_trajectories(res: Results, out: Path) -> Path:
    """One panel per planner: the executed paths of the trajectory episode."""
    from ..plots import draw_paths

    plt = _pyplot()
    instance = TRAJECTORY_CELL.instance(TRAJECTORY_SEED)
    fig, axes = plt.subplots(2, 3, figsize=(12, 8.4), squeeze=False)
    for ax, src in zip(axes.flat, TRAJECTORY_SOURCES):
        rec = next((r for r in res.rows(src) if r["cell"] == TRAJECTORY_CELL.name and r["seed"] == TRAJECTORY_SEED
                    and r.get("positions")), None)
        if rec is None:
            ax.set_axis_off()
            ax.set_title(f"{label_of(res, src)}: not measured", fontsize=8)
            continue
        same_map = [tuple(p) for p in rec["positions"][0]] == [tuple(s) for s in instance.starts]
        title = (f"{label_of(res, src)}: success {rec['success_rate']:.0%}, avg step {rec['average_step']:.3f}, "
                 f"{rec['steps']} steps" + ("" if same_map else "\n(recorded starts differ from the regenerated map)"))
        draw_paths(ax, instance, paths_of(rec["positions"], instance.goals), title, compact=True)
    fig.suptitle(f"{TRAJECTORY_CELL.name}, seed {TRAJECTORY_SEED}", fontsize=10)
    fig.tight_layout()
    return _save(fig, out)


def plot_learning_curves(res: Results, out: Path) -> Path:
    """GNN-NAR (per epoch) and fusion (per step): losses, validation accuracy, the fusion's gates."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.6), squeeze=False)
    nar, fus = res.nar_history, res.fusion_history
    if nar:
        ep = [h.get("epoch", i + 1) for i, h in enumerate(nar)]
        axes[0][0].plot(ep, [h["train_loss"] for h in nar], "o-", label="train")
        axes[0][0].plot(ep, [h["val_loss"] for h in nar], "s-", label="validation")
        axes[0][0].set(xlabel="epoch", ylabel="cross-entropy", title="GNN-NAR loss")
        axes[0][0].legend(fontsize=7)
        axes[0][1].plot(ep, [h["val_acc"] for h in nar], "o-", color="tab:blue")
        axes[0][1].set(xlabel="epoch", ylabel="accuracy vs CBS", title="GNN-NAR validation accuracy")
    else:
        axes[0][0].set_title("GNN-NAR: no history")
    axes[0][2].set_axis_off()
    if fus:
        st = [h["step"] for h in fus]
        axes[1][0].plot(st, [h["train_loss"] for h in fus], "-", label="train")
        axes[1][0].plot(st, [h["val_loss"] for h in fus], "-", label="validation")
        axes[1][0].set_yscale("log")
        axes[1][0].set(xlabel="step", ylabel="cross-entropy", title="fusion loss")
        axes[1][0].legend(fontsize=7)
        axes[1][1].plot(st, [h["val_acc"] for h in fus], "-", label="fusion")
        if all("val_nar_acc" in h for h in fus):
            axes[1][1].plot(st, [h["val_nar_acc"] for h in fus], "--", label="frozen NAR alone")
        axes[1][1].set(xlabel="step", ylabel="accuracy vs CBS", title="fusion validation accuracy")
        axes[1][1].legend(fontsize=7)
        layers = len(fus[-1].get("gates", []))
        for j in range(layers):
            colour = f"C{j}"
            axes[1][2].plot(st, [h["gates"][j][0] for h in fus], "-", color=colour,
                            label=f"layer {j + 1} cross-attention")
            axes[1][2].plot(st, [h["gates"][j][1] for h in fus], ":", color=colour, label=f"layer {j + 1} feed-forward")
        best = min(fus, key=lambda h: h.get("val_loss", float("inf")))["step"]
        for ax in axes[1]:
            ax.axvline(best, color="grey", lw=0.8, ls="--")  # the kept checkpoint
        axes[1][2].set(xlabel="step", ylabel="tanh(gate)", title="fusion gates (0 = closed)")
        axes[1][2].legend(fontsize=6)
    else:
        axes[1][0].set_title("fusion: no history")
    for ax in axes.flat:
        ax.grid(True, color="#dddddd", lw=0.5)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    return _save(fig, out)


def plot_scale(res: Results, out: Path) -> Optional[Path]:
    """Per scale map against the agent count, one line per planner file: success rate (solid) and CSR
    (dashed); time to the first move (search planners: first plan; the others: median step time)."""
    files = res.scale_files()
    if not files:
        return None
    plt = _pyplot()
    recs = [r for f in files for r in res.episodes[f]]
    cells = recorded_cells(recs)
    maps = sorted({c.map_label for c in cells})
    fig, axes = plt.subplots(2, len(maps), figsize=(3.8 * len(maps), 6.4), squeeze=False, sharey="row")
    for f in files:
        summary = per_cell(res.episodes[f], cells)
        name = Path(f).name.split(".")[0]
        colour = COLOURS.get(Path(f).name)  # the same colour per planner as the other figures
        for col, m in enumerate(maps):
            here = [c for c in cells if c.map_label == m and summary[c.name]["episodes"]]
            if not here:
                continue
            xs = [c.agents for c in here]
            ms = 4 if len(xs) > 1 else 6
            axes[0][col].plot(xs, [summary[c.name]["success"] for c in here], "o-", ms=ms, label=name, color=colour)
            axes[0][col].plot(xs, [summary[c.name]["csr"] for c in here], "s--", ms=ms - 1, color=colour, alpha=0.7)
            first = [summary[c.name].get("first_solution_s_max") for c in here]
            cbs = [[r["cbs_runtime_s"] for r in res.episodes[f] if r["cell"] == c.name and r.get("cbs_runtime_s")]
                   for c in here]
            if any(v is not None for v in first):
                times = first
            elif any(cbs):   # CBS plans once, at step 0: its search time, not its (instant) steps
                times = [statistics.median(v) if v else None for v in cbs]
            else:
                times = [None if summary[c.name]["step_ms_p50"] is None else summary[c.name]["step_ms_p50"] / 1000
                         for c in here]
            pts = [(x, t) for x, t in zip(xs, times) if t]
            if pts:
                axes[1][col].plot([p[0] for p in pts], [p[1] for p in pts], "o-", ms=ms, label=name, color=colour)
    for col, m in enumerate(maps):
        axes[0][col].set_title(m, fontsize=9)
        axes[0][col].set_ylim(-0.03, 1.03)
        axes[0][col].legend(fontsize=6)
        for ax in axes[:, col]:
            ax.set_xscale("log", base=2)
            ax.set_xlabel("agents", fontsize=8)
            ax.grid(True, color="#dddddd", lw=0.5)
        axes[1][col].set_yscale("log")
    axes[0][0].set_ylabel("success rate (solid), CSR (dashed)", fontsize=8)
    axes[1][0].set_ylabel("s to the first move: first plan (max;\nCBS: search, median) or one step (p50)", fontsize=8)
    fig.tight_layout()
    return _save(fig, out)


def make_figures(res: Results, figures_dir: Path) -> list[Path]:
    figures_dir = Path(figures_dir)
    made = [plot_curves(res, figures_dir / "success-vs-agents.png", "success", SUCCESS_RATE, "success rate"),
            plot_curves(res, figures_dir / "average-step-vs-agents.png", "avg_step", AVERAGE_STEP, "average step"),
            plot_trajectories(res, figures_dir / f"trajectories-{TRAJECTORY_CELL.name}.png"),
            plot_learning_curves(res, figures_dir / "learning-curves.png")]
    from .execution import plot_execution
    from .lifelong import plot_lifelong

    extra = [plot_scale(res, figures_dir / "scale-success.png"),
             plot_lifelong(res, figures_dir / "lifelong-throughput.png"),
             plot_execution(res, figures_dir / "execution.png")]
    return made + [p for p in extra if p]

