"""The work done at one node: relax, bound, check the leaf, choose the branching group.

`Tree` holds the state of one `bnb.solve` call (incumbent, counters, the ProxQP model, the factor
of P for the dual active-set method); `search.solve` owns the node queue. Nodes, and how they
branch, are described in `bnb.branching`.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .bounds import ChildBounds, proves_infeasible
from .branching import Branching, argmin_per_group
from .dive import LinkedDive
from .dual_active_set import ENGINES, ActiveSetStatus, DualActiveSet
from .node_stages import NodeStages, Outcome, Warm
from .polish import polish
from .presolve import Reduced
from .problem import DisjunctiveQP
from .relaxation import QPResult, QPStatus, Relaxation, lp_feasible, lp_unbounded
from .solution import Solution, Stats, Status

_EMPTY = np.zeros(0, np.int64)


class Tree(LinkedDive, NodeStages):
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
        active_set=True,
    ):
        self.prob, self.red, self.feas_tol, self.gap_tol = prob, red, feas_tol, gap_tol
        amin, amax = prob.box_ranges
        width = np.where(np.isfinite(amax - amin), amax - amin, 0.0)
        pad = 1.0 + 0.1 * width
        rl, ru = amin - pad, amax + pad  # loose, implied by the box; ±inf only if the box is open
        # "no bound" is l = -inf or u = +inf; l = +inf or u = -inf is a row that holds nowhere:
        # it keeps its bound (so its violation is inf) and is never fixed (`Branching.order`).
        self.L = np.where(prob.l == -np.inf, rl, prob.l)
        self.U = np.where(prob.u == np.inf, ru, prob.u)
        self.base_l, self.base_u = rl.copy(), ru.copy()
        ar = red.always_rows
        self.base_l[ar], self.base_u[ar] = self.L[ar], self.U[ar]
        P = prob.P
        lam_max = float(np.abs(P).sum(1).max())
        self.lam = max(0.0, prob.lambda_min - 1e-10 * lam_max)
        self.est = ChildBounds(P, prob.A, self.lam, red.group_rows)
        self.br = Branching(prob, red, self.L, self.U, rl, ru, self.est, branching, priorities, feas_tol)
        self.gr, self.gp, self.row_group = self.br.gr, self.br.gp, self.br.row_group
        self.can_hold = self.br.can_hold
        self.is_always = np.zeros(prob.m, bool)
        self.is_always[ar] = True
        self.das = None  # the dual active-set method needs P ≻ 0; else the polish settles nodes
        if self.est.ok and active_set:
            try:
                self.das = DualActiveSet(P, prob.q, prob.A, ENGINES[0] if active_set is True else active_set)
            except np.linalg.LinAlgError:
                self.das = None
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
        self.warm_value = None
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
        """Whether a feasible point has been found."""
        return self.x is not None

    def threshold(self) -> float:
        """Nodes with a bound at or above this cannot improve the incumbent enough to matter."""
        return self.incumbent - self.gap_tol * max(1.0, abs(self.incumbent))

    def note_pruned(self, bound: float) -> None:
        """Count a node pruned by its lower ``bound`` (objective units), keeping the smallest."""
        self.pruned_bound += 1
        self.pruned_min = min(self.pruned_min, bound)

    def _bounds(self, fixed: np.ndarray, excluded: np.ndarray | None = None):
        rows = self.gr[fixed]
        l, u = self.base_l.copy(), self.base_u.copy()
        l[rows], u[rows] = self.L[rows], self.U[rows]
        if excluded is not None and excluded.size:
            rows = self.gr[excluded]
            l[rows], u[rows] = self.br.ex_l[excluded], self.br.ex_u[excluded]
        return l, u

    def _active(self, fixed, excluded=None) -> np.ndarray:
        """(k,) sorted rows of A whose node bounds are not implied by the box: the always-on
        rows and the rows of fixed and excluded group sides (the relaxation drops the others)."""
        mask = self.is_always.copy()
        mask[self.gr[fixed]] = True
        if excluded is not None and excluded.size:
            mask[self.gr[excluded]] = True
        return np.flatnonzero(mask)

    def map_warm(self, warm: np.ndarray | None):
        """(n_kept_groups,) index into group_rows of each kept group's warm row, -1 for none."""
        if warm is None:
            return None
        red = self.red
        want = warm[red.group_ids][self.row_group]
        match = red.group_pos == want
        out = np.full(self.gp.size - 1, -1)
        out[self.row_group[match]] = np.flatnonzero(match)
        self.br.warm_row = out
        return out

    # -- the branching rule, as the linked dive (`bnb.dive.LinkedDive`) asks for it ----------------
    def _group_violation(self, x, fixed) -> np.ndarray:
        return self.br.group_violation(x, fixed)

    def _candidates(self, gv) -> np.ndarray:
        return self.br.candidates(gv, self.has_incumbent)

    # -- nodes -------------------------------------------------------------------------------------
    def try_warm(self, warm_row: np.ndarray, t0: float):
        """Solve the QP with every preferred side fixed; a feasible result seeds the incumbent.

        Args:
            warm_row: (kept groups,) int, the preferred row of each kept group as an index into
                the reduced group rows (`map_warm`), −1 for none.
            t0: `time.perf_counter` at the start of the solve (for the first-incumbent time).

        Returns:
            the QP's `Warm` start for the root, or None when it was not solved.
        """
        fixed = warm_row[warm_row >= 0]
        l, u = self._bounds(fixed)
        res = self._heuristic_qp(l, u, self._active(fixed), None)
        if res.status is not QPStatus.SOLVED:
            return None
        self._leaf_or_branch(fixed, _EMPTY, res, t0, branch=False)
        self.warm_value = self.incumbent if self.has_incumbent else None
        return Warm(res.x, res.z)

    def try_points(self, points: list, warm, t0: float) -> None:
        """Primal heuristic: for each point (n,), fix every group at its least violated row there
        and solve that one QP; a feasible result becomes an incumbent if it is the best so far.

        `search.solve` calls it once after the root with the box centre and the midpoint between
        it and the root relaxation's point: cheap, and it finds a plan when some "stay in the
        middle" point (e.g. keeping the current velocity) already avoids everything, where a
        depth-first dive guided by the relaxation can thrash for a long time.

        Args:
            points: list of (n,) points.
            warm: the start of each QP (the root's `Warm`), or None.
            t0: `time.perf_counter` at the start of the solve.
        """
        for x in points:
            if self.gr.size == 0 or not np.isfinite(x).all():
                continue
            fixed = argmin_per_group(self.br.row_violation(x), self.gp)
            if not self.can_hold[fixed].all():
                continue
            l, u = self._bounds(fixed)
            res = self._heuristic_qp(l, u, self._active(fixed), warm)
            if res.status is QPStatus.SOLVED:
                self.leaves += 1
                self._accept(fixed, _EMPTY, res, t0)

    def _heuristic_qp(self, l, u, rows, warm) -> QPResult:
        """A heuristic's relaxation: the dual active-set method from warm (a ray ends it: the
        heuristic skips the point, it proves nothing), else the polish, else a medium ProxQP run."""
        if self.das is not None:
            prob = self.prob
            basis = warm.basis if isinstance(warm, Warm) else None
            z0 = None if warm is None else warm[1]
            out = self.das.solve(l, u, prob.lb, prob.ub, rows, z0, basis, certify=False)
            if out.status is ActiveSetStatus.SOLVED:
                return QPResult(QPStatus.SOLVED, out.x, out.z, 0, 0.0, exact=True)
            if out.status is ActiveSetStatus.INFEASIBLE:
                return QPResult(QPStatus.INFEASIBLE, out.x, out.z, 0, 0.0)
        res = self._polish_node(l, u, rows, warm) if warm is not None and self.das is None else None
        return res if res is not None else self._qp(l, u, warm, max_iter=self.second_stage, rows=rows)

    def process(self, node: tuple, warm, key: float, t0: float) -> Outcome:
        """Solve the node's relaxation; prune it, record a leaf, or return its children.

        The relaxation keeps only the rows the box does not imply (`_active`: always-on rows and
        the fixed and excluded sides; a free side's loose bounds hold on the whole box). First
        the dual active-set method (`bnb.dual_active_set`, P ≻ 0) from the parent's active set:
        a child differs from its parent by a row or two, and a few steps solve it exactly, prove
        it infeasible (a Farkas ray, checked by `bnb.bounds.proves_infeasible`) or raise its
        dual bound past the incumbent (checked by `_verified_bound`). With P only semidefinite,
        the polish (`bnb.polish`) from the parent's point instead. Only if that gives no verified
        answer, ProxQP in stages (`_proxqp_stages`).

        Args:
            node: (fixed, excluded), int arrays of reduced group rows fixed on and excluded.
            warm: the parent's `Warm` (its point, multipliers and basis), or None at the root.
            key: the parent's lower bound (objective units), a floor for this node's.
            t0: `time.perf_counter` at the start of the solve.
        """
        fixed, excluded = node
        self.nodes += 1
        self.max_depth = max(self.max_depth, fixed.size)
        l, u = self._bounds(fixed, excluded)
        rows = self._active(fixed, excluded)
        prob = self.prob
        res = basis = None
        if self.das is not None:
            got = self._dual_active_set(l, u, rows, warm)
            if isinstance(got, Outcome):
                return got
            if got is not None:
                res, basis = QPResult(QPStatus.SOLVED, got.x, got.z, 0, 0.0, exact=True), got.basis
        elif warm is not None:
            res = self._polish_node(l, u, rows, warm)
            self.node_polishes += res is not None
        if res is None:
            res = self._proxqp_stages(l, u, rows, warm, key)
            if isinstance(res, Outcome):
                return res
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
            res, bound, basis = full, full_bound, None
        if fixed.size == 0:
            self.root_bound = bound
        if bound >= self.threshold():
            self.note_pruned(bound)
            return Outcome(bound, [])
        children = self._leaf_or_branch(fixed, excluded, res, t0, key=bound, l=l, u=u)
        return Outcome(bound, children, Warm(res.x, res.z, basis))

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
            children = self.br.children(fixed, excluded, self.br.order(g, None))
            return Outcome(key, [(c, key) for c in children])
        x = res.x if np.isfinite(res.x).all() else None
        if x is not None and free.any():
            gv = self.br.group_violation(x, fixed)
            if gv.max() > self.feas_tol:
                return Outcome(
                    key, self.br.branch(self.prob, fixed, excluded, x, gv, key, self.has_incumbent)
                )
        self.unresolved += 1
        return Outcome(key, [], unresolved=True)

    def _leaf_or_branch(self, fixed, excluded, res, t0, branch=True, key=-math.inf, l=None, u=None):
        v = self.br.row_violation(res.x)
        gv = self.br.group_violation(res.x, fixed, v)
        if gv.size and gv.max() > self.feas_tol:
            if not branch:
                return []
            return self.br.branch(
                self.prob, fixed, excluded, res.x, gv, key, self.has_incumbent, l, u, res.z, v
            )
        self.leaves += 1
        free = np.ones(self.gp.size - 1, bool)
        free[self.row_group[fixed]] = False
        pick = argmin_per_group(v, self.gp)[free] if v.size else np.zeros(0, np.int64)
        leaf = np.concatenate([fixed, pick]).astype(np.int64)
        self._accept(leaf, excluded, res, t0)
        return []

    def _accept(self, leaf, excluded, res, t0) -> None:
        """Polish the all-sides-fixed QP of a feasible leaf and keep it if it is the best so far.

        An exact relaxation point (``res.exact``) is kept as it is: the leaf's rows hold there
        within ``feas_tol``, so it already solves the leaf's QP.
        """
        prob = self.prob
        l, u = self._bounds(leaf, excluded)
        if res.exact:
            x = res.x
        else:
            GL, GU = np.concatenate([l, prob.lb]), np.concatenate([u, prob.ub])
            pol = polish(prob.P, prob.q, np.vstack([prob.A, np.eye(prob.n)]), GL, GU, res.z, res.x)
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
        """The `Solution` of the search: the incumbent, its sides in the original groups, and
        the statistics. status: how it ended; t0: `time.perf_counter` at its start; bound: the
        proven lower bound (objective units); warm: the warm sides given (None: none)."""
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
