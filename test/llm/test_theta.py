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


def test_dist_holds_the_distribution_in_the_action_order_of_the_onehot():
    # move_probs come in the scored words' order (up, down, left, right, stay); Theta must hold them in the
    # action order (stay, up, down, left, right), as the one-hot that stands in for a missing distribution.
    p = parse_reply("Agent 1: down\nAgent 2: stay\nAgent 3: up", GRID, [(1, 1), (2, 2), (1, 2)])
    assert all(p.valid) and len(set(p.actions)) == 3
    probs = [[0.1, 0.6, 0.1, 0.1, 0.1], [0.05, 0.05, 0.05, 0.05, 0.8], [0.7, 0.1, 0.1, 0.05, 0.05]]
    reply = Reply(text="", latency_s=0.0, meta={"move_probs": probs})
    t = theta("dist", p, reply)
    np.testing.assert_array_equal(t[:, :5].argmax(1), p.actions)
    np.testing.assert_allclose(t[1, :5], [0.8, 0.05, 0.05, 0.05, 0.05])
    np.testing.assert_array_equal(theta("dist", p, None), theta("onehot", p, None))   # no distribution


def test_all_is_onehot_dist_and_hidden_side_by_side():
    text = "Agent 1: up\nAgent 2: left"
    p = parse_reply(text, GRID, POS)
    reply = Reply(text=text, latency_s=0.0, hidden=np.ones((2, 4), np.float32), token_spans=[(0, 11), (12, 25)],
                  meta={"move_probs": [[0.9, 0.0, 0.0, 0.0, 0.1], [0.0, 0.0, 0.8, 0.1, 0.1], [0, 0, 0, 0, 1.0]]})
    t = theta("all", p, reply, hidden_width=4)
    assert t.shape == (3, 16) and theta_width("all", 4) == 16
    np.testing.assert_array_equal(t[:, :6], theta("onehot", p, reply))
    np.testing.assert_array_equal(t[:, 6:12], theta("dist", p, reply))
    np.testing.assert_array_equal(t[:, 12:], theta("hidden", p, reply, hidden_width=4))
