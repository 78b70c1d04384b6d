"""The work done at one node: relax, bound, check the leaf, polish, choose the branching group.

`Tree` holds the state of one `bnb.solve` call (incumbent, counters, the ProxQP model);
`search.solve` owns the node queue. A node is a pair of int arrays of indices into the kept group
rows (`red.group_rows`): `fixed`, one row per fixed group that must hold, and `excluded`, rows of
fixed groups that must *not* hold. Branching on a group with rows ordered r1, r2, … gives the
children "r1 holds", "r2 holds and r1 does not", …: a partition of the group's feasible set, so no
point is explored twice, and each later child is tighter. "r does not hold" is the closed reverse
inequality (A_r x ≤ l_r for a row with only a lower bound, A_r x ≥ u_r for one with only an upper
bound), again just a change of bounds; two-sided rows are never excluded.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .bounds import ChildBounds, dual_bound, proves_infeasible
from .dive import LinkedDive
from .polish import polish
from .presolve import Reduced
from .problem import DisjunctiveQP, row_ranges
from .relaxation import QPResult, QPStatus, Relaxation, lp_feasible, lp_unbounded
from .solution import Solution, Stats, Status

_EMPTY = np.zeros(0, np.int64)


def argmin_per_group(values: np.ndarray, ptr: np.ndarray) -> np.ndarray:
    """Index (into values) of the smallest entry of each CSR segment; first on ties."""
    gid = np.repeat(np.arange(ptr.size - 1), np.diff(ptr))
    order = np.lexsort((np.arange(values.size), values, gid))
    return order[ptr[:-1]]


@dataclass
class Outcome:
    """What processing a node produced (children are (fixed, excluded) pairs, best first)."""

    bound: float
    children: list
    warm: tuple | None = None
    unbounded: bool = False
    unresolved: bool = False


_NODE_GAP = 1e-3
"""Largest relative gap between a relaxed point's objective and its node's dual bound for which
the point is taken as the node's optimum (its leaf test and branching use it)."""


