"""Reference optimum for tiny instances: A* over the joint state space (test helper, not a planner).

A state is (positions, parked): a parked agent stands on its goal for good. Each joint step costs one per
unparked agent; after a step an agent on its goal may park. Minimising this cost is exactly the sum of
arrival steps with vertex and swap conflicts forbidden. Exponential: only for <= 3 agents on <= 5x5 maps.
"""

from __future__ import annotations

import heapq
import itertools

from llm_nar_ros.core.instance import MAPFInstance


def optimal_soc(instance: MAPFInstance) -> int | None:
    grid = instance.grid
    n = instance.num_agents
    goals = instance.goals
    dist = [grid.distances_from(g) for g in goals]
    moves = {c: [c] + grid.neighbours(c) for c in grid.free_cells()}

    def h(pos, parked):
        return sum(int(dist[i][pos[i][1], pos[i][0]]) for i in range(n) if not parked[i])

    def park_options(pos, parked):
        can = [i for i in range(n) if not parked[i] and pos[i] == goals[i]]
        for k in range(len(can) + 1):
            for subset in itertools.combinations(can, k):
                new = list(parked)
                for i in subset:
                    new[i] = True
                yield tuple(new)

    start = tuple(instance.starts)
    counter = itertools.count()
    open_ = []
    best = {}
    for parked in park_options(start, (False,) * n):
        state = (start, parked)
        best[state] = 0
        heapq.heappush(open_, (h(start, parked), next(counter), 0, state))
    while open_:
        f, _, g, (pos, parked) = heapq.heappop(open_)
        if g > best.get((pos, parked), 1 << 30):
            continue
        if all(parked):
            return g
        step_cost = sum(not p for p in parked)
        options = [[pos[i]] if parked[i] else moves[pos[i]] for i in range(n)]
        for nxt in itertools.product(*options):
            if len(set(nxt)) < n:
                continue
            if any(nxt[i] == pos[j] and nxt[j] == pos[i] for i in range(n) for j in range(i + 1, n)
                   if pos[i] != nxt[i]):
                continue
            ng = g + step_cost
            for new_parked in park_options(nxt, parked):
                state = (nxt, new_parked)
                if ng < best.get(state, 1 << 30):
                    best[state] = ng
                    heapq.heappush(open_, (ng + h(nxt, new_parked), next(counter), ng, state))
    return None
