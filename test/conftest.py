"""Fixtures shared by every test directory; helpers they use live in ``test/support`` (importable as
``support.*``: this directory is put on ``sys.path``).

- ``chat_server``: the scripted loopback OpenAI-compatible server of ``support.openai_server`` (real HTTP on
  127.0.0.1), shut down at teardown; used by the HTTP backend tests and by the llm_prompter node tests (the
  node runs in its own process and talks to the server in the test process).
- ``closed_port_url``: a base URL on a loopback port that nothing listens on.

DDS domains: every test takes its domain from ``llm_nar_ros.domains`` (blocks that do not overlap). Where
``$LLM_NAR_DOMAIN_BASE`` is unset, one base is drawn per run and put into the environment (so bring-ups and
nodes started by the tests inherit it); the pytest header prints it, and setting it repeats a run's domains.

Signals: a run started in the background (``nohup make test &``, a CI runner) ignores SIGINT, and an ignored
signal is inherited through exec, so a command a test interrupts as from a terminal would never see it.
Each test process takes SIGINT back (its children then start with the default disposition).
"""

from __future__ import annotations

import os
import random
import signal
import sys
from pathlib import Path

import pytest

from llm_nar_ros.domains import BASE_VARIABLE

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)

from support.openai_server import ChatServer, closed_port  # noqa: E402

if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

if not os.environ.get(BASE_VARIABLE, "").strip():
    # Drawn, not fixed: two checkouts testing on one host at once rarely meet on a domain.
    os.environ[BASE_VARIABLE] = str(random.SystemRandom().randrange(101))


def pytest_report_header(config):
    return f"DDS domains: ${BASE_VARIABLE}={os.environ[BASE_VARIABLE]} (python -m llm_nar_ros.domains)"


@pytest.fixture
def chat_server():
    server = ChatServer()
    yield server
    server.shutdown()


@pytest.fixture
def closed_port_url():
    """A base URL on a loopback port that nothing listens on (bound for a moment, then closed)."""
    return f"http://127.0.0.1:{closed_port()}/v1"
