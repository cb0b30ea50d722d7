"""Acting: every mode ends in an executable joint action; PIBT shielding never proposes a conflict."""

import numpy as np
import pytest

from llm_nar_ros.core.env import MAPFEnv, resolve_joint_action
from llm_nar_ros.core.grid import ACTION_DELTAS, GridMap
from llm_nar_ros.core.instance import generate_instance
from llm_nar_ros.nar.acting import PibtShield, choose_actions
from llm_nar_ros.nar.features import GoalDistances


def test_shield_proposals_are_conflict_free_for_any_preferences():
    rng = np.random.default_rng(0)
    for seed in range(30):
        inst = generate_instance(8, 0.1, 16, seed)
        shield = PibtShield(inst.grid, inst.goals, [i / 100 for i in range(16)])
        positions = list(inst.starts)
        for _ in range(10):
            prefs = rng.normal(size=(16, 5))
            proposed = shield(positions, prefs)
            nxt, executed, invalid, reverted = resolve_joint_action(inst.grid, positions, proposed)
            assert invalid == [] and reverted == [] and executed == proposed
            positions = nxt


def test_shield_prevents_a_swap_that_greedy_would_try():
    grid = GridMap.from_ascii("...")
    positions = [(0, 0), (1, 0)]
    prefs = np.full((2, 5), -5.0)
    prefs[0, 4] = 5.0   # agent 0 wants right (into agent 1)
    prefs[1, 3] = 5.0   # agent 1 wants left (into agent 0): a swap
    prefs[:, 0] = 0.0   # stay is the second choice
    proposed, executed = choose_actions("greedy", grid, positions, prefs)
    assert proposed == [4, 3] and executed == [0, 0]   # the rules revert both
    shield = PibtShield(grid, [(2, 0), (0, 0)], [0.2, 0.1])
    proposed, executed = choose_actions("shielded", grid, positions, prefs, shield=shield)
    assert executed == proposed
    nxt, *_ = resolve_joint_action(grid, positions, executed)
    assert nxt != positions  # somebody moved: agent 0 has priority and pushes agent 1 on to (2, 0)
    assert proposed == [4, 4]


def test_shield_with_distance_preferences_solves_crossings():
    """With preferences from true distances alone, PIBT brings nearly every agent home within T_max (a
    sanity check of the search, independent of the network; PIBT is not complete within a step limit)."""
    solved, rates = 0, []
    for seed in range(20):
        inst = generate_instance(8, 0.0, 8, seed)
        dist = GoalDistances(inst.grid, inst.goals)
        shield = PibtShield(inst.grid, inst.goals, [i / 100 for i in range(8)])
        env = MAPFEnv(inst)
        while not env.done:
            prefs = np.empty((8, 5))
            for i, (x, y) in enumerate(env.positions):
                for a, (dx, dy) in enumerate(ACTION_DELTAS):
                    c = (x + dx, y + dy)
                    prefs[i, a] = -dist.at(i, c) if inst.grid.is_free(c) else -1e9
            env.step(shield(env.positions, prefs))
        solved += env.metrics().csr
        rates.append(env.metrics().success_rate)
    assert solved >= 17 and np.mean(rates) >= 0.97, (solved, np.mean(rates))


def test_sampling_needs_a_generator_and_is_seeded():
    grid = GridMap.empty(4)
    logits = np.zeros((2, 5))
    with pytest.raises(ValueError, match="seeded generator"):
        choose_actions("sample", grid, [(0, 0), (3, 3)], logits)
    a = choose_actions("sample", grid, [(0, 0), (3, 3)], logits, np.random.default_rng(5))
    b = choose_actions("sample", grid, [(0, 0), (3, 3)], logits, np.random.default_rng(5))
    assert a == b
    with pytest.raises(ValueError, match="unknown acting mode"):
        choose_actions("best", grid, [(0, 0)], logits[:1])


