"""Branching: which free group a node splits on, and its children in the order to explore them.

A node is a pair of int arrays of indices into the kept group rows (`red.group_rows`): `fixed`,
one row per fixed group that must hold, and `excluded`, rows of fixed groups that must *not*
hold. Branching on a group with rows ordered r1, r2, … gives the children "r1 holds", "r2 holds
and r1 does not", …: a partition of the group's feasible set, so no point is explored twice, and
each later child is tighter. "r does not hold" is the closed reverse inequality (A_r x ≤ l_r for a
row with only a lower bound, A_r x ≥ u_r for one with only an upper bound), again just a change of
bounds; two-sided rows are never excluded.
"""

from __future__ import annotations

import numpy as np

from .bounds import ChildBounds
from .presolve import Reduced


def argmin_per_group(values: np.ndarray, ptr: np.ndarray) -> np.ndarray:
    """Index (into values) of the smallest entry of each CSR segment; first on ties.

    Args:
        values: (m,) float64 the entries.
        ptr: (n_segments + 1,) int64 CSR segment pointers into `values` (non-empty segments).

    Returns:
        (n_segments,) int64 indices into `values`.
    """
    gid = np.repeat(np.arange(ptr.size - 1), np.diff(ptr))
    order = np.lexsort((np.arange(values.size), values, gid))
    return order[ptr[:-1]]


