"""The `llm-nar solve` command, called in-process."""

import json
from pathlib import Path

import jsonschema
import pytest

from llm_nar_ros.cli import main
from llm_nar_ros.core.instance import generate_instance
from llm_nar_ros.core.plan import check_plan, lower_bound

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = ROOT / "msg_schemas" / "solve_result.schema.json"
MAPS = Path(__file__).resolve().parent / "data" / "maps"
MAP32 = MAPS / "random-32-32-10.map"
SCEN32 = MAPS / "random-32-32-10-random-1.scen"

RANDOM_ARGS = ["solve", "--random", "8", "--obstacles", "0.1", "--agents", "4", "--seed", "3", "--json"]
FILE_ARGS = ["solve", "--map", str(MAP32), "--scen", str(SCEN32), "--agents", "5", "--json"]


def run(capsys, argv):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def run_json(capsys, argv):
    rc, out, err = run(capsys, argv)
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert len(lines) == 1, out
    return rc, json.loads(lines[0]), err


def raw_scen_rows(path: Path) -> list[list[int]]:
    rows = []
    for ln in path.read_text().splitlines()[1:]:
        f = ln.split("\t")
        rows.append([int(f[4]), int(f[5]), int(f[6]), int(f[7])])
    return rows


def test_solve_random_json(capsys):
    rc, data, err = run_json(capsys, RANDOM_ARGS)
    assert rc == 0
    for key in ("solved", "soc", "makespan", "runtime_s", "paths", "success_rate", "average_step", "seed"):
        assert key in data, key
    inst = generate_instance(8, 0.1, 4, 3)
    assert data["solved"] is True and data["status"] == "solved"
    assert data["seed"] == 3 and data["agents"] == 4 and (data["width"], data["height"]) == (8, 8)
    assert data["instance"] == "random-8-8-10-seed3"
    paths = [[tuple(c) for c in p] for p in data["paths"]]
    assert [p[0] for p in paths] == list(inst.starts)
    assert [p[-1] for p in paths] == list(inst.goals)
    assert check_plan(inst, paths) == []
    assert data["soc"] == sum(len(p) - 1 for p in paths) >= data["lower_bound"] == lower_bound(inst)
    assert data["makespan"] == max(len(p) - 1 for p in paths)
    assert data["success_rate"] == 1.0
    assert data["t_max"] == 24 and data["steps"] == data["makespan"]
    assert data["average_step"] == pytest.approx(data["soc"] / (4 * 24))
    assert data["runtime_s"] >= 0
    assert "seed: 3" in err


def test_solve_random_is_deterministic(capsys):
    _, a, _ = run_json(capsys, RANDOM_ARGS)
    _, b, _ = run_json(capsys, RANDOM_ARGS)
    assert a["paths"] == b["paths"] and a["soc"] == b["soc"]


def test_solve_movingai_json_uses_file_coordinates(capsys):
    rc, data, _ = run_json(capsys, FILE_ARGS)
    assert rc == 0 and data["solved"] is True and data["agents"] == 5
    assert data["seed"] == 0        # the planner's seed (the instance comes from the files)
    raw = raw_scen_rows(SCEN32)[:5]
    # Line 2 of the .scen: start (11, 6), goal (7, 18), rows counted from the top.
    assert raw[0] == [11, 6, 7, 18]
    assert data["paths"][0][0] == [11, 6]
    assert data["paths"][0][-1] == [7, 18]
    for path, (sx, sy, gx, gy) in zip(data["paths"], raw):
        assert path[0] == [sx, sy] and path[-1] == [gx, gy]
        for (x0, y0), (x1, y1) in zip(path, path[1:]):
            assert abs(x1 - x0) + abs(y1 - y0) <= 1
    assert data["coordinates"].startswith("movingai")


