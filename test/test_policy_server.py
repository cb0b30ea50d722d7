"""``llm-nar policy-server``: JSON lines in, one reply line out each; a bad request gets an error naming its field
and the server keeps serving; a good act gets one valid action per robot."""

from __future__ import annotations

import io
import json
import subprocess

import pytest

from llm_nar_ros.commands.policy_server import PolicySession, serve
from llm_nar_ros.core.env import resolve_joint_action
from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.planners.lifelong import make_lifelong_planner

# 6 x 5, text rows top first: row r holds y = 4 - r.
ROWS = ["......",
        ".@@...",
        "......",
        "...@..",
        "......"]
AGENTS = [[0, 0], [5, 0], [0, 4], [5, 4], [2, 2], [3, 2], [0, 2], [5, 2]]
GOALS = [[5, 4], [0, 4], [5, 0], [0, 0], [3, 2], [2, 2], None, [1, 0]]
RESET = {"op": "reset", "rows": ROWS, "agents": AGENTS}
ACT = {"op": "act", "step": 0, "agents": AGENTS, "goals": GOALS}


def replies(*requests) -> list[dict]:
    """What serve() answers to these request lines (a str is sent as it is, anything else as JSON)."""
    lines = "".join((r if isinstance(r, str) else json.dumps(r)) + "\n" for r in requests)
    out = io.StringIO()
    serve(PolicySession(make_lifelong_planner("pibt", seed=0)), io.StringIO(lines), out)
    return [json.loads(line) for line in out.getvalue().splitlines()]


def check_valid(actions) -> None:
    assert len(actions) == len(AGENTS) and all(isinstance(a, int) and 0 <= a <= 4 for a in actions), actions
    grid = GridMap.from_rows(ROWS)
    _, executed, _, _ = resolve_joint_action(grid, [tuple(a) for a in AGENTS], actions)
    assert executed == actions   # nothing the environment's rules would turn into a stay


@pytest.mark.parametrize("request_line, field", [
    ("{not json", "request: not JSON"),
    ("[1, 2]", "request: expected a JSON object"),
    ({"op": "fly"}, "op: unknown \"fly\""),
    ({"rows": ROWS}, "op: unknown null"),
    ({"op": "reset", "agents": AGENTS}, "rows: missing"),
    ({"op": "reset", "rows": ROWS[:2] + ["...."] + ROWS[3:], "agents": AGENTS}, "rows:2: row has 4 cells"),
    ({"op": "reset", "rows": ROWS, "agents": AGENTS[:7] + [[1, 3]]}, "agents[7]: [1, 3] is an obstacle"),
    ({"op": "reset", "rows": ROWS, "agents": AGENTS[:7] + [[6, 0]]}, "agents[7]: [6, 0] is off the 6 x 5 map"),
    ({"op": "reset", "rows": ROWS, "agents": AGENTS[:7] + [[0, 0]]}, "agents[7]: [0, 0] is also agents[0]'s cell"),
    ({**ACT, "agents": AGENTS[:7]}, "agents: expected 8 entries"),
    ({**ACT, "goals": GOALS[:7] + [[1.5, 0]]}, "goals[7]: expected [x, y] of two whole numbers"),
    ({**ACT, "step": -1}, "step: expected a whole number >= 0"),
    ({"op": "act", "agents": AGENTS, "goals": GOALS}, "step: missing"),
])
def test_a_bad_request_gets_an_error_naming_its_field_and_the_server_keeps_serving(request_line, field):
    first = RESET if not (isinstance(request_line, dict) and request_line.get("op") == "reset") else None
    sent = ([first] if first else []) + [request_line, RESET, ACT]
    got = replies(*sent)
    assert len(got) == len(sent)
    bad = got[len(sent) - 3]
    assert set(bad) == {"error"} and field in bad["error"], bad
    assert got[-2] == {"ok": True}
    check_valid(got[-1]["actions"])


def test_act_before_reset_is_refused_then_a_good_act_gets_8_valid_actions():
    got = replies(ACT, {"op": "stats"}, RESET, ACT, {**ACT, "step": 1}, {"op": "stats"})
    assert got[0] == {"error": "op: 'act' before any 'reset'"} and got[1] == {"error": "op: 'stats' before any 'reset'"}
    assert got[2] == {"ok": True}
    for reply in got[3:5]:
        assert set(reply) == {"actions", "plan_time_s"} and reply["plan_time_s"] >= 0
        check_valid(reply["actions"])
    assert got[3]["actions"][:4] != [0, 0, 0, 0]   # robots with far goals move
    assert "distance_maps" in got[5]


def test_a_planner_failure_is_answered_and_the_server_goes_on():
    class Failing:
        calls = 0

        def reset(self, grid, starts):
            pass

        def act(self, positions, goals, step):
            Failing.calls += 1
            if Failing.calls == 1:
                raise RuntimeError("a bug")
            return [0] * len(positions)

    out = io.StringIO()
    lines = "".join(json.dumps(r) + "\n" for r in (RESET, ACT, ACT))
    serve(PolicySession(Failing()), io.StringIO(lines), out)
    got = [json.loads(line) for line in out.getvalue().splitlines()]
    assert got[1] == {"error": "internal: RuntimeError: a bug"} and got[2]["actions"] == [0] * 8


def run_server(stdin: str, *options: str) -> subprocess.CompletedProcess:
    return subprocess.run(["llm-nar", "policy-server", *options], input=stdin, capture_output=True, text=True,
                          timeout=120)


def test_the_command_answers_one_json_line_per_request_and_ends_on_close():
    requests = [RESET, "oops", ACT, {"op": "close"}, ACT]
    proc = run_server("".join((r if isinstance(r, str) else json.dumps(r)) + "\n" for r in requests),
                      "--planner", "pibt", "--seed", "7")
    assert proc.returncode == 0, proc.stderr
    got = [json.loads(line) for line in proc.stdout.splitlines()]   # every stdout line is a reply
    assert got[0] == {"ok": True} and "error" in got[1] and got[3] == {"ok": True} and len(got) == 4
    check_valid(got[2]["actions"])
    assert "seed 7" in proc.stderr and "Traceback" not in proc.stderr


def test_the_command_ends_with_0_on_eof_and_refuses_options_of_other_planners():
    proc = run_server(json.dumps(RESET) + "\n", "--planner", "pibt")
    assert proc.returncode == 0 and proc.stdout.splitlines() == ['{"ok": true}'], proc.stderr
    proc = run_server("", "--planner", "pibt", "--commit", "5")
    assert proc.returncode == 2 and "--commit and --time-limit apply to the windowed planners" in proc.stderr
    assert proc.stdout == ""
