"""The paper's results as data: Table I (success rate) and Table II (average step) of every method, Table III
(training steps) and Table IV (running time), read from ``paper_figures.json`` beside this module.

The paper: Feng et al., "Neural Algorithmic Reasoners informed Large Language Model for Multi-Agent Path
Finding", arXiv:2508.17971 (``CITATION``). The JSON file says where each figure is in the paper (table, label,
section, column order) and which LaTeX source it was copied from, as printed, oddities included (e.g. Gemma2
8x8-10% 2 agents 75.60%, LLaMA3 8x8 empty 16 agents 31.13%). Its columns are the maps of
``core.instance.PAPER_MAPS`` (8x8, 20x20, 28x28 empty; 8x8, 16x16, 20x20 with 10% obstacles), each with
``PAPER_AGENTS`` (2, 4, 8, 10, 16): ``PAPER_CELLS``.

``SUCCESS_RATE[method][(side, ratio, agents)]`` is a fraction (0.6719 for the paper's 67.19%);
``AVERAGE_STEP[method][(side, ratio, agents)]`` is the paper's number as printed; ``TRAINING_STEPS[method]``;
``RUNNING_TIME_S[method][agents]`` is (mean, standard deviation) in seconds.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..core.instance import PAPER_AGENTS, PAPER_MAPS

FIGURES_FILE = Path(__file__).resolve().with_name("paper_figures.json")
FIGURES: dict = json.loads(FIGURES_FILE.read_text())
CITATION: str = FIGURES["paper"]["citation"]

OURS_METHOD = "LLM-NAR"  # the row our results are compared with

Key = tuple[int, float, int]

# The cells in the order of the paper's columns.
PAPER_CELLS: tuple[Key, ...] = tuple((s, r, n) for s, r in PAPER_MAPS for n in PAPER_AGENTS)
_file_cells = tuple((s, r, n) for s, r in FIGURES["cells"]["maps"] for n in FIGURES["cells"]["agents"])
if _file_cells != PAPER_CELLS:
    raise ValueError(f"{FIGURES_FILE}: 'cells' lists {_file_cells}, not the paper's maps and agent counts "
                     f"of core.instance (PAPER_MAPS x PAPER_AGENTS)")

# Table I, in percent as printed; Table II, as printed: one value per cell of PAPER_CELLS.
SUCCESS_PERCENT: dict[str, tuple[float, ...]] = {
    m: tuple(row) for m, row in FIGURES["success_rate_percent"]["by_method"].items()}
AVERAGE_STEP_ROWS: dict[str, tuple[float, ...]] = {
    m: tuple(row) for m, row in FIGURES["average_step"]["by_method"].items()}
METHODS: tuple[str, ...] = tuple(SUCCESS_PERCENT)

# Table III, as printed (5 x 10^3 and 3 x 10^5).
TRAINING_STEPS: dict[str, int] = dict(FIGURES["training_steps"]["by_method"])

# Table IV: agents -> (mean, std) in seconds. The paper names neither the 20x20 map (empty or 10% obstacles)
# nor what the time covers; read as the time of one episode.
RUNNING_TIME_AGENTS: tuple[int, ...] = tuple(FIGURES["running_time_s"]["agents"])
RUNNING_TIME_S: dict[str, dict[int, tuple[float, float]]] = {
    m: {n: (float(mean), float(std)) for n, (mean, std) in zip(RUNNING_TIME_AGENTS, rows)}
    for m, rows in FIGURES["running_time_s"]["by_method"].items()}

SUCCESS_RATE: dict[str, dict[Key, float]] = {
    m: {cell: round(v / 100.0, 6) for cell, v in zip(PAPER_CELLS, row)} for m, row in SUCCESS_PERCENT.items()}
AVERAGE_STEP: dict[str, dict[Key, float]] = {
    m: dict(zip(PAPER_CELLS, row)) for m, row in AVERAGE_STEP_ROWS.items()}


def _key(side: int, ratio: float, agents: int) -> Key:
    return int(side), round(float(ratio), 2), int(agents)


def paper_success_rate(side: int, ratio: float, agents: int, method: str = OURS_METHOD) -> float | None:
    """The paper's success rate (a fraction) of ``method`` for a cell; None for a cell the paper lacks."""
    return SUCCESS_RATE[method].get(_key(side, ratio, agents))


def paper_average_step(side: int, ratio: float, agents: int, method: str = OURS_METHOD) -> float | None:
    """The paper's average step of ``method`` for a cell; None for a cell the paper lacks."""
    return AVERAGE_STEP[method].get(_key(side, ratio, agents))