def test_schema_validates_the_json(capsys):
    schema = json.loads(SCHEMA.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    for argv in (RANDOM_ARGS, FILE_ARGS):
        _, data, _ = run_json(capsys, argv)
        jsonschema.validate(data, schema, cls=jsonschema.Draft202012Validator)
    for example in schema.get("examples", []):
        jsonschema.validate(example, schema, cls=jsonschema.Draft202012Validator)


def test_trivial_random_instance(capsys):
    rc, data, _ = run_json(capsys, ["solve", "--random", "1", "--agents", "1", "--json"])
    assert rc == 0 and data["soc"] == 0 and data["makespan"] == 0 and data["paths"] == [[[0, 0]]]
    assert data["success_rate"] == 1.0 and data["average_step"] == 0.0 and data["t_max"] == 3


def test_unsolved_result_exits_1(capsys, tmp_path):
    # Two agents swapping the ends of a 1 x 3 corridor: no solution, CBS stops at its time limit.
    (tmp_path / "corridor.map").write_text("type octile\nheight 1\nwidth 3\nmap\n...\n")
    (tmp_path / "swap.scen").write_text("version 1\n0\tcorridor.map\t3\t1\t0\t0\t2\t0\t2\n"
                                        "0\tcorridor.map\t3\t1\t2\t0\t0\t0\t2\n")
    rc, data, _ = run_json(capsys, ["solve", "--map", str(tmp_path / "corridor.map"), "--scen",
                                    str(tmp_path / "swap.scen"), "--agents", "2", "--time-limit", "0.1", "--json"])
    assert rc == 1
    assert data["solved"] is False and data["status"] == "time_limit"
    assert data["paths"] is None and data["soc"] is None and data["makespan"] is None
    assert data["lower_bound"] == 4
    assert "success_rate" not in data
    jsonschema.validate(data, json.loads(SCHEMA.read_text()), cls=jsonschema.Draft202012Validator)


def test_an_unsolved_lacam_run_says_how_near_it_got(capsys, tmp_path):
    # The same swap for LaCAM*: it runs out of configurations (no plan exists) and says the nearest it reached.
    (tmp_path / "corridor.map").write_text("type octile\nheight 1\nwidth 3\nmap\n...\n")
    (tmp_path / "swap.scen").write_text("version 1\n0\tcorridor.map\t3\t1\t0\t0\t2\t0\t2\n"
                                        "0\tcorridor.map\t3\t1\t2\t0\t0\t0\t2\n")
    argv = ["solve", "--map", str(tmp_path / "corridor.map"), "--scen", str(tmp_path / "swap.scen"), "--agents", "2",
            "--planner", "lacam", "--time-limit", "5"]
    rc, data, _ = run_json(capsys, argv + ["--json"])
    assert rc == 1 and data["solved"] is False and data["status"] == "infeasible"
    c = data["closest"]
    assert 1 <= c["h"] <= 4 and 1 <= c["robots_away"] <= 2 and 0 <= c["after_s"] <= data["runtime_s"]
    jsonschema.validate(data, json.loads(SCHEMA.read_text()), cls=jsonschema.Draft202012Validator)
    rc, out, _ = run(capsys, argv)
    assert rc == 1 and f"robots away from their goals (sum of distances {c['h']})" in out


def test_human_summary(capsys):
    rc, out, err = run(capsys, RANDOM_ARGS[:-1])
    assert rc == 0 and err == ""
    assert "seed 3" in out and "status solved" in out and "sum of costs" in out and "average step" in out


def test_bad_map_symbol_exits_2(capsys, tmp_path):
    bad = tmp_path / "bad.map"
    bad.write_text("type octile\nheight 2\nwidth 3\nmap\n...\n.?.\n")
    scen = tmp_path / "bad.scen"
    scen.write_text("version 1\n0\tbad.map\t3\t2\t0\t0\t2\t0\t2\n")
    rc, out, err = run(capsys, ["solve", "--map", str(bad), "--scen", str(scen), "--agents", "1", "--json"])
    assert rc == 2 and out == ""
    assert err.startswith("error:")
    assert f"{bad}:6:" in err and "'?'" in err


def test_scen_row_outside_the_map_exits_2(capsys, tmp_path):
    good = tmp_path / "ok.map"
    good.write_text("type octile\nheight 2\nwidth 3\nmap\n...\n...\n")
    scen = tmp_path / "far.scen"
    scen.write_text("version 1\n0\tok.map\t3\t2\t0\t0\t2\t0\t2\n0\tok.map\t3\t2\t1\t0\t5\t1\t4\n")
    rc, out, err = run(capsys, ["solve", "--map", str(good), "--scen", str(scen), "--agents", "2"])
    assert rc == 2 and out == ""
    assert err.startswith("error:")
    assert f"{scen}:3:" in err and "agent 1" in err and "goal (5, 1)" in err and "outside" in err


def test_too_many_agents_exits_2(capsys, tmp_path):
    rc, _, err = run(capsys, ["solve", "--map", str(MAP32), "--scen", str(SCEN32), "--agents", "999"])
    assert rc == 2 and "error:" in err and "the scenario has 461" in err
    rc, _, err = run(capsys, ["solve", "--random", "2", "--agents", "5"])
    assert rc == 2 and "error:" in err and "5 agents" in err


def test_usage_errors(capsys):
    assert main(["solve", "--random", "4", "--map", str(MAP32), "--agents", "1"]) == 2
    assert "error: give either --random or --map/--scen" in capsys.readouterr().err
    assert main(["solve", "--agents", "1"]) == 2
    assert "error: give --map and --scen" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["solve", "--random", "4"])  # --agents is required: argparse exits 2
    assert info.value.code == 2
    # --llm-unstick: only the LLM alone on local prompts draws; a negative count is no count
    base = ["evaluate", "--episodes", "1", "--out", "out/never"]
    for extra in (["--planner", "llm", "--llm-prompt", "paper", "--llm-unstick", "2"],
                  ["--planner", "llm_nar", "--llm-prompt", "local", "--llm-unstick", "2"],
                  ["--planner", "llm", "--llm-prompt", "local", "--llm-unstick", "-1"],
                  ["--suite", "paper", "--llm-prompt", "local", "--llm-unstick", "2"]):
        assert main(base + extra) == 2, extra
        assert "error: --llm-unstick" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:   # only evaluate runs the LLM alone with draws: no silent no-op
        main(["collect-llm", "--llm-unstick", "2"])
    assert info.value.code == 2


