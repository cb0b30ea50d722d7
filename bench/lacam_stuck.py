#!/usr/bin/env python3
"""Where LaCAM* gets stuck when it finds no plan: the configuration nearest the goals that its search reached.

Runs `lacam`'s search for a first plan (``anytime=False``) on one cell for ``--time`` seconds. When it finds none,
it reports the configuration of least h (sum of distances to the goals) the search reached (``LaCAM.closest``):
when it got there, how many robots were still away from their goals, how far, and how crowded their
neighbourhood was (free cells within ``--radius`` steps of a robot away, and how many of them empty) against the
whole map. The picture shows that configuration: robots away in red, robots on their goals in grey, empty cells
white, cut cells (networkx ``articulation_points`` over the free cells) marked. Writes ``lacam-stuck.md`` and
``.png``.

    python bench/lacam_stuck.py --cell room-32-32-4-512a --time 30 --record
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import deque

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import networkx as nx  # noqa: E402
import numpy as np  # noqa: E402

from llm_nar_ros.core.lacam import LaCAM, LaCAMOptions  # noqa: E402
from llm_nar_ros.core.plan import lower_bound  # noqa: E402
from llm_nar_ros.eval.evaluate import select_cells  # noqa: E402
from record import add_out_arguments, out_path  # noqa: E402  (bench/record.py)


def near(adj, sources, radius: int) -> set[int]:
    """Cells within ``radius`` steps of any source (breadth first over the free cells)."""
    seen = {v: 0 for v in sources}
    queue = deque(sources)
    while queue:
        v = queue.popleft()
        if seen[v] == radius:
            continue
        for u in adj[v]:
            if u not in seen:
                seen[u] = seen[v] + 1
                queue.append(u)
    return set(seen)


def stuck_summary(search: LaCAM, radius: int) -> dict:
    """Figures of ``search.closest`` (after a search that found no plan)."""
    grid, q, goals = search.instance.grid, search.closest, search.goals
    adj = grid.adjacency()
    free = [grid.index(c) for c in grid.free_cells()]
    away = [i for i, v in enumerate(q) if v != goals[i]]
    around = near(adj, [q[i] for i in away], radius) if away else set()
    taken = set(q)
    return {"agents": search.n, "free_cells": len(free), "empty_cells": len(free) - search.n,
            "away": len(away), "h": search.closest_stats["h"], "reached_s": search.closest_stats["seconds"],
            "start_h": lower_bound(search.instance),      # h of the start: the sum of shortest paths
            "away_distances": sorted(search.dist[i][q[i]] for i in away), "radius": radius,
            "cells_near_away": len(around), "empty_near_away": sum(1 for v in around if v not in taken)}


def draw(search: LaCAM, title: str, path) -> None:
    grid, q, goals = search.instance.grid, search.closest, search.goals
    W, H = grid.width, grid.height
    img = np.ones((H, W, 3))
    for y in range(H):
        for x in range(W):
            if not grid.is_free((x, y)):
                img[H - 1 - y, x] = (0.1, 0.1, 0.1)
    for i, v in enumerate(q):
        x, y = grid.cell(v)
        img[H - 1 - y, x] = (0.85, 0.15, 0.1) if v != goals[i] else (0.7, 0.7, 0.7)
    graph = nx.Graph((v, u) for v in (grid.index(c) for c in grid.free_cells()) for u in grid.adjacency()[v])
    cuts = [grid.cell(v) for v in nx.articulation_points(graph)]
    fig, ax = plt.subplots(figsize=(7, 7 * H / W + 0.6))
    ax.imshow(img, interpolation="nearest")
    if cuts:
        ax.scatter([x for x, _ in cuts], [H - 1 - y for _, y in cuts], marker="x", s=18, c="tab:blue",
                   label=f"cut cells ({len(cuts)})")
        ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cell", default="room-32-32-4-512a")
    ap.add_argument("--seed", type=int, default=0, help="instance seed; the search is seeded with the same")
    ap.add_argument("--time", type=float, default=30.0, help="seconds for the first plan")
    ap.add_argument("--radius", type=int, default=2, help="steps around a robot away counted as its neighbourhood")
    add_out_arguments(ap, "lacam-stuck.md")
    args = ap.parse_args(argv)
    print(f"seed: {args.seed}", file=sys.stderr)
    cells = select_cells(args.cell)
    if len(cells) != 1:
        ap.error(f"--cell: one cell name, got {args.cell!r}")
    inst = cells[0].instance(args.seed)
    search = LaCAM(inst, LaCAMOptions(time_limit_s=args.time, anytime=False, seed=args.seed))
    result = search.solve()
    out = out_path(args, "lacam-stuck.md", script="lacam_stuck")
    head = [f"# Where LaCAM* gets stuck: {args.cell}, seed {args.seed}, {args.time:g} s", "",
            f"`python bench/lacam_stuck.py --cell {args.cell} --seed {args.seed} --time {args.time:g}`", ""]
    if result.solved:
        text = "\n".join(head + [f"Solved: first plan after {result.first_solution_s:.2f} s, sum of costs "
                                 f"{result.soc:,}; nothing is stuck."]) + "\n"
        out.write_text(text)
        print(text)
        return 0
    s = stuck_summary(search, args.radius)
    far = s["away_distances"]
    title = (f"{args.cell}: {s['away']} of {s['agents']} robots away (red) after {args.time:g} s; "
             f"{s['empty_near_away']} of {s['cells_near_away']} cells near them empty")
    draw(search, title, out.with_suffix(".png"))
    lines = head + [
        f"No plan ({result.status}, {result.iterations:,} iterations, {search.nodes_generated:,} configurations). "
        f"The configuration nearest the goals (h = {s['h']:,}, against {s['start_h']:,} at the start) "
        f"was reached after {s['reached_s']:.1f} s: {s['away']} of {s['agents']} robots away from their goals, "
        f"{far[0] if far else 0}-{far[-1] if far else 0} steps away (median {far[len(far) // 2] if far else 0}).",
        "",
        f"Within {s['radius']} steps of those robots, {s['empty_near_away']} of {s['cells_near_away']} free cells "
        f"are empty; on the whole map {s['empty_cells']} of {s['free_cells']}.", "",
        f"![the configuration nearest the goals]({out.with_suffix('.png').name})", ""]
    text = "\n".join(lines)
    out.write_text(text)
    out.with_suffix(".json").write_text(json.dumps(s, indent=1) + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
