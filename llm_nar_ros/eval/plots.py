"""Pictures a person would rather look at than read: MAPF paths on the map."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from ..core.grid import Cell
from ..core.instance import MAPFInstance


def draw_paths(ax, instance: MAPFInstance, paths: Sequence[Sequence[Cell]], title: str = "",
               compact: bool = False) -> None:
    """Draw the map (obstacles dark), every agent's path, start (circle) and goal (star) on ``ax``.

    ``compact`` is for a panel among several (thinner lines, smaller marks, a tick every 5 cells, no labels)."""
    import matplotlib.pyplot as plt

    grid = instance.grid
    # imshow with origin="lower" puts y = 0 at the bottom: the map frame of DESIGN.md.
    ax.imshow(grid.blocked, cmap="Greys", origin="lower", vmin=0, vmax=1.4,
              extent=(-0.5, grid.width - 0.5, -0.5, grid.height - 0.5))
    cmap = plt.get_cmap("tab20" if len(paths) > 10 else "tab10")
    lw, start_ms, goal_ms = (1.6, 6, 10) if compact else (2, 9, 15)
    for i, path in enumerate(paths):
        colour = cmap(i % cmap.N)
        jitter = (i / max(1, len(paths)) - 0.5) * 0.25  # separate overlapping path segments a little
        xs = [c[0] + jitter for c in path]
        ys = [c[1] + jitter for c in path]
        ax.plot(xs, ys, "-", color=colour, lw=lw, alpha=0.85)
        ax.plot(path[0][0], path[0][1], "o", color=colour, ms=start_ms, mec="black")
        ax.plot(instance.goals[i][0], instance.goals[i][1], "*", color=colour, ms=goal_ms, mec="black")
        if not compact:
            ax.annotate(str(i), path[0], ha="center", va="center", fontsize=7, color="white", weight="bold")
    step = 5 if compact else 1
    ax.set_xticks(range(0, grid.width, step))
    ax.set_yticks(range(0, grid.height, step))
    ax.tick_params(labelsize=6)
    ax.set_xlim(-0.5, grid.width - 0.5)
    ax.set_ylim(-0.5, grid.height - 0.5)
    if compact:
        ax.set_title(title, fontsize=8)
        return
    ax.set_xlabel("x (cells, east)")
    ax.set_ylabel("y (cells, north)")
    ax.set_title(title or f"{len(paths)} agents on {grid.width}x{grid.height}")
    ax.grid(True, color="#dddddd", lw=0.5)
    ax.set_axisbelow(True)


def plot_paths(instance: MAPFInstance, paths: Sequence[Sequence[Cell]], out: str | Path, title: str = "") -> Path:
    """``draw_paths`` on a figure of its own, saved as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = instance.grid
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    size = max(4.0, min(10.0, 0.35 * max(grid.width, grid.height)))
    fig, ax = plt.subplots(figsize=(size, size))
    draw_paths(ax, instance, paths, title)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_tracks(config, tracks: dict, out: str | Path, title: str = "", goals: bool = True) -> Path:
    """Draw the robots' measured (mocap) tracks in metres over the grid, with start and (``goals``: the episode's,
    not a lifelong run's) goal cells."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = config.grid
    cs = grid.cell_size
    ox, oy = grid.origin
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(max(4.0, min(10.0, 0.8 * grid.width)), max(3.5, min(10.0, 0.8 * grid.height))))
    ax.imshow(grid.blocked, cmap="Greys", origin="lower", vmin=0, vmax=1.4,
              extent=(ox, ox + grid.width * cs, oy, oy + grid.height * cs))
    cmap = plt.get_cmap("tab10")
    for i, robot in enumerate(config.robots):
        colour = cmap(i % 10)
        pts = tracks.get(robot) or []
        if pts:
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "-", color=colour, lw=1.5, label=robot)
        sx, sy = grid.cell_centre(config.starts[i])
        ax.plot(sx, sy, "o", color=colour, ms=9, mec="black")
        if goals:
            gx, gy = grid.cell_centre(config.goals[i])
            ax.plot(gx, gy, "*", color=colour, ms=15, mec="black")
    # A grid line per cell; tick labels only every few cells on a big map (they would overlap).
    every = max(1, (max(grid.width, grid.height) + 15) // 16)
    ax.set_xticks([ox + k * cs for k in range(grid.width + 1)])
    ax.set_yticks([oy + k * cs for k in range(grid.height + 1)])
    ax.set_xticklabels([f"{ox + k * cs:g}" if k % every == 0 else "" for k in range(grid.width + 1)])
    ax.set_yticklabels([f"{oy + k * cs:g}" if k % every == 0 else "" for k in range(grid.height + 1)])
    ax.grid(True, color="#bbbbbb", lw=0.6)
    ax.set_xlabel("x (m, map frame)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or "mocap tracks")
    if len(config.robots) <= 24:  # beyond, a legend is a column of names nobody reads
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(out, dpi=110, metadata={"Title": ax.get_title()})  # the title readable without OCR
    plt.close(fig)
    return out


def plot_eval_curves(rows: Sequence[dict], out: str | Path, title: str = "", label: str = "ours") -> Path:
    """Success rate (top) and average step (bottom) against the agent count, one column per map.

    ``rows``: one dict per cell with ``map``, ``agents``, ``success``, ``avg_step`` and, where known,
    ``paper_success``, ``paper_avg_step`` (drawn dashed: the paper's LLM-NAR row) and ``cbs_avg_step``
    (dotted: the CBS optimum of the same instances).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    maps: list[str] = []
    for r in rows:
        if r["map"] not in maps:
            maps.append(r["map"])
    ncol = max(1, len(maps))
    fig, axes = plt.subplots(2, ncol, figsize=(2.7 * ncol + 0.8, 5.4), squeeze=False, sharey="row")
    for c, name in enumerate(maps):
        cell_rows = sorted((r for r in rows if r["map"] == name), key=lambda r: r["agents"])
        xs = [r["agents"] for r in cell_rows]
        for row_i, (key, paper_key, ylabel) in enumerate((("success", "paper_success", "success rate"),
                                                          ("avg_step", "paper_avg_step", "average step"))):
            ax = axes[row_i][c]
            ax.plot(xs, [r[key] for r in cell_rows], "o-", color="tab:blue", lw=1.8, ms=4, label=label)
            px = [(r["agents"], r[paper_key]) for r in cell_rows if r.get(paper_key) is not None]
            if px:
                ax.plot([p[0] for p in px], [p[1] for p in px], "s--", color="tab:red", lw=1.4, ms=3,
                        label="paper LLM-NAR")
            if key == "avg_step":
                cx = [(r["agents"], r["cbs_avg_step"]) for r in cell_rows if r.get("cbs_avg_step") is not None]
                if cx:
                    ax.plot([p[0] for p in cx], [p[1] for p in cx], "^:", color="tab:green", lw=1.4, ms=3,
                            label="CBS optimum")
            ax.set_ylim(-0.03, 1.03)
            ax.set_xticks(xs)
            ax.tick_params(labelsize=7)
            ax.grid(True, color="#dddddd", lw=0.5)
            if row_i == 0:
                ax.set_title(name, fontsize=9)
            else:
                ax.set_xlabel("agents", fontsize=8)
            if c == 0:
                ax.set_ylabel(ylabel, fontsize=8)
    handles, labels = {}, {}
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
            labels[lab] = lab
    fig.legend(list(handles.values()), list(labels), loc="lower center", ncol=len(handles), fontsize=8,
               frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 0.97 if title else 1))
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