@pytest.fixture(scope="module")
def random_checkpoint(tmp_path_factory):
    import torch

    from llm_nar_ros.nar.checkpoint import save_checkpoint
    from llm_nar_ros.nar.model import GnnNar, NarConfig

    torch.manual_seed(0)
    return save_checkpoint(tmp_path_factory.mktemp("ckpt") / "random.pt", GnnNar(NarConfig()))


def test_solve_nar_prints_the_solve_json(capsys, random_checkpoint, tmp_path):
    argv = ["solve", "--random", "8", "--obstacles", "0.1", "--agents", "4", "--seed", "3", "--planner", "nar",
            "--checkpoint", str(random_checkpoint), "--acting", "shielded", "--json",
            "--plot", str(tmp_path / "nar.png")]
    rc, data, err = run_json(capsys, argv)
    _, cbs, _ = run_json(capsys, RANDOM_ARGS)
    assert set(cbs) <= set(data), set(cbs) - set(data)
    for key in ("success_rate", "average_step", "steps", "inference_ms_p50"):
        assert key in data, key
    inst = generate_instance(8, 0.1, 4, 3)
    assert data["planner"] == "nar" and data["instance"] == cbs["instance"] and data["seed"] == 3
    assert rc == (0 if data["solved"] else 1) and data["solved"] == (data["success_rate"] == 1.0)
    assert data["status"] == ("solved" if data["solved"] else "time_limit")
    paths = [[tuple(c) for c in p] for p in data["paths"]]
    assert [p[0] for p in paths] == list(inst.starts) and len(paths) == 4
    for p in paths:  # executed paths: one cell per step, never a jump
        assert all(abs(a[0] - b[0]) + abs(a[1] - b[1]) <= 1 for a, b in zip(p, p[1:]))
    assert data["t_max"] == 24 and (data["steps"] == 24 or data["solved"])
    assert data["inference_ms_p50"] > 0 and data["executed_collisions"] == 0
    assert "seed: 3" in err and (tmp_path / "nar.png").stat().st_size > 0
    jsonschema.validate(data, json.loads(SCHEMA.read_text()), cls=jsonschema.Draft202012Validator)


