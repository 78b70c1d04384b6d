"""How one node's relaxation gets solved: the dual active set, the polish, ProxQP in stages.

`NodeStages` is the part of `bnb.tree.Tree` that solves a node's relaxation and proves what it
can from the answer (infeasibility from a verified Farkas ray, a bound from a verified
Lagrangian bound); `Tree.process` calls it and does the bookkeeping, the leaf test and the
branching. It reads the tree's problem (`prob`), models (`relax`, `das`, `est`), stage budgets,
deadline and clock, and adds to its counters.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .bounds import dual_bound, proves_infeasible
from .dual_active_set import ActiveSetStatus, Basis
from .polish import polish
from .relaxation import QPResult, QPStatus, lp_feasible


class Warm(NamedTuple):
    """A node's solution as its children's start: x (n,), z (m + n,) (what ProxQP warm-starts
    from) and, when the dual active-set method solved it, its `Basis`."""

    x: np.ndarray
    z: np.ndarray
    basis: Basis | None = None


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


class NodeStages:
    """Mixin of `bnb.tree.Tree`: the relaxation of one node (module docstring)."""

    def _qp(self, l, u, warm, eps_abs=None, max_iter=None, rows=None, robust=False):
        res = self.relax.solve(l, u, warm, eps_abs, max_iter, rows, robust)
        self.qp_solves += 1
        self.qp_iterations += res.iterations
        self.qp_time += res.seconds
        return res

    def _proxqp_stages(self, l, u, rows, warm, key):
        """The node's relaxation by ProxQP: a short warm-started run, then a longer one continuing
        from where it stopped; if it is still unsolved, an LP feasibility check (HiGHS) prunes an
        infeasible relaxation; only then a cold run with ProxQP's robust settings
        (`Relaxation._configure`), the longest run and a cold one, each cut to what is left of the
        time limit. Between stages the current iterate is checked: its Lagrangian bound may
        already prune the node, its diverging multipliers may already prove it infeasible
        (ProxQP's own detection is slow on these problems), and the polish from it may already
        solve the node exactly. Returns the last `QPResult`, or the `Outcome` of a pruned node."""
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
                self.node_polishes += 1
                return pol
            z = res.z[: prob.m]
            if proves_infeasible(prob.A, l, u, prob.lb, prob.ub, z):
                self.pruned_infeasible += 1
                return Outcome(math.inf, [])
            bound = self._bound(l, u, res.x, z)
            if bound >= self.threshold():
                self.note_pruned(bound)
                return Outcome(bound, [])
        return res

    def _dual_active_set(self, l, u, rows, warm) -> Warm | Outcome | None:
        """The node QP over `rows` by the dual active-set method from warm's basis, else from
        the active set of its multipliers (cold without warm): its solution, the `Outcome` of a
        node pruned on a verified certificate or bound, or None (no verified answer: ProxQP
        takes over)."""
        prob = self.prob
        t = time.perf_counter()
        threshold = self.threshold()
        cutoff = threshold - prob.const if self.has_incumbent else math.inf
        z0 = None if warm is None else warm[1]
        basis = warm.basis if isinstance(warm, Warm) else None
        out = self.das.solve(l, u, prob.lb, prob.ub, rows, z0, basis, cutoff)
        if out.status is ActiveSetStatus.CUTOFF:
            bound = self._verified_bound(l, u, out.x, out.z)
            if bound >= threshold:
                self.polish_time += time.perf_counter() - t
                self.node_polishes += 1
                self.note_pruned(bound)
                return Outcome(bound, [])
            out = self.das.solve(l, u, prob.lb, prob.ub, rows, z0, basis)
        self.polish_time += time.perf_counter() - t
        if out.status is ActiveSetStatus.SOLVED:
            self.node_polishes += 1
            return Warm(out.x, out.z, out.basis)
        if out.status is ActiveSetStatus.INFEASIBLE and (
            out.ray_checked or proves_infeasible(prob.A, l, u, prob.lb, prob.ub, out.z[: prob.m])
        ):
            self.node_polishes += 1
            self.pruned_infeasible += 1
            return Outcome(math.inf, [])
        return None

    def _verified_bound(self, l, u, x, z) -> float:
        """The better of two Lagrangian lower bounds on the node from any multipliers z (m + n,):
        `dual_bound` (row multipliers, the box kept) and `ChildBounds.parent` (every multiplier,
        the box's included, minimised over all of Rⁿ; needs P ≻ 0)."""
        prob = self.prob
        bound = self._bound(l, u, x, z[: prob.m])
        if self.est.ok:
            d, _ = self.est.parent(prob.q, l, u, prob.lb, prob.ub, z)
            bound = max(bound, d + prob.const)
        return bound

    def _polish_node(self, l, u, rows, warm) -> QPResult | None:
        """The node QP over `rows` solved exactly from warm (x, z) (or cold, warm None): by the
        dual active-set method when P ≻ 0, else, or when that gives no solution, by the polish
        (`bnb.polish`; singular systems give up); None when neither solves it. Proves nothing:
        the nodes of the search go through `_dual_active_set`, which prunes."""
        prob, n, m = self.prob, self.prob.n, self.prob.m
        t = time.perf_counter()
        if self.das is not None:
            basis = warm.basis if isinstance(warm, Warm) else None
            z0 = None if warm is None else warm[1]
            out = self.das.solve(l, u, prob.lb, prob.ub, rows, z0, basis, certify=False)
            if out.status is ActiveSetStatus.SOLVED or warm is None:
                self.polish_time += time.perf_counter() - t
                ok = out.status is ActiveSetStatus.SOLVED
                return QPResult(QPStatus.SOLVED, out.x, out.z, 0, 0.0, exact=True) if ok else None
        if warm is None:
            return None
        G = np.vstack([prob.A[rows], np.eye(n)])
        GL, GU = np.concatenate([l[rows], prob.lb]), np.concatenate([u[rows], prob.ub])
        z0 = np.concatenate([warm[1][rows], warm[1][m:]])
        pol = polish(prob.P, prob.q, G, GL, GU, z0, warm[0], singular=False)
        self.polish_time += time.perf_counter() - t
        if pol is None:
            return None
        z = np.zeros(m + n)
        z[rows] = pol.z[: rows.size]
        z[m:] = pol.z[rows.size :]
        return QPResult(QPStatus.SOLVED, pol.x, z, 0, 0.0, exact=True)

    def _gap_closed(self, x, bound: float) -> bool:
        """Whether a node's relaxed point x is near its optimum: its objective is within
        `_NODE_GAP` (relative) of the node's dual bound (weak duality: never below it). ProxQP's
        answers leave gaps up to about 1e-5 relative; a stalled one can leave 0.5."""
        return self.prob.objective(x) - bound <= max(self.gap_tol, _NODE_GAP) * max(1.0, abs(bound))

    def _bound(self, l, u, x, z) -> float:
        p = self.prob
        return dual_bound(p.P, p.q, p.A, l, u, p.lb, p.ub, self.lam, x, z) + p.const
