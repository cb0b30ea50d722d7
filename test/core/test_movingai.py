"""MovingAI .map / .scen reading and writing, with the row flip (files count rows from the top)."""

import re
from pathlib import Path

import numpy as np
import pytest

from llm_nar_ros.core.errors import MapError
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.core.instance import load_instance
from llm_nar_ros.core.movingai import file_cell, read_map, read_scen, write_map, write_scen

MAPS = Path(__file__).resolve().parents[1] / "data" / "maps"
MAP32 = MAPS / "random-32-32-10.map"
SCEN32 = MAPS / "random-32-32-10-random-1.scen"

# 4 x 3, top row first: blocked cells are (2, 2) and (0, 1) in our frame, i.e. file (2, 0) and (0, 1).
ASYM_ROWS = ["..@.", "@...", "...."]


def asym() -> GridMap:
    return GridMap.from_rows(ASYM_ROWS, name="asym")


def write_text(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def map_text(rows, height=None, width=None) -> str:
    h = len(rows) if height is None else height
    w = len(rows[0]) if width is None else width
    return f"type octile\nheight {h}\nwidth {w}\nmap\n" + "".join(r + "\n" for r in rows)


def scen_line(sx, sy, gx, gy, width=4, height=3, name="asym.map", length=1.0, bucket=0) -> str:
    return "\t".join(str(v) for v in (bucket, name, width, height, sx, sy, gx, gy, length))


def write_scen_lines(path: Path, *lines) -> Path:
    return write_text(path, "version 1\n" + "".join(ln + "\n" for ln in lines))


def raw_map_rows(path: Path) -> list[str]:
    lines = path.read_text().splitlines()
    return lines[lines.index("map") + 1:]


def raw_scen_fields(path: Path) -> list[list[str]]:
    return [ln.split("\t") for ln in path.read_text().splitlines()[1:] if ln.strip()]


# -- .map -------------------------------------------------------------------------------------------------
def test_read_shared_map_size_and_cells():
    g = read_map(MAP32)
    assert (g.width, g.height) == (32, 32)
    assert g.name == "random-32-32-10"
    rows = raw_map_rows(MAP32)
    assert rows[0] == ".......@.........@@.......@....."
    # File row r, column c is our cell (c, 31 - r).
    assert not g.is_free((7, 31))    # row 0, column 7
    assert g.is_free((7, 0))         # row 31, column 7 is free in the file
    assert rows[31][7] == "."
    assert not g.is_free((21, 30)) and not g.is_free((31, 30))  # row 1, columns 21 and 31
    assert not g.is_free((0, 27))    # row 4, column 0
    assert g.is_free((0, 31)) and g.is_free((1, 30))
    # Every cell agrees with the raw text under the flip.
    expected = np.array([[ch == "@" for ch in row] for row in rows])[::-1]
    np.testing.assert_array_equal(g.blocked, expected)
    assert len(g.obstacles()) == 102


def test_read_map_cell_size_and_origin():
    g = read_map(MAP32, cell_size=0.25, origin=(1.0, -2.0))
    assert g.cell_size == 0.25 and g.origin == (1.0, -2.0)
    assert g.cell_centre((0, 0)) == (1.125, -1.875)


def test_write_map_exact_text_and_round_trip(tmp_path):
    path = tmp_path / "asym.map"
    write_map(asym(), path)
    assert path.read_text() == "type octile\nheight 3\nwidth 4\nmap\n..@.\n@...\n....\n"
    back = read_map(path)
    np.testing.assert_array_equal(back.blocked, asym().blocked)
    assert back.name == "asym"
    shared = read_map(MAP32)
    write_map(shared, tmp_path / "copy.map")
    np.testing.assert_array_equal(read_map(tmp_path / "copy.map").blocked, shared.blocked)
    assert raw_map_rows(tmp_path / "copy.map") == raw_map_rows(MAP32)


def test_map_unknown_symbol_names_file_and_line(tmp_path):
    path = write_text(tmp_path / "bad.map", map_text(["....", ".x..", "...."]))
    with pytest.raises(MapError) as info:
        read_map(path)
    msg = str(info.value)
    assert str(path) in msg
    assert f"{path}:6:" in msg  # 4 header lines, then the second map row is file line 6
    assert "'x'" in msg and "column 1" in msg


def test_map_header_height_too_large(tmp_path):
    path = write_text(tmp_path / "short.map", map_text(["....", "....", "...."], height=4))
    with pytest.raises(MapError, match=re.escape("header says height 4, file has 3 map rows")) as info:
        read_map(path)
    assert str(path) in str(info.value)


def test_map_header_height_too_small(tmp_path):
    path = write_text(tmp_path / "long.map", map_text(["....", "....", "...."], height=2))
    with pytest.raises(MapError, match=re.escape(f"{path}:7: 1 more rows than the header's height 2")):
        read_map(path)


def test_map_header_width_mismatch(tmp_path):
    path = write_text(tmp_path / "wide.map", map_text(["....", "....", "...."], width=5))
    with pytest.raises(MapError, match="header says width 5"):
        read_map(path)


def test_map_ragged_row(tmp_path):
    path = write_text(tmp_path / "ragged.map", map_text(["....", "...", "...."], width=4))
    with pytest.raises(MapError, match=re.escape(f"{path}:6: row has 3 cells, expected 4")):
        read_map(path)


def test_map_bad_headers(tmp_path):
    with pytest.raises(MapError, match="no 'map' line"):
        read_map(write_text(tmp_path / "a.map", "type octile\nheight 2\nwidth 2\n"))
    with pytest.raises(MapError, match=re.escape(":4: unexpected header line '..'")):
        read_map(write_text(tmp_path / "a2.map", "type octile\nheight 2\nwidth 2\n..\n..\n"))
    with pytest.raises(MapError, match="lacks 'width'"):
        read_map(write_text(tmp_path / "b.map", "type octile\nheight 2\nmap\n..\n..\n"))
    with pytest.raises(MapError, match="not integers"):
        read_map(write_text(tmp_path / "c.map", "type octile\nheight two\nwidth 2\nmap\n..\n..\n"))
    with pytest.raises(MapError, match=re.escape(":2: unexpected header line 'colour red'")):
        read_map(write_text(tmp_path / "d.map", "type octile\ncolour red\nheight 2\nwidth 2\nmap\n..\n..\n"))
    with pytest.raises(MapError, match="cannot read map file"):
        read_map(tmp_path / "missing.map")


# -- .scen ------------------------------------------------------------------------------------------------
def test_read_shared_scen_converts_y():
    entries = read_scen(SCEN32)
    raw = raw_scen_fields(SCEN32)
    assert len(entries) == len(raw) == 461
    first = entries[0]
    # Line 2 of the file: 3 random-32-32-10.map 32 32 11 6 7 18 13.65685425
    assert raw[0] == ["3", "random-32-32-10.map", "32", "32", "11", "6", "7", "18", "13.65685425"]
    assert first.bucket == 3
    assert first.map_name == "random-32-32-10.map"
    assert first.start == (11, 25)   # y = 31 - 6
    assert first.goal == (7, 13)     # y = 31 - 18
    assert first.optimal_length == pytest.approx(13.65685425)
    assert first.line == 2
    assert entries[1].start == (29, 22) and entries[1].goal == (1, 15) and entries[1].line == 3
    assert entries[-1].start == (14, 31) and entries[-1].goal == (5, 31) and entries[-1].line == 462
    for e, f in zip(entries, raw):
        assert e.start == (int(f[4]), 31 - int(f[5]))
        assert e.goal == (int(f[6]), 31 - int(f[7]))


def test_read_shared_scen_against_the_map():
    g = read_map(MAP32)
    entries = read_scen(SCEN32, g)
    assert entries == read_scen(SCEN32)
    assert all(g.is_free(e.start) and g.is_free(e.goal) for e in entries)
    assert file_cell(g, entries[0].start) == (11, 6)


def test_write_scen_exact_text_and_round_trip(tmp_path):
    g = asym()
    starts, goals = [(0, 0), (3, 2)], [(0, 2), (1, 0)]
    path = tmp_path / "asym.scen"
    write_scen(path, g, starts, goals)
    lines = path.read_text().splitlines()
    assert lines[0] == "version 1"
    # (0, 0) -> file (0, 2); (0, 2) -> file (0, 0); BFS length around the obstacle (0, 1): 4.
    assert lines[1] == "0\tasym.map\t4\t3\t0\t2\t0\t0\t4.00000000"
    # (3, 2) -> file (3, 0); (1, 0) -> file (1, 2); length 4.
    assert lines[2] == "0\tasym.map\t4\t3\t3\t0\t1\t2\t4.00000000"
    back = read_scen(path, g)
    assert [e.start for e in back] == starts and [e.goal for e in back] == goals
    assert [e.optimal_length for e in back] == [4.0, 4.0]
    assert [e.line for e in back] == [2, 3]


def test_write_scen_explicit_lengths_and_name(tmp_path):
    g = asym()
    path = tmp_path / "named.scen"
    write_scen(path, g, [(1, 1)], [(3, 0)], map_name="other.map", lengths=[2.5])
    assert path.read_text() == "version 1\n0\tother.map\t4\t3\t1\t1\t3\t2\t2.50000000\n"
    (entry,) = read_scen(path)
    assert entry.map_name == "other.map" and entry.optimal_length == 2.5


def test_read_scen_accepts_spaces_and_blank_lines(tmp_path):
    path = write_text(tmp_path / "spaces.scen", "version 1\n\n0 asym.map 4 3 0 2 3 0 5.0\n\n")
    (entry,) = read_scen(path, asym())
    assert entry.start == (0, 0) and entry.goal == (3, 2) and entry.line == 3


def test_scen_start_outside_map(tmp_path):
    path = write_scen_lines(tmp_path / "out.scen", scen_line(0, 2, 3, 2), scen_line(4, 1, 3, 2))
    with pytest.raises(MapError) as info:
        read_scen(path, asym())
    msg = str(info.value)
    assert msg == f"{path}:3: agent 1: start (4, 1) lies outside the 4x3 map"


def test_scen_goal_outside_map_without_grid(tmp_path):
    path = write_scen_lines(tmp_path / "out2.scen", scen_line(0, 0, 1, 3))
    with pytest.raises(MapError, match=re.escape(f"{path}:2: agent 0: start or goal outside the 4x3 map")):
        read_scen(path)


def test_scen_start_on_obstacle_uses_file_rows(tmp_path):
    # File (2, 0) is the top row: our (2, 2), an obstacle. File (2, 2) is our (2, 0), free.
    ok = write_scen_lines(tmp_path / "ok.scen", scen_line(2, 2, 3, 0))
    (entry,) = read_scen(ok, asym())
    assert entry.start == (2, 0) and entry.goal == (3, 2)
    bad = write_scen_lines(tmp_path / "obst.scen", scen_line(2, 0, 3, 0))
    with pytest.raises(MapError) as info:
        read_scen(bad, asym())
    assert str(info.value) == f"{bad}:2: agent 0: start (2, 0) is on an obstacle"
    goal_bad = write_scen_lines(tmp_path / "gobst.scen", scen_line(1, 1, 2, 2), scen_line(3, 0, 0, 1))
    with pytest.raises(MapError, match=re.escape(":3: agent 1: goal (0, 1) is on an obstacle")):
        read_scen(goal_bad, asym())


def test_scen_map_size_mismatch(tmp_path):
    path = write_scen_lines(tmp_path / "size.scen", scen_line(0, 0, 1, 1, width=5))
    with pytest.raises(MapError, match=re.escape(f"{path}:2: agent 0: scenario map size 5x3 differs")):
        read_scen(path, asym())


def test_scen_wrong_field_count(tmp_path):
    path = write_text(tmp_path / "fields.scen", "version 1\n0\tasym.map\t4\t3\t0\t0\t1\t1\n")
    with pytest.raises(MapError, match=re.escape(f"{path}:2: expected 9 fields")) as info:
        read_scen(path)
    assert "got 8" in str(info.value)


def test_scen_non_numeric_field(tmp_path):
    path = write_scen_lines(tmp_path / "nan.scen", scen_line(0, 0, 1, 1), scen_line("a", 0, 1, 1))
    with pytest.raises(MapError, match=re.escape(f"{path}:3: non-numeric field")):
        read_scen(path)
    path2 = write_scen_lines(tmp_path / "len.scen", scen_line(0, 0, 1, 1, length="long"))
    with pytest.raises(MapError, match=re.escape(f"{path2}:2: non-numeric field")):
        read_scen(path2)


def test_scen_missing_file(tmp_path):
    with pytest.raises(MapError, match="cannot read scenario file"):
        read_scen(tmp_path / "nope.scen")


# -- load_instance ----------------------------------------------------------------------------------------
def test_load_instance_from_shared_files():
    inst = load_instance(MAP32, SCEN32, 5)
    entries = read_scen(SCEN32)[:5]
    assert inst.num_agents == 5
    assert inst.starts == tuple(e.start for e in entries)
    assert inst.goals == tuple(e.goal for e in entries)
    assert inst.starts[0] == (11, 25)
    assert inst.source == str(SCEN32)


def test_load_instance_too_many_agents(tmp_path):
    write_map(asym(), tmp_path / "asym.map")
    write_scen(tmp_path / "two.scen", asym(), [(0, 0), (3, 2)], [(0, 2), (1, 0)])
    assert load_instance(tmp_path / "asym.map", tmp_path / "two.scen").num_agents == 2
    with pytest.raises(MapError, match=re.escape("asked for 3 agents, the scenario has 2")) as info:
        load_instance(tmp_path / "asym.map", tmp_path / "two.scen", 3)
    assert "two.scen" in str(info.value)
    with pytest.raises(MapError, match="agent count must be >= 1"):
        load_instance(tmp_path / "asym.map", tmp_path / "two.scen", 0)
    with pytest.raises(MapError, match="the scenario has 461"):
        load_instance(MAP32, SCEN32, 462)


# -- header values ------------------------------------------------------------------------------------------
EVAL_MAPS = Path(__file__).resolve().parents[2] / "llm_nar_ros" / "eval" / "maps"


@pytest.mark.parametrize("path", sorted(MAPS.glob("*.map")) + sorted(EVAL_MAPS.glob("*.map")), ids=lambda p: p.name)
def test_the_shipped_maps_still_load(path):
    assert read_map(path).width > 0


def test_the_shipped_scenarios_still_load():
    for path in sorted(MAPS.glob("*.scen")):
        assert read_scen(path)


@pytest.mark.parametrize("kind", ["hexagonal", "octile8", "Octile", ""])
def test_map_type_other_than_octile(tmp_path, kind):
    path = write_text(tmp_path / "hex.map", f"height 2\ntype {kind}\nwidth 2\nmap\n..\n..\n")
    with pytest.raises(MapError, match=re.escape(f"{path}:2: unknown map type {kind!r} (MovingAI maps are "
                                                 "'type octile')")):
        read_map(path)


@pytest.mark.parametrize("version", ["banana", "", "nan", "inf", "-1", "1_0"])
def test_map_version_must_be_a_number(tmp_path, version):
    path = write_text(tmp_path / "v.map", f"type octile\nversion {version}\nheight 2\nwidth 2\nmap\n..\n..\n")
    with pytest.raises(MapError, match=re.escape(f"{path}:2: version {version!r} is not a number")):
        read_map(path)


@pytest.mark.parametrize("version", ["1", "1.0", "2"])
def test_map_numeric_version_is_accepted(tmp_path, version):
    path = write_text(tmp_path / "v.map", f"type octile\nversion {version}\nheight 2\nwidth 2\nmap\n..\n..\n")
    assert read_map(path).to_rows() == ["..", ".."]


@pytest.mark.parametrize("version", ["banana", "", "one", "nan", "1.0.0"])
def test_scen_version_must_be_a_number(tmp_path, version):
    path = write_text(tmp_path / "v.scen", f"version {version}\n" + scen_line(0, 2, 3, 0) + "\n")
    with pytest.raises(MapError, match=re.escape(f"{path}:1: version {version!r} is not a number")):
        read_scen(path, asym())


@pytest.mark.parametrize("version", ["1", "1.0"])
def test_scen_numeric_version_is_accepted(tmp_path, version):
    path = write_text(tmp_path / "v.scen", f"version {version}\n" + scen_line(0, 2, 3, 0) + "\n")
    [entry] = read_scen(path, asym())
    assert entry.start == (0, 0) and entry.line == 2


def test_cli_rejects_an_unknown_map_type(tmp_path, capsys):
    from llm_nar_ros.cli import main

    (tmp_path / "hex.map").write_text("type hexagonal\nheight 1\nwidth 3\nmap\n...\n")
    (tmp_path / "hex.scen").write_text("version 1\n0\thex.map\t3\t1\t0\t0\t2\t0\t2\n")
    assert main(["solve", "--map", str(tmp_path / "hex.map"), "--scen", str(tmp_path / "hex.scen"),
                 "--agents", "1"]) == 2
    assert f"error: {tmp_path / 'hex.map'}:1: unknown map type 'hexagonal'" in capsys.readouterr().err