def test_solve_nar_human_summary(capsys, random_checkpoint):
    rc, out, err = run(capsys, RANDOM_ARGS[:-1] + ["--planner", "nar", "--checkpoint", str(random_checkpoint)])
    assert rc in (0, 1) and "planner nar (shielded)" in out and "inference p50" in out and "success rate" in out


def test_solve_nar_bad_checkpoint_exits_2(capsys, tmp_path):
    bad = tmp_path / "broken.pt"
    bad.write_bytes(b"not a checkpoint")
    for path, why in ((bad, "not a readable checkpoint"), (tmp_path / "missing.pt", "no such checkpoint")):
        rc, out, err = run(capsys, RANDOM_ARGS + ["--planner", "nar", "--checkpoint", str(path)])
        assert rc == 2 and out == ""
        assert err.startswith("error:") and str(path) in err and why in err


def test_solve_llm_over_http_rolls_out_and_counts(capsys, chat_server, tmp_path):
    # The loopback server answers every step the same way: agent 1 right, agent 2 a garbage line.
    for _ in range(24):
        chat_server.push_completion("Agent 1: right\nAgent 2: jump over the moon")
    code, out, _ = run_json(capsys, ["solve", "--random", "8", "--agents", "2", "--seed", "1", "--planner", "llm",
                                  "--backend", "http", "--base-url", chat_server.url, "--model", "m",
                                  "--transcript-dir", str(tmp_path), "--json"])
    assert code in (0, 1) and out["planner"] == "llm" and out["steps"] >= 1
    # agent 2 is invalid every round; agent 1 too once "right" runs off the map
    assert out["llm"]["rounds"] == out["steps"] and out["llm"]["invalid_answers"] >= out["steps"]
    assert out["llm"]["resets"] >= 1 and out["executed_collisions"] == 0
    assert len(list(tmp_path.glob("*.jsonl"))) == 1
    assert chat_server.requests[0].body["model"] == "m"


def test_solve_llm_http_needs_url_and_model(capsys):
    code, _, err = run(capsys, ["solve", "--random", "8", "--agents", "2", "--planner", "llm", "--backend", "http"])
    assert code == 2 and "--base-url" in err


@pytest.mark.parametrize("command", [
    ["solve", "--random", "8", "--agents", "2", "--planner", "llm"],
    ["solve", "--random", "8", "--agents", "2", "--planner", "llm_nar"],
    ["evaluate", "--planner", "llm", "--cells", "8x8-0pct-2a", "--episodes", "1"],
    ["collect-llm", "--cells", "8x8-0pct-2a", "--episodes", "1"],
])
def test_a_dead_llm_server_stops_the_command_naming_its_url(capsys, closed_port_url, tmp_path, command):
    out = ["--out", str(tmp_path / "out")] if command[0] != "solve" else []
    code, stdout, err = run(capsys, command + out + ["--backend", "http", "--base-url", closed_port_url,
                                                     "--model", "m"])
    assert code == 2 and err.splitlines()[-1].startswith(f"error: GET {closed_port_url}/models: nothing answers"), err
    assert stdout == "" and not (tmp_path / "out").exists()     # nothing measured, nothing written


