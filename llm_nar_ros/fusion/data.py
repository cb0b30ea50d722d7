"""The fusion's training set: ``llm-nar collect-llm`` shards joined with the frozen GNN-NAR's view of each state.

Per state: Theta (the LLM side, sliced to the kind asked for), X_L and the NAR's logits (recomputed here from
the positions by the frozen NAR; the instance comes back from ``generate_instance`` and the seed), the
communication graph (the NAR's adjacency, the fusion's cross-attention mask), the CBS actions (labels) and
the LLM's own parsed actions (for the LLM-alone accuracy). States whose CBS label is missing (``labelled``
false) are dropped. Groups hold the states of one agent count, so a batch is one tensor.

An "execution case" is one episode (one instance). Validation cases are those whose seed is a multiple of
``val_every`` (the training's split); ``max_cases`` caps the training cases (the paper trains on 100), taken
round-robin over the cells so that a small budget still covers every setting; validation cases are all kept.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
import torch

from ..core.errors import LlmNarError
from ..core.instance import generate_instance, parse_cell_name
from ..llm.theta import ONEHOT_WIDTH, THETA_KINDS
from ..nar.features import GoalDistances, state_features


class FusionDataError(LlmNarError):
    """A dataset that is missing, empty, or of another Theta kind than asked for."""


def slice_theta(theta: np.ndarray, stored_kind: str, kind: str) -> np.ndarray:
    """The ``kind`` part of Theta stored as ``stored_kind`` (``both``: onehot, hidden; ``all``: onehot, dist,
    hidden)."""
    if kind not in THETA_KINDS:
        raise FusionDataError(f"theta kind {kind!r} unknown (known: {', '.join(THETA_KINDS)})")
    if kind == stored_kind:
        return theta
    w = ONEHOT_WIDTH
    parts = {"both": {"onehot": (0, w), "hidden": (w, None)},
             "all": {"onehot": (0, w), "dist": (w, 2 * w), "hidden": (2 * w, None)}}.get(stored_kind, {})
    if kind == "both" and stored_kind == "all":
        return np.concatenate([theta[..., :w], theta[..., 2 * w:]], axis=-1)
    if kind in parts:
        a, b = parts[kind]
        return theta[..., a:b]
    raise FusionDataError(f"the dataset holds Theta {stored_kind!r}; {kind!r} needs a dataset collected with "
                          f"--theta {kind}, both or all")


@dataclass
class Group:
    """States of one agent count: arrays over S states and N agents."""

    agents: int
    theta: np.ndarray        # (S, N, W) float32
    x_l: np.ndarray          # (S, N, D) float32
    nar_logits: np.ndarray   # (S, N, 5) float32
    adj: np.ndarray          # (S, N, N) bool (self included)
    labels: np.ndarray       # (S, N) int64: CBS actions
    llm_actions: np.ndarray  # (S, N) int64
    instance: np.ndarray     # (S,) int: seed (an execution case)
    source: np.ndarray       # (S,) str: cbs or llm

    def take(self, idx: np.ndarray) -> "Group":
        return Group(self.agents, *(getattr(self, k)[idx] for k in (
            "theta", "x_l", "nar_logits", "adj", "labels", "llm_actions", "instance", "source")))

    def tensors(self, idx: np.ndarray) -> tuple[torch.Tensor, ...]:
        return (torch.from_numpy(self.theta[idx]), torch.from_numpy(self.x_l[idx]), torch.from_numpy(self.adj[idx]),
                torch.from_numpy(self.labels[idx]))


def nar_view(nar_model, spec, instance, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """X_L (S, N, D), logits (S, N, 5) and adjacency (S, N, N) of the frozen NAR for the states of one instance."""
    dist = GoalDistances(instance.grid, instance.goals)
    fov, adj = zip(*(state_features(instance.grid, [tuple(p) for p in pos], instance.goals, spec, dist)
                     for pos in positions))
    fov_t, adj_t = torch.from_numpy(np.stack(fov)), torch.from_numpy(np.stack(adj))
    with torch.inference_mode():
        logits, x_l = nar_model(fov_t, adj_t)
    eye = np.eye(adj_t.shape[1], dtype=bool)[None]
    return x_l.numpy(), logits.numpy(), (adj_t.numpy() > 0) | eye


def load_fusion_data(roots: Sequence[str | Path], nar_model, kind: str, max_cases: int = 0,
                     sources: Optional[Sequence[str]] = None, progress: bool = True,
                     val_every: int = 5) -> tuple[list[Group], dict]:
    """(groups by agent count, info) from one or more collect-llm directories."""
    from tqdm import tqdm

    shards = []
    info = {"roots": [str(r) for r in roots], "theta_kind": kind}
    for root in roots:
        root = Path(root)
        mf = root / "manifest.json"
        if not mf.is_file():
            raise FusionDataError(f"{root}: no manifest.json (run llm-nar collect-llm --out {root})")
        manifest = json.loads(mf.read_text())
        for s in manifest["shards"]:
            if sources and s["source"] not in sources:
                continue
            shards.append((root, manifest, s))
        info.setdefault("backend", manifest.get("backend"))
    # cases: (source, cell, seed), the first max_cases by seed order within the listing
    per_case: list[tuple] = []
    for root, manifest, s in shards:
        with np.load(root / s["file"]) as z:
            d = {k: z[k] for k in z.files}
        if not len(d["step"]):
            continue
        theta = slice_theta(d["theta"].astype(np.float32), manifest["theta_kind"], kind)
        for seed in np.unique(d["instance"]):
            m = (d["instance"] == seed) & d["labelled"]
            if m.any():
                per_case.append((s["source"], s["cell"], int(seed), {k: d[k][m] for k in d if k != "theta"},
                                 theta[m]))
    if not per_case:
        raise FusionDataError(f"no labelled states in {', '.join(map(str, roots))}")
    val_cases = [c for c in per_case if c[2] % val_every == 0]
    train_cases = [c for c in per_case if c[2] % val_every != 0]
    if max_cases and len(train_cases) > max_cases:
        by_cell: dict[str, list] = {}
        for c in train_cases:
            by_cell.setdefault(f"{c[0]}/{c[1]}", []).append(c)
        order, i = [], 0
        while len(order) < max_cases:
            for cases in by_cell.values():
                if i < len(cases) and len(order) < max_cases:
                    order.append(cases[i])
            i += 1
        train_cases = order
    per_case = train_cases + val_cases
    acc: dict[int, dict[str, list]] = {}
    for source, cell, seed, d, theta in tqdm(per_case, desc="NAR features", unit="case", disable=not progress):
        side, ratio, n = parse_cell_name(cell)
        inst = generate_instance(side, ratio, n, seed)
        x_l, logits, adj = nar_view(nar_model, nar_model.cfg.features, inst, d["positions"].astype(np.int64))
        a = acc.setdefault(n, {k: [] for k in ("theta", "x_l", "nar_logits", "adj", "labels", "llm_actions",
                                               "instance", "source")})
        s = len(x_l)
        for k, v in (("theta", theta), ("x_l", x_l), ("nar_logits", logits), ("adj", adj),
                     ("labels", d["cbs_actions"].astype(np.int64)), ("llm_actions", d["llm_actions"].astype(np.int64)),
                     ("instance", np.full(s, seed)), ("source", np.full(s, source))):
            a[k].append(v)
    groups = [Group(n, *(np.concatenate(a[k]) for k in ("theta", "x_l", "nar_logits", "adj", "labels",
                                                          "llm_actions", "instance", "source")))
              for n, a in sorted(acc.items())]
    info.update(cases=len(train_cases), val_cases=len(val_cases), val_every=val_every,
                states=sum(len(g.labels) for g in groups),
                agent_samples=int(sum(g.labels.size for g in groups)),
                theta_width=int(groups[0].theta.shape[-1]), nar_dim=int(groups[0].x_l.shape[-1]))
    return groups, info
