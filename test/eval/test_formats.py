"""``eval.formats``: each number format as the per-planner reports and docs/RESULTS.md print it."""

from llm_nar_ros.eval.formats import (duration, hms, mark, ms_stats, num, paper_pct, pct, sci, seed_ranges,
                                      short_ms, table)


def test_percent_number_and_mark():
    assert pct(0.5) == "50.00%" and pct(0.123, 0) == "12%" and pct(None) == "–"
    assert paper_pct(0.5) == "50.00" and paper_pct(None) == "–"
    assert num(1 / 3) == "0.333" and num(2.0, 1) == "2.0" and num(None) == "–"
    assert (mark(True), mark(False), mark(None)) == ("pass", "miss", "–")


def test_times():
    assert (short_ms(1.234), short_ms(12.34), short_ms(123.4)) == ("1.23", "12.3", "123")
    assert duration([]) == "–" and duration([0.002]) == "2.00 ms"
    assert duration([0.001, 0.003]) == "2.00 ± 1.41 ms"  # below a second: ms, sample std
    assert duration([2.0, 4.0]) == "3.00 ± 1.41 s" and duration([2.0]) == "2.00 s"
    assert ms_stats([]) == "–" and ms_stats([5.0]) == "5.00" and ms_stats([10.0, 30.0]) == "20.0 ± 14.1"
    assert (hms(42.4), hms(423), hms(6900)) == ("42 s", "7 min 3 s", "1 h 55 min")


def test_counts_seeds_and_tables():
    assert sci(5000) == "5 × 10^3" and sci(15000) == "1.5 × 10^4"
    assert seed_ranges([0, 1, 2, 4]) == "0..2, 4" and seed_ranges([3]) == "3" and seed_ranges([]) == "none"
    assert table(["a", "b"], [["x", "1"]]) == ["| a | b |", "|---|---:|", "| x | 1 |"]
    assert table(["a", "b", "c"], [], align="rll")[1] == "|---:|---|---|"
    assert table(["a", "b", "c"], [], left=2)[1] == "|---|---|---:|"
