"""Fixtures shared by every test directory; helpers they use live in ``test/support`` (importable as
``support.*``: this directory is put on ``sys.path``).

- ``chat_server``: the scripted loopback OpenAI-compatible server of ``support.openai_server`` (real HTTP on
  127.0.0.1), shut down at teardown; used by the HTTP backend tests and by the llm_prompter node tests (the
  node runs in its own process and talks to the server in the test process).
- ``closed_port_url``: a base URL on a loopback port that nothing listens on.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)

from support.openai_server import ChatServer, closed_port  # noqa: E402


@pytest.fixture
def chat_server():
    server = ChatServer()
    yield server
    server.shutdown()


@pytest.fixture
def closed_port_url():
    """A base URL on a loopback port that nothing listens on (bound for a moment, then closed)."""
    return f"http://127.0.0.1:{closed_port()}/v1"