class Branching:
    """The kept groups' rows of one search and the branching rule (module docstring).

    Units are those of the problem's rows.

    Args:
        prob: the `bnb.DisjunctiveQP` (its rows ``A`` (m, n) and bounds ``l``, ``u`` (m,)).
        red: the presolved groups (`bnb.presolve.Reduced`).
        L: (m,) float64 row lower bounds with "no bound" replaced by the box's loose range.
        U: (m,) float64 row upper bounds, likewise.
        rl: (m,) float64 a loose lower bound of each row over the box (its range, padded).
        ru: (m,) float64 a loose upper bound of each row over the box.
        est: the closed-form child bounds (`bnb.bounds.ChildBounds`).
        rule: ``"most_violated"`` or ``"bound_gain"``.
        priorities: (n_kept_groups,) int, lowest branched first until an incumbent; or None.
        feas_tol: row violation counted as satisfied.

    Attributes:
        warm_row: (n_kept_groups,) int64 the warm side of each group (index into group_rows, -1
            for none), set by `Tree.map_warm`; None until then.
    """

    def __init__(self, prob, red: Reduced, L, U, rl, ru, est: ChildBounds, rule: str, priorities, feas_tol):
        self.est, self.rule, self.priorities, self.feas_tol = est, rule, priorities, feas_tol
        self.warm_row = None
        self.gr, self.gp = red.group_rows, red.group_ptr
        self.row_group = np.repeat(np.arange(self.gp.size - 1), np.diff(self.gp))
        self.Ag = np.ascontiguousarray(prob.A[self.gr])
        self.Lg, self.Ug = L[self.gr], U[self.gr]
        self.can_hold = (self.Lg < np.inf) & (self.Ug > -np.inf)
        lo_only = np.isfinite(prob.l[self.gr]) & ~np.isfinite(prob.u[self.gr])
        up_only = ~np.isfinite(prob.l[self.gr]) & np.isfinite(prob.u[self.gr])
        self.excludable = lo_only | up_only
        # bounds of an excluded row (the closed complement of the row's one-sided constraint)
        self.ex_l = np.where(lo_only, rl[self.gr], self.Ug)
        self.ex_u = np.where(lo_only, self.Lg, ru[self.gr])

    def row_violation(self, x: np.ndarray) -> np.ndarray:
        """(n_group_rows,) float64 violation of each kept group row at x (n,), in the problem's units."""
        a = self.Ag @ x
        return np.maximum(np.maximum(self.Lg - a, a - self.Ug), 0.0)

    def group_violation(self, x: np.ndarray, fixed: np.ndarray, v: np.ndarray | None = None) -> np.ndarray:
        """(n_kept_groups,) float64 violation of each free group at x (min over its rows); 0 when fixed.

        Args:
            x: (n,) float64 the point.
            fixed: (n_fixed,) int64 the node's fixed rows (indices into group_rows).
            v: (n_group_rows,) float64 `row_violation` at x, when the caller has it.
        """
        if v is None:
            v = self.row_violation(x)
        gv = np.minimum.reduceat(v, self.gp[:-1]) if v.size else np.zeros(0)
        gv[self.row_group[fixed]] = 0.0
        return gv

    def children(self, fixed, excluded, order) -> list:
        """The (fixed, excluded) children of branching on the rows `order` of one group.

        Args:
            fixed: (n_fixed,) int64 the node's fixed rows (indices into group_rows).
            excluded: (n_excluded,) int64 the node's excluded rows.
            order: (k,) int64 the group's rows, in the order to explore them.

        Returns:
            k pairs ``(fixed, excluded)`` of int64 arrays, one per row of `order`: child i fixes
            order[i] and excludes the excludable rows among order[:i].
        """
        out = []
        ex = excluded
        nf = fixed.size
        for j, excludable in zip(order.tolist(), self.excludable[order].tolist(), strict=True):
            f = np.empty(nf + 1, np.int64)
            f[:nf] = fixed
            f[nf] = j
            out.append((f, ex))
            if excludable:
                e = np.empty(ex.size + 1, np.int64)
                e[: ex.size] = ex
                e[ex.size] = j
                ex = e
        return out

    def order(self, g: int, x, v: np.ndarray | None = None) -> np.ndarray:
        """(k,) int64 rows (indices into group_rows) of kept group g, warm side first, then least violated.

        Args:
            g: the kept group.
            x: (n,) float64 the node's point, or None (then the order is by index after the warm side).
            v: (n_group_rows,) float64 `row_violation` at x, when the caller has it.
        """
        lo, hi = int(self.gp[g]), int(self.gp[g + 1])
        idx = np.arange(lo, hi)
        hold = self.can_hold[lo:hi]
        if not hold.all():
            idx = idx[hold]
        if x is None:
            vi = np.zeros(idx.size)
        elif v is not None:
            vi = v[idx]
        else:
            a = self.Ag[idx] @ x
            vi = np.maximum(np.maximum(self.Lg[idx] - a, a - self.Ug[idx]), 0.0)
        if self.warm_row is None or self.warm_row[g] < 0:
            return idx[np.argsort(vi, kind="stable")]
        not_warm = np.ones(idx.size)
        not_warm[idx == self.warm_row[g]] = 0.0
        return idx[np.lexsort((vi, not_warm))]

    def candidates(self, gv, has_incumbent: bool):
        """Violated groups branching may pick: all, or (priorities, no incumbent yet) those of
        the lowest priority among them.

        Args:
            gv: (n_kept_groups,) float64 group violations (`group_violation`).
            has_incumbent: whether the search has a feasible point yet.

        Returns:
            (n_kept_groups,) float64 `gv` with the groups that may not be picked zeroed.
        """
        if self.priorities is None or has_incumbent:
            return gv
        violated = gv > self.feas_tol
        if not violated.any():
            return gv
        top = self.priorities[violated].min()
        return np.where(violated & (self.priorities == top), gv, 0.0)

    def branch(self, prob, fixed, excluded, x, gv, key, has_incumbent, l=None, u=None, z=None, v=None):
        """Children ((fixed, excluded), key) of the node, preferred first (see module docstring).

        With P ≻ 0 and multipliers z, each child's key is raised to the closed-form bound of
        `bnb.bounds.ChildBounds`, and `rule="bound_gain"` picks the group whose worst child
        gains most (ties and the P ⪰ 0 case: most violated).

        Args:
            prob: the `bnb.DisjunctiveQP`.
            fixed: (n_fixed,) int64 the node's fixed rows (indices into group_rows).
            excluded: (n_excluded,) int64 the node's excluded rows.
            x: (n,) float64 the node's relaxed point.
            gv: (n_kept_groups,) float64 its group violations (`group_violation`).
            key: the node's lower bound on the objective.
            has_incumbent: whether the search has a feasible point yet.
            l: (m,) float64 the node's row lower bounds, or None.
            u: (m,) float64 the node's row upper bounds, or None.
            z: (m + n,) float64 the node's multipliers (rows, then box), or None.
            v: (n_group_rows,) float64 `row_violation` at x, or None.

        Returns:
            ``((fixed, excluded), key)`` per child, preferred first.
        """
        est = self.est
        d = a0 = None
        if est.ok and z is not None:
            d, x0 = est.parent(prob.q, l, u, prob.lb, prob.ub, z)
            d += prob.const
            a0 = est.Ar @ x0  # every kept group row at the parent's unconstrained minimiser
        gv = self.candidates(gv, has_incumbent)
        g = int(gv.argmax())
        if a0 is not None and self.rule == "bound_gain":
            gain = est.gain(a0, self.Lg, self.Ug)
            score = np.minimum.reduceat(gain, self.gp[:-1])
            score[gv <= self.feas_tol] = -1.0
            if score.max() > 0.0:
                g = int(score.argmax())
        order = self.order(g, x, v)
        children = self.children(fixed, excluded, order)
        if a0 is None:
            return [(c, key) for c in children]
        a = a0[order]
        fix_gain = est.gain(a, self.Lg[order], self.Ug[order], order)
        ex_gain = est.gain(a, self.ex_l[order], self.ex_u[order], order)
        ex_gain[~self.excludable[order]] = 0.0
        best_ex = np.concatenate([[0.0], np.maximum.accumulate(ex_gain)[:-1]])
        keys = np.maximum(key, d + np.maximum(fix_gain, best_ex))
        return [(c, float(k)) for c, k in zip(children, keys.tolist(), strict=True)]
