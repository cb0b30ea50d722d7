"""Evaluation: episodes, tables, plots and benchmarks."""