def test_a_server_that_refuses_the_key_stops_the_command(capsys, chat_server, monkeypatch):
    monkeypatch.setenv("LLM_NAR_TEST_KEY", "sk-secret-123")
    chat_server.models_status = 401
    code, _, err = run(capsys, ["solve", "--random", "8", "--agents", "2", "--planner", "llm", "--backend", "http",
                                "--base-url", chat_server.url, "--model", "m", "--api-key-env", "LLM_NAR_TEST_KEY"])
    assert code == 2 and "HTTP 401" in err and "$LLM_NAR_TEST_KEY is set" in err and "sk-secret-123" not in err
    assert not chat_server.requests


def test_solve_llm_nar_over_http_rolls_out_fused(capsys, chat_server, tmp_path):
    import torch

    from llm_nar_ros.fusion.checkpoint import save_fusion
    from llm_nar_ros.fusion.model import FusionConfig, FusionNet

    torch.manual_seed(0)
    fusion = save_fusion(tmp_path / "f.pt", FusionNet(FusionConfig(theta_dim=6, nar_dim=128, d_model=32)))
    for _ in range(30):
        chat_server.push_completion("Agent 1: right\nAgent 2: up")
    code, out, _ = run_json(capsys, ["solve", "--random", "8", "--agents", "2", "--seed", "1", "--planner",
                                     "llm_nar", "--fusion-checkpoint", str(fusion), "--backend", "http",
                                     "--base-url", chat_server.url, "--model", "m", "--json"])
    assert code in (0, 1) and out["planner"] == "llm_nar" and out["acting"] == "shielded"
    assert out["llm"]["rounds"] == out["steps"] and out["fusion"]["decisions"] == 2 * out["steps"]
    assert out["executed_collisions"] == 0 and {"success_rate", "average_step", "steps"} <= set(out)
    bad = tmp_path / "junk.pt"
    bad.write_bytes(b"junk")
    code, _, err = run(capsys, ["solve", "--random", "8", "--agents", "2", "--planner", "llm_nar",
                                "--fusion-checkpoint", str(bad), "--backend", "http", "--base-url", chat_server.url,
                                "--model", "m"])
    assert code == 2 and "junk.pt" in err


def usage_error(capsys, argv) -> str:
    """argparse's exit 2 and its one `error:` line."""
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    [line] = [ln for ln in err.splitlines() if "error:" in ln]
    return line


@pytest.mark.parametrize("option, value, why", [
    ("--agents", "-3", "must be at least 1, got -3"),
    ("--agents", "0", "must be at least 1, got 0"),
    ("--agents", "two", "expected a whole number, got 'two'"),
    ("--time-limit", "-1", "must be a finite number above 0, got -1"),
    ("--time-limit", "0", "must be a finite number above 0, got 0"),
    ("--time-limit", "nan", "expected a finite number, got 'nan'"),
    ("--time-limit", "inf", "expected a finite number, got 'inf'"),
    ("--random", "-8", "must be at least 1, got -8"),
    ("--obstacles", "1.5", "must be in [0, 1), got 1.5"),
    ("--obstacles", "nan", "expected a finite number, got 'nan'"),
    ("--seed", "-1", "must be 0 or more, got -1"),
    ("--llm-timeout", "-5", "must be a finite number above 0, got -5"),
    ("--llm-threads", "0", "must be at least 1, got 0"),
])
def test_solve_rejects_meaningless_numbers(capsys, option, value, why):
    argv = ["solve", "--random", "8", "--agents", "4", option, value]   # every occurrence is checked
    assert usage_error(capsys, argv) == f"llm-nar solve: error: argument {option}: {why}"


