"""Theta: one-hot + validity, hidden states pooled over exactly an agent's reply line, fixed widths."""

import numpy as np
import pytest

from llm_nar_ros.core.grid import GridMap
from llm_nar_ros.llm.backends.base import Reply
from llm_nar_ros.llm.parse import parse_reply
from llm_nar_ros.llm.theta import theta, theta_width

GRID = GridMap.empty(4)
POS = [(0, 0), (2, 2), (3, 3)]


def test_onehot_and_validity():
    p = parse_reply("Agent 1: up\nAgent 2: fly", GRID, POS)
    t = theta("onehot", p, None)
    assert t.shape == (3, 6) and t.dtype == np.float32
    np.testing.assert_array_equal(t[0], [0, 1, 0, 0, 0, 1])   # up, valid
    np.testing.assert_array_equal(t[1], [1, 0, 0, 0, 0, 0])   # stay, invalid
    np.testing.assert_array_equal(t[2], [1, 0, 0, 0, 0, 0])   # no answer


def test_hidden_pools_the_tokens_of_each_agent_line():
    text = "Ok.\nAgent 1: up\nAgent 3: left\n"
    # one "token" per character-pair: spans [0,2), [2,4), ...; hidden state of token k is k
    spans = [(k, min(k + 2, len(text))) for k in range(0, len(text), 2)]
    hidden = np.arange(len(spans), dtype=np.float32)[:, None].repeat(4, 1)
    reply = Reply(text=text, latency_s=0.0, hidden=hidden, token_spans=spans)
    p = parse_reply(text, GRID, POS)
    t = theta("hidden", p, reply, hidden_width=4)
    a, b = p.spans[0]
    expect = np.mean([k for k, (s, e) in enumerate(spans) if e > a and s < b])
    assert t[0, 0] == pytest.approx(expect) and not t[1].any() and t[2, 0] > t[0, 0]
    both = theta("both", p, reply, hidden_width=4)
    assert both.shape == (3, 10) and theta_width("both", 4) == 10


def test_hidden_without_backend_states_is_zeros_of_the_fixed_width():
    p = parse_reply("Agent 1: up", GRID, POS)
    assert not theta("hidden", p, Reply(text="Agent 1: up", latency_s=0), hidden_width=8).any()
    with pytest.raises(ValueError, match="unknown kind"):
        theta("tokens", p, None)
