"""llm_nar_ros.domains: the project's own DDS domains do not overlap, stay in 1..101 and move with one base."""

import pytest

from llm_nar_ros import domains
from llm_nar_ros.domains import BASE_VARIABLE, BLOCKS, domain


def all_domains() -> list[int]:
    return [domain(name, i) for name, (_, size, _) in BLOCKS.items() for i in range(size)]


@pytest.mark.parametrize("base", [0, 1, 30, 100, 101, 250, -7])
def test_blocks_are_disjoint_and_in_range_for_any_base(monkeypatch, base):
    monkeypatch.setenv(BASE_VARIABLE, str(base))
    ids = all_domains()
    assert len(set(ids)) == len(ids) and all(1 <= d <= domains.HIGHEST for d in ids)


def test_the_base_moves_every_domain(monkeypatch):
    monkeypatch.delenv(BASE_VARIABLE, raising=False)
    before = all_domains()
    monkeypatch.setenv(BASE_VARIABLE, "10")
    assert all_domains() == [(d - 1 + 10) % domains.HIGHEST + 1 for d in before]
    assert domain("demo") == 90


def test_an_index_past_the_block_wraps_inside_it(monkeypatch):
    monkeypatch.setenv(BASE_VARIABLE, "0")
    first, size, _ = BLOCKS["tests-nodes"]
    assert domain("tests-nodes", size) == domain("tests-nodes", 0) == first


def test_cli_prints_a_domain_or_the_table_and_names_what_is_wrong(monkeypatch, capsys):
    monkeypatch.setenv(BASE_VARIABLE, "0")
    assert domains.main(["demo"]) == 0 and capsys.readouterr().out.strip() == str(BLOCKS["demo"][0])
    assert domains.main([]) == 0 and "bench-faults" in capsys.readouterr().out
    assert domains.main(["nope"]) == 2 and "unknown domain block 'nope'" in capsys.readouterr().err
    monkeypatch.setenv(BASE_VARIABLE, "ten")
    assert domains.main(["demo"]) == 2 and f"${BASE_VARIABLE}: 'ten' is not an integer" in capsys.readouterr().err


def test_the_readme_table_is_the_module_table(monkeypatch):
    import re
    from pathlib import Path

    monkeypatch.setenv(BASE_VARIABLE, "0")
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    rows = dict(re.findall(r"^\| (tests-\S+|demo|bench-\S+) \| ([\d.]+) \|", readme, re.M))
    expected = {name: str(first) if size == 1 else f"{first}..{first + size - 1}"
                for name, (first, size, _) in BLOCKS.items()}
    assert rows == expected


@pytest.mark.parametrize("workers", [1, 2, 3, 4])
def test_pytest_xdist_workers_share_out_the_blocks_tests_take_domains_from(monkeypatch, workers):
    """support.workers: under `pytest -n N` each worker takes its domains from its own share of tests-nodes and
    tests-faults (they hand out a domain per test in turn): no domain of one worker is another's, and each
    share has room for a few tests."""
    from support.workers import worker_slots

    monkeypatch.setenv("PYTEST_XDIST_WORKER_COUNT", str(workers))
    for block in ("tests-nodes", "tests-faults"):
        size = BLOCKS[block][1]
        shares = []
        for k in range(workers):
            monkeypatch.setenv("PYTEST_XDIST_WORKER", f"gw{k}")
            shares.append(set(worker_slots(size)))
        assert all(len(s) >= size // workers >= 4 for s in shares), (block, shares)
        assert len(set().union(*shares)) == sum(map(len, shares)) and set().union(*shares) <= set(range(size))
    monkeypatch.delenv("PYTEST_XDIST_WORKER")
    monkeypatch.delenv("PYTEST_XDIST_WORKER_COUNT")
    assert worker_slots(16) == list(range(16))                    # no xdist: the whole block
