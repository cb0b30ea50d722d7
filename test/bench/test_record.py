"""bench/record.py: a benchmark measures into a fresh out/ directory; the record only with --record."""

import argparse
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))

import record  # noqa: E402  (bench/record.py)


def parse(*argv: str) -> argparse.Namespace:
    ap = argparse.ArgumentParser()
    record.add_out_arguments(ap, "x.md")
    return ap.parse_args(list(argv))


def test_default_is_a_fresh_run_directory_under_out(monkeypatch, tmp_path):
    monkeypatch.setattr(record, "ROOT", tmp_path)
    monkeypatch.setattr(record, "RECORD", tmp_path / "bench" / "results")
    first = record.out_path(parse(), "x.md", script="demo-bench")
    first.write_text("one")
    second = record.out_path(parse(), "x.md", script="demo-bench")
    assert first != second and first.parent.parent == second.parent.parent == tmp_path / "out" / "bench" / "demo-bench"
    assert second.parent.is_dir() and not (tmp_path / "bench" / "results").exists()


def test_record_writes_into_the_record_and_an_out_inside_it_needs_the_flag(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(record, "ROOT", tmp_path)
    monkeypatch.setattr(record, "RECORD", tmp_path / "bench" / "results")
    assert record.out_path(parse("--record"), "x.md") == tmp_path / "bench" / "results" / "x.md"
    with pytest.raises(SystemExit) as info:
        record.out_path(parse("--out", str(tmp_path / "bench" / "results" / "y.md")), "x.md")
    assert info.value.code == 2 and "add --record" in capsys.readouterr().err
    elsewhere = tmp_path / "mine" / "y.md"
    assert record.out_path(parse("--out", str(elsewhere)), "x.md") == elsewhere and elsewhere.parent.is_dir()


def test_every_bench_script_that_writes_results_goes_through_it():
    # A script that writes into bench/results by itself would rewrite the record on every run.
    for path in sorted((ROOT / "bench").glob("*.py")):
        text = path.read_text()
        assert '"bench" / "results"' not in text or path.name in ("record.py", "fusion_ablation.py"), path.name
        assert 'parent / "results"' not in text, path.name


def test_a_relative_out_is_taken_from_the_working_directory(monkeypatch, tmp_path, capsys):
    # `--record --out bench/results/y.jsonl`, typed from the repository root, names a file in the record.
    monkeypatch.setattr(record, "ROOT", tmp_path)
    monkeypatch.setattr(record, "RECORD", tmp_path / "bench" / "results")
    monkeypatch.chdir(tmp_path)
    path = record.out_path(parse("--record", "--out", "bench/results/y.jsonl"), "x.md")
    assert path.resolve() == tmp_path / "bench" / "results" / "y.jsonl" and path.parent.is_dir()
    assert "writing bench/results/y.jsonl" in capsys.readouterr().err
