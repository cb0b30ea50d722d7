"""The tree mask and prefix helpers of batched move scoring (no model needed)."""

from __future__ import annotations

import numpy as np

from llm_nar_ros.llm.backends.scoring import MoveScores, common_prefix, tree_mask


def test_common_prefix():
    assert common_prefix([[1, 2, 3], [1, 2, 4], [1, 2]]) == 2
    assert common_prefix([[5], [6]]) == 0
    assert common_prefix([[1, 2]]) == 2
    assert common_prefix([]) == 0


def test_tree_mask_branches_see_the_prefix_and_themselves_only():
    m = tree_mask(2, [2, 1], 0)[0, 0].numpy()
    # rows: branch 0 (2 tokens), branch 1 (1 token); columns: prefix (2) then the same 3 tokens
    want = np.array([[1, 1, 1, 0, 0],
                     [1, 1, 1, 1, 0],
                     [1, 1, 0, 0, 1]], bool)
    np.testing.assert_array_equal(m, want)


def test_tree_mask_leaves_see_their_whole_branch_and_themselves():
    m = tree_mask(1, [2], 2)[0, 0].numpy()
    # rows: b0, b1, leaf0, leaf1
    want = np.array([[1, 1, 0, 0, 0],
                     [1, 1, 1, 0, 0],
                     [1, 1, 1, 1, 0],
                     [1, 1, 1, 0, 1]], bool)
    np.testing.assert_array_equal(m, want)


def test_probs_renormalise_the_five_words():
    s = MoveScores(logprobs=np.log(np.array([[0.1, 0.1, 0.1, 0.1, 0.2]], np.float32)), moves=[4])
    np.testing.assert_allclose(s.probs, [[1 / 6, 1 / 6, 1 / 6, 1 / 6, 2 / 6]], rtol=1e-5)


def test_dist_theta_is_the_five_way_distribution_with_the_validity_flag():
    from llm_nar_ros.llm.backends.base import Reply
    from llm_nar_ros.llm.parse import parse_reply
    from llm_nar_ros.llm.theta import needs_hidden, theta, theta_width
    from llm_nar_ros.core.grid import GridMap

    grid = GridMap.from_rows(["...", "...", "..."])
    parse = parse_reply("Agent 1: up\nAgent 2: left", grid, [(1, 1), (0, 0)])    # agent 2's move leaves the map
    probs = [[0.1, 0.6, 0.1, 0.1, 0.1], [0.2, 0.2, 0.2, 0.3, 0.1]]
    t = theta("dist", parse, Reply(text="", latency_s=0.0, meta={"move_probs": probs}))
    assert t.shape == (2, theta_width("dist")) == (2, 6)
    # move_probs in the scored words' order (up, down, left, right, stay), Theta in the action order
    np.testing.assert_allclose(t[:, :5], np.asarray(probs)[:, [4, 0, 1, 2, 3]])
    assert list(t[:, 5]) == [1.0, 0.0] and not needs_hidden("dist") and needs_hidden("both")
    # Without a distribution (joint reply, HTTP): the one-hot of the parsed action.
    np.testing.assert_array_equal(theta("dist", parse, None), theta("onehot", parse, None))