class Tree(LinkedDive):
    """State of one search; see module docstring."""

    def __init__(
        self,
        prob: DisjunctiveQP,
        red: Reduced,
        *,
        gap_tol,
        feas_tol,
        eps_abs,
        max_iter,
        branching="most_violated",
        priorities=None,
    ):
        self.prob, self.red, self.feas_tol, self.gap_tol = prob, red, feas_tol, gap_tol
        self.branching = branching
        self.priorities = priorities  # (n_kept_groups,) int or None; used until an incumbent
        amin, amax = row_ranges(prob.A, prob.lb, prob.ub)
        width = np.where(np.isfinite(amax - amin), amax - amin, 0.0)
        pad = 1.0 + 0.1 * width
        rl, ru = amin - pad, amax + pad  # loose, implied by the box; ±inf only if the box is open
        # "no bound" is l = -inf or u = +inf; l = +inf or u = -inf is a row that holds nowhere:
        # it keeps its bound (so its violation is inf) and is never fixed (`_order`).
        self.L = np.where(prob.l == -np.inf, rl, prob.l)
        self.U = np.where(prob.u == np.inf, ru, prob.u)
        self.base_l, self.base_u = rl.copy(), ru.copy()
        ar = red.always_rows
        self.base_l[ar], self.base_u[ar] = self.L[ar], self.U[ar]
        P = prob.P
        lam_max = float(np.abs(P).sum(1).max())
        self.lam = max(0.0, prob.lambda_min - 1e-10 * lam_max)
        self.gr, self.gp = red.group_rows, red.group_ptr
        self.row_group = np.repeat(np.arange(self.gp.size - 1), np.diff(self.gp))
        self.Ag = np.ascontiguousarray(prob.A[self.gr])
        self.Lg, self.Ug = self.L[self.gr], self.U[self.gr]
        self.can_hold = (self.Lg < np.inf) & (self.Ug > -np.inf)
        lo_only = np.isfinite(prob.l[self.gr]) & ~np.isfinite(prob.u[self.gr])
        up_only = ~np.isfinite(prob.l[self.gr]) & np.isfinite(prob.u[self.gr])
        self.excludable = lo_only | up_only
        # bounds of an excluded row (the closed complement of the row's one-sided constraint)
        self.ex_l = np.where(lo_only, rl[self.gr], self.Ug)
        self.ex_u = np.where(lo_only, self.Lg, ru[self.gr])
        self.G = np.vstack([prob.A, np.eye(prob.n)])
        self.all_rows = np.arange(self.gr.size)
        self.est = ChildBounds(P, prob.A, self.lam, self.gr)
        self.relax = Relaxation(
            P, prob.q, prob.A, prob.lb, prob.ub, self.base_l, self.base_u, eps_abs=eps_abs, max_iter=max_iter
        )
        self.first_stage = min(max_iter, 15)
        self.second_stage = min(max_iter, 50)
        self.max_iter = max_iter
        self.deadline = math.inf  # `bnb.solve` sets it from its time limit, on `clock`
        self.clock = time.perf_counter
        self.timed_out = False
        finite = np.isfinite(prob.lb) & np.isfinite(prob.ub)
        self.box_centre = 0.5 * (prob.lb + prob.ub) if finite.all() else None
        self.incumbent, self.x, self.inc_fixed = math.inf, None, None
        self.warm_value, self.warm_row = None, None
        self.nodes = self.qp_solves = self.qp_iterations = 0
        self.qp_time = 0.0
        self.root_bound = -math.inf
        self.first_time = self.first_nodes = None
        self.pruned_min = math.inf
        self.max_depth = self.pruned_bound = self.pruned_infeasible = self.leaves = 0
        self.unresolved = self.lp_checks = self.polish_failures = 0
        self.polish_time = 0.0
        self.node_polishes = 0

    # -- bookkeeping -------------------------------------------------------------------------------
    @property
    def has_incumbent(self) -> bool:
        return self.x is not None

    def threshold(self) -> float:
        """Nodes with a bound at or above this cannot improve the incumbent enough to matter."""
        return self.incumbent - self.gap_tol * max(1.0, abs(self.incumbent))

    def note_pruned(self, bound: float) -> None:
        self.pruned_bound += 1
        self.pruned_min = min(self.pruned_min, bound)

    def _bounds(self, fixed: np.ndarray, excluded: np.ndarray | None = None):
        rows = self.gr[fixed]
        l, u = self.base_l.copy(), self.base_u.copy()
        l[rows], u[rows] = self.L[rows], self.U[rows]
        if excluded is not None and excluded.size:
            rows = self.gr[excluded]
            l[rows], u[rows] = self.ex_l[excluded], self.ex_u[excluded]
        return l, u

    def _children(self, fixed, excluded, order) -> list:
        out = []
        for i, j in enumerate(order):
            ex = order[:i][self.excludable[order[:i]]]
            ex = np.concatenate([excluded, ex]) if ex.size else excluded
            out.append((np.append(fixed, j), ex))
        return out

    def _active(self, fixed, excluded=None) -> np.ndarray:
        """(k,) sorted rows of A whose node bounds are not implied by the box: the always-on
        rows and the rows of fixed and excluded group sides (the relaxation drops the others)."""
        parts = [self.red.always_rows, self.gr[fixed]]
        if excluded is not None and excluded.size:
            parts.append(self.gr[excluded])
        return np.unique(np.concatenate(parts))

    def _qp(self, l, u, warm, eps_abs=None, max_iter=None, rows=None, robust=False):
        res = self.relax.solve(l, u, warm, eps_abs, max_iter, rows, robust)
        self.qp_solves += 1
        self.qp_iterations += res.iterations
        self.qp_time += res.seconds
        return res

    def map_warm(self, warm: np.ndarray | None):
        """(n_kept_groups,) index into group_rows of each kept group's warm row, -1 for none."""
        if warm is None:
            return None
        red = self.red
        want = warm[red.group_ids][self.row_group]
        match = red.group_pos == want
        out = np.full(self.gp.size - 1, -1)
        out[self.row_group[match]] = np.flatnonzero(match)
        self.warm_row = out
        return out

    # -- nodes -------------------------------------------------------------------------------------
    def try_warm(self, warm_row: np.ndarray, t0: float):
        """Solve the QP with every preferred side fixed; a feasible result seeds the incumbent."""
        fixed = warm_row[warm_row >= 0]
        l, u = self._bounds(fixed)
        # a heuristic: a medium run only
        res = self._qp(l, u, None, max_iter=self.second_stage, rows=self._active(fixed))
        if res.status is not QPStatus.SOLVED:
            return None
        self._leaf_or_branch(fixed, _EMPTY, res, t0, branch=False)
        self.warm_value = self.incumbent if self.has_incumbent else None
        return res.x, res.z

    def try_points(self, points: list, warm, t0: float) -> None:
        """Primal heuristic: for each point (n,), fix every group at its least violated row there
        and solve that one QP; a feasible result becomes an incumbent if it is the best so far.

        `search.solve` calls it once after the root with the box centre and the midpoint between
        it and the root relaxation's point: cheap, and it finds a plan when some "stay in the
        middle" point (e.g. keeping the current velocity) already avoids everything, where a
        depth-first dive guided by the relaxation can thrash for a long time.
        """
        for x in points:
            if self.gr.size == 0 or not np.isfinite(x).all():
                continue
            a = self.Ag @ x
            v = np.maximum(np.maximum(self.Lg - a, a - self.Ug), 0.0)
            fixed = argmin_per_group(v, self.gp)
            if not self.can_hold[fixed].all():
                continue
            l, u = self._bounds(fixed)
            res = self._qp(l, u, warm, max_iter=self.second_stage, rows=self._active(fixed))
            if res.status is QPStatus.SOLVED:
                self.leaves += 1
                self._accept(fixed, _EMPTY, res, t0)

    def process(self, node: tuple, warm, key: float, t0: float) -> Outcome:
        """Solve the node's relaxation; prune it, record a leaf, or return its children.

        The relaxation keeps only the rows the box does not imply (`_active`: always-on rows and
        the fixed and excluded sides; a free side's loose bounds hold on the whole box). First
        the active-set polish (`bnb.polish`) from the parent's point: a child differs from its
        parent by one row, and the polish settles most children exactly in a few small KKT
        solves. If it fails, ProxQP runs in stages: a short warm-started run, then a longer one
        continuing from where it stopped; if it is still unsolved, an LP feasibility check (HiGHS)
        prunes an infeasible relaxation; only then a cold run with ProxQP's robust settings
        (`Relaxation._configure`), the longest run and a cold one, each cut to what is left of the
        time limit. Between stages the current iterate is checked: its Lagrangian
        bound may already prune the node, its diverging multipliers may already prove it
        infeasible (ProxQP's own detection is slow on these problems), and the polish from it
        may already solve the node exactly.
        """
        fixed, excluded = node
        self.nodes += 1
        self.max_depth = max(self.max_depth, fixed.size)
        l, u = self._bounds(fixed, excluded)
        rows = self._active(fixed, excluded)
        prob = self.prob
        res = None
        stages = (
            (warm, self.first_stage),
            ("continue", self.second_stage),
            ("lp", None),
            ("robust", None),
            ("continue", None),
            (None, None),
        )
        if warm is not None:
            res = self._polish_node(l, u, rows, warm)
            if res is not None:
                stages = ()
        for start, budget in stages:
            if start == "lp":
                # ProxQP rarely certifies these relaxations infeasible: after a short and a medium
                # run, ask HiGHS before spending the long and the cold runs (almost every
                # relaxation still unsolved here is infeasible on the dense-scene problems).
                self.lp_checks += 1
                if lp_feasible(prob.A[rows], l[rows], u[rows], prob.lb, prob.ub) is False:
                    self.pruned_infeasible += 1
                    return Outcome(math.inf, [])
                continue
            if budget is None and math.isfinite(self.deadline):
                # The long runs fit in what is left of the time limit, or are not started.
                left = self.deadline - self.clock()
                per_iteration = res.seconds / max(self.second_stage, 1)
                budget = min(self.max_iter, int(left / per_iteration)) if per_iteration > 0 else None
                if budget is not None and budget < self.first_stage:
                    self.timed_out = True
                    self.unresolved += 1
                    return Outcome(key, [], unresolved=True)
            robust = start == "robust"
            if robust:
                start = None
            elif start == "continue":
                start = (res.x, res.z) if np.isfinite(res.z).all() else warm
            res = self._qp(l, u, start, max_iter=budget, rows=rows, robust=robust)
            if res.status is QPStatus.SOLVED:
                break
            if res.status is QPStatus.UNBOUNDED or not np.isfinite(res.z).all():
                continue
            pol = self._polish_node(l, u, rows, (res.x, res.z))
            if pol is not None:
                res = pol
                break
            z = res.z[: prob.m]
            if proves_infeasible(prob.A, l, u, prob.lb, prob.ub, z):
                self.pruned_infeasible += 1
                return Outcome(math.inf, [])
            bound = self._bound(l, u, res.x, z)
            if bound >= self.threshold():
                self.note_pruned(bound)
                return Outcome(bound, [])
        if res.status is not QPStatus.SOLVED:
            return self._troubled(fixed, excluded, res, l, u, key, rows)
        bound = max(self._bound(l, u, res.x, res.z[: prob.m]), key)
        if not self._gap_closed(res.x, bound):
            # "Solved" with a primal objective far above its own dual bound: the point is not the
            # node's optimum (ProxQP on the reduced rows of an LP-like node can stop at one), and
            # a leaf there would close the node above its bound. The model over every row, cold,
            # settles these; else the node is handled as unsolved (branched, never closed).
            full = self._qp(l, u, None, rows=None)
            if full.status is not QPStatus.SOLVED:
                return self._troubled(fixed, excluded, res, l, u, key, rows)
            full_bound = max(self._bound(l, u, full.x, full.z[: prob.m]), key)
            if not self._gap_closed(full.x, full_bound):
                return self._troubled(fixed, excluded, full, l, u, key, rows)
            res, bound = full, full_bound
        if fixed.size == 0:
            self.root_bound = bound
        if bound >= self.threshold():
            self.note_pruned(bound)
            return Outcome(bound, [])
        children = self._leaf_or_branch(fixed, excluded, res, t0, key=bound, l=l, u=u)
        return Outcome(bound, children, (res.x, res.z))

    def _polish_node(self, l, u, rows, warm) -> QPResult | None:
        """The node QP over `rows` solved exactly by the active-set polish from warm (x, z), or
        None when the polish does not converge (see `bnb.polish`; singular systems give up)."""
        prob, n, m = self.prob, self.prob.n, self.prob.m
        t = time.perf_counter()
        G = np.vstack([prob.A[rows], np.eye(n)])
        GL, GU = np.concatenate([l[rows], prob.lb]), np.concatenate([u[rows], prob.ub])
        z0 = np.concatenate([warm[1][rows], warm[1][m:]])
        pol = polish(prob.P, prob.q, G, GL, GU, z0, warm[0], singular=False)
        self.polish_time += time.perf_counter() - t
        if pol is None:
            return None
        self.node_polishes += 1
        z = np.zeros(m + n)
        z[rows] = pol.z[: rows.size]
        z[m:] = pol.z[rows.size :]
        return QPResult(QPStatus.SOLVED, pol.x, z, 0, 0.0)

    def _gap_closed(self, x, bound: float) -> bool:
        """Whether a node's relaxed point x is near its optimum: its objective is within
        `_NODE_GAP` (relative) of the node's dual bound (weak duality: never below it). ProxQP's
        answers leave gaps up to about 1e-5 relative; a stalled one can leave 0.5."""
        return self.prob.objective(x) - bound <= max(self.gap_tol, _NODE_GAP) * max(1.0, abs(bound))

    def _bound(self, l, u, x, z) -> float:
        p = self.prob
        return dual_bound(p.P, p.q, p.A, l, u, p.lb, p.ub, self.lam, x, z) + p.const

    def _troubled(self, fixed, excluded, res, l, u, key, rows) -> Outcome:
        prob = self.prob
        if res.status is QPStatus.INFEASIBLE and proves_infeasible(
            prob.A, l, u, prob.lb, prob.ub, res.z[: prob.m]
        ):
            self.pruned_infeasible += 1
            return Outcome(math.inf, [])
        self.lp_checks += 1
        feasible = lp_feasible(prob.A[rows], l[rows], u[rows], prob.lb, prob.ub)
        if feasible is False:
            self.pruned_infeasible += 1
            return Outcome(math.inf, [])
        free = np.ones(self.gp.size - 1, bool)
        free[self.row_group[fixed]] = False
        if feasible and lp_unbounded(prob.P, prob.q, prob.A, l, u, prob.lb, prob.ub):
            if not free.any():
                return Outcome(-math.inf, [], unbounded=True)
            g = int(np.flatnonzero(free)[0])
            return Outcome(key, [(c, key) for c in self._children(fixed, excluded, self._order(g, None))])
        x = res.x if np.isfinite(res.x).all() else None
        if x is not None and free.any():
            gv = self._group_violation(x, fixed)
            if gv.max() > self.feas_tol:
                return Outcome(key, self._branch(fixed, excluded, x, gv, key))
        self.unresolved += 1
        return Outcome(key, [], unresolved=True)

    def _group_violation(self, x, fixed):
        a = self.Ag @ x
        v = np.maximum(np.maximum(self.Lg - a, a - self.Ug), 0.0)
        gv = np.minimum.reduceat(v, self.gp[:-1]) if v.size else np.zeros(0)
        gv[self.row_group[fixed]] = 0.0
        return gv

    def _candidates(self, gv):
        """Violated groups branching may pick: all, or (priorities, no incumbent yet) those of
        the lowest priority among them. Returns the violation with the others zeroed."""
        if self.priorities is None or self.has_incumbent:
            return gv
        violated = gv > self.feas_tol
        if not violated.any():
            return gv
        top = self.priorities[violated].min()
        return np.where(violated & (self.priorities == top), gv, 0.0)

    def _order(self, g: int, x) -> np.ndarray:
        """Rows (indices into group_rows) of kept group g, warm side first, then least violated."""
        idx = np.arange(self.gp[g], self.gp[g + 1])
        idx = idx[self.can_hold[idx]]
        if x is None:
            v = np.zeros(idx.size)
        else:
            a = self.Ag[idx] @ x
            v = np.maximum(np.maximum(self.Lg[idx] - a, a - self.Ug[idx]), 0.0)
        not_warm = np.ones(idx.size)
        if self.warm_row is not None and self.warm_row[g] >= 0:
            not_warm[idx == self.warm_row[g]] = 0.0
        return idx[np.lexsort((v, not_warm))]

    def _branch(self, fixed, excluded, x, gv, key, l=None, u=None, z=None) -> list:
        """Children ((fixed, excluded), key) of the node, preferred first (see module docstring).

        With P ≻ 0 and multipliers z, each child's key is raised to the closed-form bound of
        `bnb.bounds.ChildBounds`, and `branching="bound_gain"` picks the group whose worst child
        gains most (ties and the P ⪰ 0 case: most violated).
        """
        est = self.est
        d = x0 = None
        if est.ok and z is not None:
            d, x0 = est.parent(self.prob.q, l, u, self.prob.lb, self.prob.ub, z)
            d += self.prob.const
        gv = self._candidates(gv)
        g = int(np.argmax(gv))
        if x0 is not None and self.branching == "bound_gain":
            gain = est.gain(x0, self.all_rows, self.Lg, self.Ug)
            score = np.minimum.reduceat(gain, self.gp[:-1])
            score[gv <= self.feas_tol] = -1.0
            if score.max() > 0.0:
                g = int(np.argmax(score))
        order = self._order(g, x)
        children = self._children(fixed, excluded, order)
        if x0 is None:
            return [(c, key) for c in children]
        fix_gain = est.gain(x0, order, self.Lg[order], self.Ug[order])
        ex_gain = est.gain(x0, order, self.ex_l[order], self.ex_u[order])
        ex_gain[~self.excludable[order]] = 0.0
        best_ex = np.concatenate([[0.0], np.maximum.accumulate(ex_gain)[:-1]])
        keys = np.maximum(key, d + np.maximum(fix_gain, best_ex))
        return [(c, float(k)) for c, k in zip(children, keys, strict=True)]

    def _leaf_or_branch(self, fixed, excluded, res, t0, branch=True, key=-math.inf, l=None, u=None):
        gv = self._group_violation(res.x, fixed)
        if gv.size and gv.max() > self.feas_tol:
            if not branch:
                return []
            return self._branch(fixed, excluded, res.x, gv, key, l, u, res.z)
        self.leaves += 1
        a = self.Ag @ res.x
        v = np.maximum(np.maximum(self.Lg - a, a - self.Ug), 0.0)
        free = np.ones(self.gp.size - 1, bool)
        free[self.row_group[fixed]] = False
        pick = argmin_per_group(v, self.gp)[free] if v.size else np.zeros(0, np.int64)
        leaf = np.concatenate([fixed, pick]).astype(np.int64)
        self._accept(leaf, excluded, res, t0)
        return []

    def _accept(self, leaf, excluded, res, t0) -> None:
        """Polish the all-sides-fixed QP of a feasible leaf and keep it if it is the best so far."""
        prob = self.prob
        l, u = self._bounds(leaf, excluded)
        GL, GU = np.concatenate([l, prob.lb]), np.concatenate([u, prob.ub])
        pol = polish(prob.P, prob.q, self.G, GL, GU, res.z, res.x)
        x = pol.x if pol is not None else None
        if x is None:
            self.polish_failures += 1
            again = self._qp(l, u, (res.x, res.z), eps_abs=1e-10, rows=self._active(leaf, excluded))
            x = again.x if again.status is QPStatus.SOLVED else res.x
        if prob.violation(x) > self.feas_tol:
            x = res.x
            if prob.violation(x) > self.feas_tol:
                return
        value = prob.objective(x)
        if value < self.incumbent:
            self.incumbent, self.x, self.inc_fixed = value, x, leaf
            if self.first_time is None:
                self.first_time = time.perf_counter() - t0
                self.first_nodes = self.nodes

    # -- result ------------------------------------------------------------------------------------
    def solution(self, status: Status, t0: float, bound: float, warm) -> Solution:
        elapsed = time.perf_counter() - t0
        sides = None
        if self.x is not None:
            prob, red = self.prob, self.red
            sides = np.zeros(prob.n_groups, np.int64)
            if prob.n_groups:
                v = prob.row_violation(self.x)[prob.group_rows]
                sides = argmin_per_group(v, prob.group_ptr) - prob.group_ptr[:-1]
            promoted = red.fixed_pos >= 0
            sides[promoted] = red.fixed_pos[promoted]
            chosen = self.inc_fixed
            sides[red.group_ids[self.row_group[chosen]]] = red.group_pos[chosen]
        obj = self.incumbent if self.x is not None else math.inf
        if status is Status.OPTIMAL:
            bound = min(bound, obj)
        gap = max(0.0, (obj - bound) / max(1.0, abs(obj))) if self.x is not None else math.inf
        wv = self.warm_value
        stats = Stats(
            qp_iterations=self.qp_iterations,
            qp_time=self.qp_time,
            python_time=elapsed - self.qp_time,
            root_bound=self.root_bound,
            time_to_first_incumbent=self.first_time,
            nodes_to_first_incumbent=self.first_nodes,
            warm_sides_given=warm is not None,
            warm_sides_feasible=None if warm is None else wv is not None,
            warm_sides_optimal=None
            if warm is None
            else (wv is not None and wv <= obj + self.gap_tol * max(1.0, abs(obj))),
            presolve=self.red.report,
            max_depth=self.max_depth,
            pruned_by_bound=self.pruned_bound,
            pruned_infeasible=self.pruned_infeasible,
            feasible_leaves=self.leaves,
            unresolved_nodes=self.unresolved,
            lp_checks=self.lp_checks,
            polish_failures=self.polish_failures,
            dive_qps=self.dive_qps,
            dive_found=self.dive_found,
        )
        return Solution(
            x=self.x,
            objective=obj,
            status=status,
            sides=sides,
            nodes=self.nodes,
            qp_solves=self.qp_solves,
            gap=gap,
            bound=bound,
            time=elapsed,
            stats=stats,
        )