def _distance_rollout(inst, **shield_options):
    """Roll PIBT out with preferences from the true distance alone (a network stand-in that, like the real
    one, cannot see where other agents park)."""
    n = inst.num_agents
    dist = GoalDistances(inst.grid, inst.goals)
    shield = PibtShield(inst.grid, inst.goals, [i / 100 for i in range(n)], distances=dist, **shield_options)
    env = MAPFEnv(inst)
    while not env.done:
        prefs = np.empty((n, 5))
        for i, (x, y) in enumerate(env.positions):
            for a, (dx, dy) in enumerate(ACTION_DELTAS):
                c = (x + dx, y + dy)
                prefs[i, a] = -dist.at(i, c) - 0.5 * (a == 0) if inst.grid.is_free(c) else -1e9
        proposed = shield(env.positions, prefs)
        _, executed, invalid, reverted = resolve_joint_action(inst.grid, env.positions, proposed)
        assert executed == proposed and not invalid and not reverted
        env.step(proposed)
    return env.metrics(), shield


def test_escape_breaks_livelocks_of_a_policy_blind_to_parked_agents():
    before, after, escapes = [], [], 0
    for seed in range(50):
        inst = generate_instance(8, 0.1, 8, seed)
        m0, _ = _distance_rollout(inst)
        m1, shield = _distance_rollout(inst, escape=True)
        before.append(m0.success_rate)
        after.append(m1.success_rate)
        escapes += shield.escapes
    assert escapes > 0
    assert np.mean(after) > np.mean(before), (np.mean(before), np.mean(after))


def test_spare_parked_prefers_an_equally_short_move():
    grid = GridMap.empty(3)
    # agent 0 at (0, 0) heads for (1, 1); agent 1 is parked on its goal (1, 0). Right and up are equally
    # short; the "network" prefers right (through the parked agent).
    positions, goals = [(0, 0), (1, 0)], [(1, 1), (1, 0)]
    prefs = np.array([[0.0, 1.0, -5.0, -5.0, 2.0], [3.0, 0.0, 0.0, 0.0, 0.0]])
    plain = PibtShield(grid, goals, [0.2, 0.1])
    assert plain(positions, prefs)[0] == 4
    spare = PibtShield(grid, goals, [0.2, 0.1], distances=GoalDistances(grid, goals))
    assert spare(positions, prefs) == [1, 0] and spare.demoted == 1


def _detour_by_whole_search(grid, goal, position, blocked):
    """The detour scores from distances of a search of the whole map (what _detour_prefs stops short of)."""
    import collections

    dist, queue = {goal: 0}, collections.deque([goal])
    while queue:
        u = queue.popleft()
        for v in grid.neighbours(u):
            if v not in dist and v not in blocked:
                dist[v] = dist[u] + 1
                queue.append(v)
    out = np.full(5, -1e6)
    for a, (dx, dy) in enumerate(ACTION_DELTAS):
        v = (position[0] + dx, position[1] + dy)
        if v in dist:
            out[a] = -dist[v] - (0.5 if a == 0 else 0.0)
    return out


@pytest.mark.parametrize("seed", range(6))
def test_a_detour_stopped_once_the_agents_next_cells_are_reached_scores_as_a_whole_map_search(seed):
    rng = np.random.default_rng(seed)
    inst = generate_instance(14, 0.2, 30, seed)
    positions = list(inst.starts)
    free_goals = [i for i, g in enumerate(inst.goals) if g not in inst.starts]
    for i in free_goals[:int(rng.integers(5, 20))]:
        positions[i] = inst.goals[i]                           # some agents parked on their goals
    assert len(set(positions)) == len(positions) and sum(p == g for p, g in zip(positions, inst.goals)) >= 5
    shield = PibtShield(inst.grid, inst.goals, [i / 100 for i in range(30)], escape=True)
    parked = {p for p, g in zip(positions, inst.goals) if p == g}
    for i in range(30):
        blocked = parked - {positions[i], inst.goals[i]}
        want = _detour_by_whole_search(inst.grid, inst.goals[i], positions[i], blocked)
        assert shield._detour_prefs(i, positions, parked).tolist() == want.tolist(), i
