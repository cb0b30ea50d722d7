"""The paper's results: Table I (success rate) and Table II (average step) of every method, as data.

Copied from ``llm_nar.tex`` (Tables "Success Rate of different method" and "Average Step of different
method"), including its oddities (e.g. Gemma2 8x8-10% 2 agents 75.60%, LLaMA3 8x8 empty 16 agents 31.13%).
Each row lists the 30 cells in the paper's column order: the maps of ``core.instance.PAPER_MAPS`` (8x8,
20x20, 28x28 empty; 8x8, 16x16, 20x20 with 10% obstacles), each with ``PAPER_AGENTS`` (2, 4, 8, 10, 16).

``SUCCESS_RATE[method][(side, ratio, agents)]`` is a fraction (0.6719 for the paper's 67.19%);
``AVERAGE_STEP[method][(side, ratio, agents)]`` is the paper's number as printed.

Also Table III (``TRAINING_STEPS``, "Required Training Steps") and Table IV (``RUNNING_TIME_S``, "Running
Time in 20x20 Map (seconds)", mean and standard deviation per agent count).
"""

from __future__ import annotations

from ..core.instance import PAPER_AGENTS, PAPER_MAPS

METHODS: tuple[str, ...] = ("Qwen2", "Gemma2", "LLaMA3", "GPT-3.5-turbo", "LLM-NAR")
OURS_METHOD = "LLM-NAR"  # the row our results are compared with

# The cells in the order of the paper's columns.
PAPER_CELLS: tuple[tuple[int, float, int], ...] = tuple((s, r, n) for s, r in PAPER_MAPS for n in PAPER_AGENTS)

# Table I, in percent as printed.
SUCCESS_PERCENT: dict[str, tuple[float, ...]] = {
    "Qwen2": (
        55.00, 50.00, 30.00, 18.75, 9.38, 50.00, 25.00, 10.00, 9.38, 4.69, 37.50, 18.75, 7.50, 4.69, 3.13,
        37.50, 23.44, 15.00, 12.50, 6.25, 25.00, 12.50, 6.25, 6.25, 3.13, 25.00, 12.50, 9.38, 4.69, 2.50),
    "Gemma2": (
        100.00, 93.75, 68.75, 55.00, 43.75, 100.00, 93.75, 53.13, 46.88, 27.50, 100.00, 87.50, 40.63, 40.00, 28.13,
        75.60, 62.50, 54.69, 37.50, 20.00, 75.00, 42.19, 40.63, 22.50, 12.50, 75.00, 43.75, 31.25, 20.00, 18.75),
    "LLaMA3": (
        100.00, 81.25, 71.25, 45.00, 31.13, 93.75, 56.25, 50.00, 30.00, 21.88, 100.00, 75.00, 60.00, 56.25, 26.56,
        81.25, 62.50, 52.50, 46.88, 39.06, 37.50, 25.00, 17.50, 12.50, 7.81, 75.00, 50.00, 17.50, 12.50, 7.81),
    "GPT-3.5-turbo": (
        100.00, 90.63, 75.00, 59.38, 50.00, 75.00, 71.88, 65.00, 62.50, 56.94, 100.00, 75.00, 62.50, 56.25, 46.88,
        81.25, 75.00, 50.00, 42.50, 36.06, 62.50, 46.88, 50.00, 50.00, 37.50, 75.00, 71.88, 62.50, 60.00, 48.44),
    "LLM-NAR": (
        100.00, 100.00, 93.75, 75.00, 67.19, 100.00, 93.75, 93.75, 80.00, 65.63, 100.00, 100.00, 75.00, 70.00, 60.94,
        100.00, 100.00, 78.13, 72.50, 65.75, 87.50, 75.00, 69.38, 64.50, 60.25, 87.50, 81.25, 75.00, 65.00, 59.13),
}

# Table II, as printed.
AVERAGE_STEP_ROWS: dict[str, tuple[float, ...]] = {
    "Qwen2": (
        0.70, 0.81, 0.85, 0.88, 0.97, 0.86, 0.90, 0.92, 0.98, 1.00, 0.79, 1.00, 1.00, 1.00, 1.00,
        0.88, 1.00, 1.00, 1.00, 1.00, 0.90, 0.93, 0.95, 1.00, 1.00, 0.95, 1.00, 1.00, 1.00, 1.00),
    "Gemma2": (
        0.25, 0.46, 0.65, 0.75, 0.90, 0.51, 0.53, 0.79, 0.88, 0.93, 0.52, 0.67, 0.80, 0.83, 0.94,
        0.50, 0.56, 0.70, 0.76, 0.91, 0.61, 0.70, 0.81, 0.89, 0.93, 0.58, 0.71, 0.84, 0.92, 0.98),
    "LLaMA3": (
        0.31, 0.44, 0.52, 0.72, 0.89, 0.54, 0.63, 0.75, 0.90, 0.95, 0.49, 0.55, 0.64, 0.83, 0.88,
        0.63, 0.66, 0.75, 0.98, 1.00, 0.75, 0.79, 0.84, 0.94, 1.00, 0.51, 0.74, 0.98, 1.00, 1.00),
    "GPT-3.5-turbo": (
        0.36, 0.49, 0.59, 0.65, 0.83, 0.51, 0.55, 0.64, 0.69, 0.79, 0.35, 0.55, 0.61, 0.63, 0.70,
        0.56, 0.59, 0.80, 0.87, 0.88, 0.56, 0.57, 0.74, 0.78, 0.81, 0.45, 0.68, 0.71, 0.78, 0.84),
    "LLM-NAR": (
        0.22, 0.29, 0.48, 0.47, 0.63, 0.31, 0.39, 0.47, 0.54, 0.64, 0.23, 0.45, 0.48, 0.50, 0.54,
        0.31, 0.34, 0.51, 0.60, 0.62, 0.32, 0.52, 0.60, 0.65, 0.72, 0.33, 0.55, 0.61, 0.63, 0.71),
}

# Table III, as printed (5 x 10^3 and 3 x 10^5).
TRAINING_STEPS: dict[str, int] = {"LLM-NAR": 5_000, "PRIMAL": 300_000, "DHC": 300_000, "SCRIMP": 300_000}

# Table IV: agents -> (mean, std) in seconds. The paper names neither the 20x20 map (empty or 10% obstacles)
# nor what the time covers; read as the time of one episode.
RUNNING_TIME_AGENTS: tuple[int, ...] = (4, 8, 16)
RUNNING_TIME_S: dict[str, dict[int, tuple[float, float]]] = {
    "LLM-NAR": {4: (1.7, 0.5), 8: (1.9, 0.5), 16: (2.0, 0.6)},
    "CBS": {4: (3.1, 1.3), 8: (9.3, 3.6), 16: (32.3, 10.4)},
}

Key = tuple[int, float, int]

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