@pytest.mark.parametrize("argv, option", [
    (["evaluate", "--episodes", "0"], "--episodes"),
    (["evaluate", "--llm-episodes", "-2"], "--llm-episodes"),
    (["evaluate", "--time-limit", "nan"], "--time-limit"),
    (["evaluate", "--threads", "-1"], "--threads"),
    (["evaluate", "--livelock-noise", "-0.5"], "--livelock-noise"),
    (["evaluate", "--llm-timeout", "inf"], "--llm-timeout"),
    (["evaluate", "--delays", "0.02,2"], "--delays"),
    (["evaluate", "--window", "0"], "--window"),
    (["lifelong", "--delays", "2,2,10"], "--delays"),
    (["gen-data", "--instances", "-1"], "--instances"),
    (["gen-data", "--workers", "0"], "--workers"),
    (["gen-data", "--time-limit", "-1"], "--time-limit"),
    (["gen-data", "--comm-radius", "nan"], "--comm-radius"),
    (["gen-data", "--fov", "0"], "--fov"),
    (["train-nar", "--epochs", "0"], "--epochs"),
    (["train-nar", "--lr", "-1e-3"], "--lr"),
    (["train-nar", "--batch-agents", "0"], "--batch-agents"),
    (["train-nar", "--max-batches", "-1"], "--max-batches"),
    (["train-nar", "--seed", "-7"], "--seed"),
    (["aggregate-nar", "--checkpoint", "x.pt", "--every", "0"], "--every"),
    (["aggregate-nar", "--checkpoint", "x.pt", "--per-episode", "-1"], "--per-episode"),
    (["collect-llm", "--episodes", "-1"], "--episodes"),
    (["collect-llm", "--time-limit", "nan"], "--time-limit"),
    (["train-fusion", "--steps", "0"], "--steps"),
    (["train-fusion", "--cases", "-1"], "--cases"),
    (["train-fusion", "--lr", "inf"], "--lr"),
    (["train-fusion", "--d-model", "-128"], "--d-model"),
    (["make-params", "--cell-size", "0"], "--cell-size"),
    (["make-params", "--seed", "-1"], "--seed"),
])
def test_every_subcommand_rejects_meaningless_numbers(capsys, argv, option):
    line = usage_error(capsys, argv)
    assert line.startswith(f"llm-nar {argv[0]}: error: argument {option}: "), line


@pytest.mark.parametrize("value, part", [("x,2,10", "rate"), ("0.02,0,10", "lo"), ("0.02,2,y", "hi"),
                                         ("0.02,5,3", "hi")])
def test_bad_delays_name_the_part(capsys, value, part):
    for argv in (["evaluate", "--delays", value], ["lifelong", "--delays", value]):
        line = usage_error(capsys, argv)
        assert line.startswith(f"llm-nar {argv[0]}: error: argument --delays: delays: {part} "), line


def test_zero_keeps_its_documented_meaning():
    from llm_nar_ros.cli import build_parser

    parser = build_parser()
    assert parser.parse_args(["train-fusion", "--cases", "0"]).cases == 0          # 0 = all
    assert parser.parse_args(["train-nar", "--max-batches", "0"]).max_batches == 0  # 0 = all
    assert parser.parse_args(["evaluate", "--livelock-noise", "0"]).livelock_noise == 0.0
    args = parser.parse_args(["solve", "--random", "8", "--agents", "4", "--seed", "0", "--obstacles", "0",
                              "--time-limit", "0.5"])
    assert (args.seed, args.obstacles, args.time_limit) == (0, 0.0, 0.5)


def test_the_console_script_exits_2_with_one_error_line(tmp_path):
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "llm_nar_ros.cli", "solve", "--random", "8", "--agents", "-3"],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.splitlines()[-1] == "llm-nar solve: error: argument --agents: must be at least 1, got -3"


