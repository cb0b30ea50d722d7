"""CBS's conflict choice and lower bounds (``cbs.py`` has the search): ICBS prioritisation of the conflicts,
the CG heuristic (a minimum vertex cover of the cardinal-conflict graph) and the WDG heuristic (exact
pairwise extra costs, each a small CBS of two agents, combined by an edge-weighted minimum vertex cover).
"""

from __future__ import annotations

from .cbs_node import CBSNode


class Heuristics:
    """Conflict choice and the ``h`` of a node, a mixin of ``CBS``: it uses the solver's options, its MDDs and
    constraints (``_node_mdd``, ``_items_for``), ``_cardinality``, its clock (``_check_time``) and, for the WDG
    weights, its pairwise search (``_solve_pair``: the solver passes itself in, so this module needs no CBS)."""

    def _classify(self, node: CBSNode) -> tuple[tuple, int]:
        """Pick the conflict to split on; set ``node.h`` (CG heuristic) as a side effect."""
        opts = self.options
        if not opts.prioritize_conflicts:
            node.h = 0
            return min(node.conflicts, key=lambda c: (c[3], c[1], c[2], c[0])), 0
        best, best_key = None, None
        cardinal_pairs: set[tuple[int, int]] = set()
        order = opts.conflict_order
        load = [0] * len(self.starts)
        if order == "busiest":
            for c in node.conflicts:
                load[c[1]] += 1
                load[c[2]] += 1
        for c in node.conflicts:
            self._check_time()
            card = self._cardinality(node, c)
            if card == 2:
                cardinal_pairs.add((min(c[1], c[2]), max(c[1], c[2])))
            if order == "earliest":
                key = (-card, c[3], c[1], c[2], c[0])
            elif order == "latest":
                key = (-card, -c[3], c[1], c[2], c[0])
            else:  # "busiest": conflicts of the agents most involved first
                key = (-card, -(load[c[1]] + load[c[2]]), c[3], c[1], c[2], c[0])
            if best_key is None or key < best_key:
                best, best_key = c, key
        if opts.wdg_heuristic:
            pairs = sorted({(min(c[1], c[2]), max(c[1], c[2])) for c in node.conflicts})
            weights = {}
            for i, j in pairs:
                self._check_time()
                if (i, j) not in cardinal_pairs and not self._dependent(node, i, j):
                    continue  # some pair of their optimal paths is conflict-free: weight 0
                w = node.deltas.get((i, j))
                if w is None:
                    if (i, j) in cardinal_pairs or opts.wdg_all_pairs:
                        w = self._pair_delta(node, i, j, (i, j) in cardinal_pairs)
                    else:
                        w = 1  # dependent: the two cannot both keep their costs (the DG weight)
                    node.deltas[(i, j)] = w
                if w > 0:
                    weights[(i, j)] = w
            node.h = weighted_vertex_cover(weights)
        elif opts.cg_heuristic and cardinal_pairs:
            # The CG heuristic is the minimum vertex cover of the cardinal conflict graph: all weights 1
            # (exact on small components, a matching bound on large ones, so a big fleet cannot stall it).
            node.h = weighted_vertex_cover(dict.fromkeys(cardinal_pairs, 1))
        else:
            node.h = 0
        return best, -best_key[0]

    def _dependent(self, node: CBSNode, i: int, j: int) -> bool:
        """True when no pair of paths from the two agents' MDDs is conflict-free (joint MDD is empty)."""
        mi, mj = self._node_mdd(node, i), self._node_mdd(node, j)
        # MDDs are shared by the nodes that inherit them: memoise on their identity (the memo keeps
        # them alive, so an id cannot be reused while its entry exists).
        memo_key = (id(mi), id(mj))
        hit = self._dependency_memo.get(memo_key)
        if hit is not None:
            return hit[2]
        result = self._joint_mdd_empty(mi, mj)
        self._dependency_memo[memo_key] = (mi, mj, result)
        return result

    def _joint_mdd_empty(self, mi: list[frozenset], mj: list[frozenset]) -> bool:
        li, lj = len(mi) - 1, len(mj) - 1
        succ = self.succ
        level = {(u, w) for u in mi[0] for w in mj[0] if u != w}
        for t in range(1, max(li, lj) + 1):
            nxt = set()
            ni = mi[t] if t <= li else mi[li]
            nj = mj[t] if t <= lj else mj[lj]
            for u, w in level:
                su = [x for x in succ[u] if x in ni] if t <= li else [u]
                sw = [x for x in succ[w] if x in nj] if t <= lj else [w]
                for x in su:
                    for y in sw:
                        if x != y and not (x == w and y == u):
                            nxt.add((x, y))
            if not nxt:
                return True
            level = nxt
        return False

    def _pair_delta(self, node: CBSNode, i: int, j: int, cardinal: bool) -> int:
        """Extra cost of agents i and j solved jointly under the node's constraints (memoised)."""
        items_i, items_j = self._items_for(node, i), self._items_for(node, j)
        key = (i, j, frozenset(items_i), frozenset(items_j))
        cached = self._wdg_memo.get(key)
        if cached is not None:
            return cached
        res = self._solve_pair(i, j, items_i, items_j)
        base = len(node.paths[i]) + len(node.paths[j]) - 2
        if res.solved:
            delta = res.soc - base
        else:
            # Budget exhausted (or no joint plan found): fall back to the admissible CG weight.
            delta = 1 if cardinal else 0
        self.low_level_calls += res.low_level_calls
        self.low_level_expansions += res.low_level_expansions
        self._wdg_memo[key] = delta
        return delta


def weighted_vertex_cover(weights: dict[tuple[int, int], int]) -> int:
    """Minimum sum of integer x_v >= 0 with x_i + x_j >= w_ij for every edge: exact on small components,
    a disjoint-edge (matching) lower bound on large ones, so the heuristic stays admissible."""
    if not weights:
        return 0
    adj: dict[int, set[int]] = {}
    for i, j in weights:
        adj.setdefault(i, set()).add(j)
        adj.setdefault(j, set()).add(i)
    seen: set[int] = set()
    total = 0
    for root in sorted(adj):
        if root in seen:
            continue
        comp, stack = [], [root]
        seen.add(root)
        while stack:
            u = stack.pop()
            comp.append(u)
            for w in adj[u]:
                if w not in seen:
                    seen.add(w)
                    stack.append(w)
        comp.sort()
        edges = {e: w for e, w in weights.items() if e[0] in adj and e[0] in comp}
        if len(comp) > 12:
            used: set[int] = set()
            for (i, j), w in sorted(edges.items(), key=lambda kv: -kv[1]):
                if i not in used and j not in used:
                    used.update((i, j))
                    total += w
            continue
        total += _exact_weighted_cover(comp, edges)
    return total


def _exact_weighted_cover(vertices: list[int], edges: dict[tuple[int, int], int]) -> int:
    cap = {v: max(w for e, w in edges.items() if v in e) for v in vertices}
    best = [sum(w for w in edges.values())]  # x_i = w for one endpoint of every edge is feasible
    values: dict[int, int] = {}

    def dfs(k: int, acc: int) -> None:
        if acc >= best[0]:
            return
        if k == len(vertices):
            best[0] = acc
            return
        v = vertices[k]
        need = 0  # the least x_v that satisfies every edge to an already assigned neighbour
        for (i, j), w in edges.items():
            if i == v and j in values:
                need = max(need, w - values[j])
            elif j == v and i in values:
                need = max(need, w - values[i])
        for x in range(need, cap[v] + 1):
            values[v] = x
            dfs(k + 1, acc + x)
        del values[v]

    dfs(0, 0)
    return best[0]
