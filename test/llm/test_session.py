"""The session: the reset rule (m rounds, or k rounds of only invalid answers), fallback on backend failure,
bounded history and the transcript. The backend here is a scripted test double (ScriptedBackend) at the
backend interface; the real backends have their own tests."""

import json

from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.llm.backends.base import BackendError, BackendTimeout, Reply
from llm_nar_ros.llm.session import LlmSession

GRID = GridMap.empty(4)
GOALS = [(3, 3), (0, 3)]
POS = [(0, 0), (3, 0)]


class ScriptedBackend:
    """Test double: answers from a list (a str is a reply, an exception is raised) and records calls."""

    name = "scripted"

    def __init__(self, script):
        self.script, self.calls = list(script), []

    def chat(self, messages, *, max_tokens=256, stop_after_agents=None):
        self.calls.append([dict(m) for m in messages])
        item = self.script.pop(0)
        if isinstance(item, Exception):
            raise item
        return Reply(text=item, latency_s=0.0)

    def close(self):
        pass


GOOD = "Agent 1: up\nAgent 2: up"
BAD = "I am not sure."


def run(script, steps, **kw):
    backend = ScriptedBackend(script)
    session = LlmSession(backend, GRID, GOALS, t_max=12, **kw)
    results = [session.step(POS, t) for t in range(steps)]
    return backend, session, results


def test_reset_after_m_rounds():
    backend, session, results = run([GOOD] * 12, 12)
    assert [r.reset_before for r in results] == [False] * 5 + [True] + [False] * 4 + [True, False]
    assert [r.round_in_session for r in results] == [1, 2, 3, 4, 5, 1, 2, 3, 4, 5, 1, 2]
    assert session.stats.resets == 2
    # history grows within a session (system + 2 per earlier round + the new user turn) and restarts after
    assert [len(c) for c in backend.calls[:7]] == [2, 4, 6, 8, 10, 2, 4]
    assert all(c[0]["role"] == "system" for c in backend.calls)


def test_reset_after_three_rounds_of_only_invalid_answers():
    backend, session, results = run([BAD, BAD, BAD, GOOD, GOOD], 5)
    assert [r.reset_before for r in results] == [False, False, False, True, False]
    assert results[0].actions == [0, 0] and results[0].parse.invalid == 2
    assert session.stats.invalid_answers == 6 and session.stats.answers == 10


def test_a_partly_valid_round_breaks_the_streak():
    _, session, results = run([BAD, BAD, "Agent 1: up", BAD, BAD, GOOD], 6, rounds_per_session=10)
    assert not any(r.reset_before for r in results)
    assert results[2].actions == [1, 0]


def test_backend_failure_falls_back_to_stay_and_counts():
    _, session, results = run([BackendTimeout("slow"), BackendError("down"), BackendError("down"), GOOD], 4,
                              rounds_per_session=10)
    assert [r.fallback for r in results] == [True, True, True, False]
    assert all(r.actions == [0, 0] for r in results[:3]) and results[3].actions == [1, 1]
    assert "slow" in results[0].error
    assert results[3].reset_before  # three rounds without a usable answer
    assert session.stats.fallbacks == 3


def test_transcript_has_one_json_line_per_round(tmp_path):
    path = tmp_path / "t.jsonl"
    backend = ScriptedBackend([GOOD, BAD])
    session = LlmSession(backend, GRID, GOALS, t_max=12, transcript=path, episode="ep1")
    session.step(POS, 0)
    session.step(POS, 1)
    session.close()
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    assert [r["step"] for r in lines] == [0, 1] and lines[0]["episode"] == "ep1"
    assert lines[0]["reply"] == GOOD and lines[1]["parse"]["invalid"] == 2
    assert lines[1]["messages"][-1]["role"] == "user" and "Step 1 of at most 12." in lines[1]["messages"][-1]["content"]