@pytest.mark.parametrize("planner", ["lacam", "lacam_nar"])
def test_solve_lacam_json(capsys, planner):
    """LaCAM* from a MovingAI file: a valid plan in file coordinates, the first plan's figures, schema-valid."""
    from llm_nar_ros.core.instance import load_instance
    from llm_nar_ros.core.movingai import file_cell   # (the row flip is its own inverse)

    argv = ["solve", "--map", str(MAP32), "--scen", str(SCEN32), "--agents", "30", "--planner", planner,
            "--first-solution", "--json"]
    rc, data, err = run_json(capsys, argv)
    assert rc == 0 and data["solved"] and data["planner"] == planner and "seed: " in err
    inst = load_instance(MAP32, SCEN32, 30)
    paths = [[file_cell(inst.grid, tuple(c)) for c in p] for p in data["paths"]]
    assert check_plan(inst, paths) == []
    assert data["soc"] == data["first_soc"] >= data["lower_bound"] and data["refinement_rounds"] == 0
    assert data["optimal"] is False and 0 <= data["first_solution_s"] <= data["runtime_s"]
    jsonschema.validate(data, json.loads(SCHEMA.read_text()), cls=jsonschema.Draft202012Validator)


def test_solve_lacam_refines_within_its_time_limit(capsys):
    rc, data, _ = run_json(capsys, ["solve", "--random", "20", "--obstacles", "0.1", "--agents", "40",
                                    "--planner", "lacam", "--time-limit", "2", "--json"])
    assert rc == 0 and data["solved"] and data["soc"] <= data["first_soc"]
    assert data["refinement_rounds"] > 0 or data["soc"] == data["lower_bound"]
    assert data["second_soc"] is None or data["soc"] <= data["second_soc"]
    jsonschema.validate(data, json.loads(SCHEMA.read_text()), cls=jsonschema.Draft202012Validator)
    inst = generate_instance(20, 0.1, 40, 0)
    assert check_plan(inst, [[tuple(c) for c in p] for p in data["paths"]]) == []


def test_make_params_for_a_large_fleet_on_a_movingai_map(capsys, tmp_path):
    """One params file for 64 robots on a MovingAI map, from its scenario or seeded random starts; the
    fleet block validates and the starts/goals are the instance's."""
    from llm_nar_ros.core.instance import load_instance
    from llm_nar_ros.core.params_file import read_params

    rc, out, _ = run(capsys, ["make-params", "--map", str(MAP32), "--scen", str(SCEN32), "--agents", "20",
                              "--out", str(tmp_path)])
    assert rc == 0 and "wrote" in out
    doc, fleet = read_params(tmp_path / "random-32-32-10_agents-20.yaml")
    inst = load_instance(MAP32, SCEN32, 20)
    assert len(fleet.robots) == 20 and fleet.instance.starts == inst.starts and fleet.instance.goals == inst.goals
    assert "/**/expert" in doc and "/**/kinematic_sim" in doc
    rc, _, _ = run(capsys, ["make-params", "--map", str(MAP32), "--agents", "64", "--seed", "3",
                            "--out", str(tmp_path / "r")])
    _, fleet = read_params(tmp_path / "r" / "random-32-32-10_agents-64.yaml")
    assert rc == 0 and len(fleet.robots) == 64 and len(set(fleet.instance.starts)) == 64
    assert fleet.pose_topics == "fleet"                           # one PoseArray per frame from 32 robots on
    assert run(capsys, ["make-params", "--map", str(MAP32)])[0] == 2          # no --agents
    assert run(capsys, ["make-params", "--scen", str(SCEN32)])[0] == 2        # --scen without --map


def test_ctrl_c_ends_a_long_command_with_one_line_and_130(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    # A real process interrupted as from a terminal while it measures: no traceback, the file kept.
    out = tmp_path / "res"
    proc = subprocess.Popen([sys.executable, "-m", "llm_nar_ros.cli", "evaluate", "--planner", "expert", "--cells",
                             "paper", "--episodes", "50", "--out", str(out), "--no-progress", "--no-plots"],
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not ((out / "expert.jsonl").is_file() and (out / "expert.jsonl").read_text().count("\n") >= 1):
        assert proc.poll() is None and time.monotonic() < deadline, "no episode was written"
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == 130, err
    assert "Traceback" not in err and f"resume with the same command and --out {out}" in err.splitlines()[-1]
