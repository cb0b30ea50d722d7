"""CBS's conflicts (``cbs.py`` has the search): finding them between paths, classifying them (cardinal,
semi-cardinal, non-cardinal) and splitting on them, with target reasoning and rectangle reasoning.

A conflict is a tuple (kind, a, b, t, x, y) of one of three kinds:
  VERTEX: a and b both at cell x at step t (neither parked on its goal yet);
  EDGE:   a moves x->y arriving at t while b moves y->x;
  TARGET: a is parked on its goal x (arrived at or before t) when b is at x at step t.
"""

from __future__ import annotations

from typing import Optional

from .cbs_low_level import Constraints
from .cbs_node import CBSNode

VERTEX, EDGE, TARGET = 0, 1, 2  # the conflict kinds, above


class ConflictReasoning:
    """Conflict detection and splitting of ``CBS``, a mixin: it uses the solver's options, its low level
    (``_mdd``) and, for rectangle splits, its ``_replan``."""

    # -- conflicts --------------------------------------------------------------------------------------
    @staticmethod
    def _pair_conflicts(i: int, j: int, pi: list[int], pj: list[int]) -> list[tuple]:
        li, lj = len(pi) - 1, len(pj) - 1
        out = []
        horizon = max(li, lj)
        prev_i, prev_j = pi[0], pj[0]
        for t in range(horizon + 1):
            vi = pi[t] if t <= li else pi[li]
            vj = pj[t] if t <= lj else pj[lj]
            if vi == vj:
                if t >= li:
                    out.append((TARGET, i, j, t, vi, -1))
                elif t >= lj:
                    out.append((TARGET, j, i, t, vi, -1))
                else:
                    out.append((VERTEX, i, j, t, vi, -1))
            elif t and vi == prev_j and vj == prev_i:
                out.append((EDGE, i, j, t, prev_i, vi))
            prev_i, prev_j = vi, vj
        return out

    def _conflicts_of(self, agent: int, paths: list[list[int]]) -> list[tuple]:
        out = []
        for j in range(len(paths)):
            if j != agent:
                a, b = (agent, j) if agent < j else (j, agent)
                out.extend(self._pair_conflicts(a, b, paths[a], paths[b]))
        return out

    def _all_conflicts(self, paths: list[list[int]]) -> list[tuple]:
        out = []
        for i in range(len(paths)):
            for j in range(i + 1, len(paths)):
                out.extend(self._pair_conflicts(i, j, paths[i], paths[j]))
        return out

    # -- constraint bookkeeping ---------------------------------------------------------------------------
    def _items_for(self, node: CBSNode, agent: int) -> list[tuple]:
        """Constraint items of one agent on the path from the root to ``node``."""
        items = list(self.root_items[agent])
        n = node
        while n is not None:
            for a, c in n.constraints:
                if a == agent:
                    items.append(c)
            n = n.parent
        return items

    def _constraints_for(self, node: CBSNode, agent: int) -> Constraints:
        """The agent's reservation table at ``node``: its root constraints and every ancestor's."""
        return Constraints(self.N, self.goals[agent], self._items_for(node, agent))

    def _node_mdd(self, node: CBSNode, agent: int) -> list[frozenset]:
        m = node.mdds.get(agent)
        if m is None:
            m = self._mdd(agent, len(node.paths[agent]) - 1, self._constraints_for(node, agent))
            node.mdds[agent] = m
        return m

    def _cardinality(self, node: CBSNode, conflict: tuple) -> int:
        """2 cardinal, 1 semi-cardinal, 0 non-cardinal."""
        kind, a, b, t, x, y = conflict
        score = 0
        for agent in (a, b):
            if kind == TARGET and agent == a:
                score += 1  # the parked agent must arrive later: its cost always grows
                continue
            mdd = self._node_mdd(node, agent)
            if kind == EDGE:
                u, v = (x, y) if agent == a else (y, x)
                single = t < len(mdd) and len(mdd[t - 1]) == 1 and len(mdd[t]) == 1 and u in mdd[t - 1]
            else:
                single = t < len(mdd) and len(mdd[t]) == 1
            score += single
        return score

    def _branches(self, conflict: tuple) -> list[tuple[tuple, ...]]:
        """Constraints of each child: a tuple of (agent, constraint) per child."""
        kind, a, b, t, x, y = conflict
        n = len(self.starts)
        if kind == VERTEX:
            if self.options.disjoint_splitting:
                # a is at x at t, or it is not: the positive child keeps every other agent off (x, t).
                others = tuple((q, ("v", x, t)) for q in range(n) if q != a)
                return [((a, ("v", x, t)),), ((a, ("pos", x, t)),) + others]
            return [((a, ("v", x, t)),), ((b, ("v", x, t)),)]
        if kind == EDGE:
            if self.options.disjoint_splitting:
                others = tuple(item for q in range(n) if q != a
                               for item in ((q, ("v", x, t - 1)), (q, ("v", y, t)), (q, ("e", y, x, t))))
                return [((a, ("e", x, y, t)),), ((a, ("pos", x, t - 1)), (a, ("pos", y, t))) + others]
            return [((a, ("e", x, y, t)),), ((b, ("e", y, x, t)),)]
        # TARGET: a is parked on its goal x, b enters x at t.
        if self.options.target_reasoning:
            # Either a finishes after t (it may still pass x at t), or it finishes by t and then nobody
            # else may enter x from t on: a complete split on a's arrival step.
            return [((a, ("finish_after", t)),), ((a, ("arrive_by", t)), (b, ("range", x, t)))]
        return [((a, ("v", x, t)),), ((b, ("v", x, t)),)]

    # -- rectangle reasoning ----------------------------------------------------------------------------
    def _rectangle_branches(self, node: CBSNode, conflict: tuple) -> Optional[list[tuple[tuple, ...]]]:
        """Barrier-constraint branches for a vertex conflict that is a rectangle conflict, else None.

        Both agents must be at the conflict cell v at t = |v - start|_1 on Manhattan-optimal paths, head
        into the same quadrant, enter the rectangle [R_s, R_g] from adjacent sides and have their goals
        on the far sides (so that each barrier raises that agent's cost: a cardinal rectangle).
        Then any pair of paths in which the vertical crosser is on its top barrier on time and the
        horizontal crosser on its right barrier on time collides, so one of the two barriers holds in
        every solution: the split is complete.
        """
        kind, a, b, t, v, _ = conflict
        if kind != VERTEX:
            return None
        W = self.grid.width
        vx, vy = v % W, v // W
        sa, sb = self.starts[a], self.starts[b]
        ga, gb = self.goals[a], self.goals[b]
        pts = [(p % W, p // W) for p in (sa, sb, ga, gb)]
        (sax, say), (sbx, sby), (gax, gay), (gbx, gby) = pts
        if abs(vx - sax) + abs(vy - say) != t or abs(vx - sbx) + abs(vy - sby) != t:
            return None
        if (len(node.paths[a]) - 1 != abs(gax - sax) + abs(gay - say)
                or len(node.paths[b]) - 1 != abs(gbx - sbx) + abs(gby - sby)):
            return None  # only agents on Manhattan-optimal paths form (cardinal) rectangles
        signs = []
        for da, db in ((gax - sax, gbx - sbx), (gay - say, gby - sby)):
            sa_, sb_ = (da > 0) - (da < 0), (db > 0) - (db < 0)
            if sa_ and sb_ and sa_ != sb_:
                return None
            sign = sa_ or sb_
            if not sign:
                return None
            signs.append(sign)
        fx, fy = signs
        # Flipped coordinates: both agents move towards +x and +y.
        Sa, Sb = (fx * sax, fy * say), (fx * sbx, fy * sby)
        Ga, Gb = (fx * gax, fy * gay), (fx * gbx, fy * gby)
        if Ga[0] < Sa[0] or Ga[1] < Sa[1] or Gb[0] < Sb[0] or Gb[1] < Sb[1]:
            return None
        Rs = (max(Sa[0], Sb[0]), max(Sa[1], Sb[1]))
        Rg = (min(Ga[0], Gb[0]), min(Ga[1], Gb[1]))
        V = (fx * vx, fy * vy)
        if not (Rs[0] < Rg[0] and Rs[1] < Rg[1] and Rs[0] <= V[0] <= Rg[0] and Rs[1] <= V[1] <= Rg[1]):
            return None
        if Sa[0] == Rs[0] and Sb[1] == Rs[1]:
            vert, horiz, Sv, Sh = a, b, Sa, Sb
        elif Sb[0] == Rs[0] and Sa[1] == Rs[1]:
            vert, horiz, Sv, Sh = b, a, Sb, Sa
        else:
            return None
        Gv, Gh = (Ga, Gb) if vert == a else (Gb, Ga)
        if Gv[0] != Rg[0] or Gh[1] != Rg[1]:
            return None  # a barrier could be bypassed outside the rectangle: not worth a split
        grid = self.grid

        def barrier(cells, S):
            out = []
            for X, Y in cells:
                x, y = fx * X, fy * Y
                if grid.is_free((x, y)):
                    out.append(("v", y * W + x, abs(X - S[0]) + abs(Y - S[1])))
            return out

        top = barrier([(X, Rg[1]) for X in range(Rs[0], Rg[0] + 1)], Sv)
        right = barrier([(Rg[0], Y) for Y in range(Rs[1], Rg[1] + 1)], Sh)
        return [tuple((vert, c) for c in top), tuple((horiz, c) for c in right)]

    def _try_rectangles(self, node: CBSNode) -> Optional[tuple[list[CBSNode], int]]:
        """Children of the best rectangle split among the first candidates: both costs up, else one."""
        tried = 0
        semi = None
        for c in sorted((c for c in node.conflicts if c[0] == VERTEX), key=lambda c: (c[3], c[1], c[2])):
            branches = self._rectangle_branches(node, c)
            if branches is None:
                continue
            tried += 1
            children = [self._replan(node, extra) for extra in branches]
            alive = [ch for ch in children if ch is not None]
            raised = sum(ch is None or ch.soc > node.soc for ch in children)
            if raised == 2:
                return alive, len(children)
            if raised == 1 and semi is None:
                semi = (alive, len(children))
            if tried >= self.options.rectangle_candidates:
                break
        return semi
