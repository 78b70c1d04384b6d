"""The prefix search of the prioritised fallback (`jvo.fallback`): feasibility checks of
sub-problems of one agent problem, each a `bnb.DisjunctiveQP` that keeps the groups of some
prediction steps and relaxes some rows, and the longest feasible prefix of steps."""

from __future__ import annotations

import time

import numpy as np

import bnb

__all__ = ["CHECK_DIVE_QPS", "CHECK_RESERVE", "PrefixSearch", "level_one_lower", "row_info"]


def row_info(prob):
    """Per grouped row: owning group, prediction step and whether it is a polygon row."""
    sizes = np.diff(prob.group_ptr)
    owner = np.repeat(np.arange(sizes.size), sizes)
    return owner, prob.group_step[owner], prob.group_obstacle[owner] >= 0


def level_one_lower(prob) -> np.ndarray:
    """(R,) the geometry bounds of the grouped rows: tightened bounds less the back-off, except
    the first step's polygon rows, which keep their tightening (see `jvo.fallback`)."""
    _, step, poly = row_info(prob)
    tight = prob.qp.l[prob.n_always :]
    return np.where(poly & (step == 0), tight, tight - prob.backoff)


CHECK_DIVE_QPS = 5
"""Relaxations of the linked dive (`bnb.dive`) in each feasibility check: the bisection's checks
are often infeasible, where a dive only spends the budget, so it gets a short one."""


CHECK_RESERVE = 1.5e-3
"""[s] A check is not started with less than this left of the budget, nor with less than the
previous check took: about one relaxation of these problems (its warm-sides QP), which a check
runs before it looks at the clock again. Without it the fallback overran the budget by a median
of 1.9 ms (p90 4.4 ms) on recorded door problems."""


class PrefixSearch:
    """Feasibility checks of prefix problems of one agent problem (a sub-`DisjunctiveQP` each)."""

    def __init__(
        self,
        prob,
        warm: np.ndarray,
        node_limit: int,
        deadline: float,
        priorities: bool,
        dive: int = 0,
        clock=time.perf_counter,
    ):
        self.clock = clock
        self.prob, self.deadline, self.node_limit = prob, deadline, node_limit
        self.priorities = priorities
        self.owner, self.row_step, self.row_poly = row_info(prob)
        self.tight = prob.qp.l[prob.n_always :]
        self.geom = level_one_lower(prob)
        self.shift = np.zeros_like(self.tight)  # first-step relaxation t_1 / t_2 per row
        self.group_poly = prob.group_obstacle >= 0
        self.sides = np.asarray(warm, dtype=np.int64).copy()
        self.checks = self.nodes = self.qp_solves = 0
        self.best = None  # (U, sides) of the last feasible check
        self.last_check = 0.0  # [s] duration of the last check, on `clock`
        self.links = prob.links if dive > 0 else None
        self.dive = min(dive, CHECK_DIVE_QPS)
        self.budget_out = False

    def _links(self, groups: np.ndarray, rows: np.ndarray) -> bnb.Links | None:
        """The `bnb.Links` of the sub-problem of ``groups`` (G',) and their ``rows`` (R',)."""
        if self.links is None:
            return None
        return bnb.Links(self.links.group_class[groups], self.links.row_label[rows])

    def _lower(self, K4p: int, K4v: int) -> np.ndarray:
        """Row bounds: polygon rows tightened at steps < K4p, VO rows at steps < K4v (the first
        step only without relaxation), else the geometry; first-step rows relaxed by their shift."""
        tightened = (self.row_step < np.where(self.row_poly, K4p, K4v)) & (self.shift == 0.0)
        return np.where(tightened, self.tight, self.geom - self.shift)

    def _keep(self, K1: int, K3: int) -> np.ndarray:
        step = self.prob.group_step
        return np.where(self.group_poly, step < K1, step < K3)

    def solve(self, K1: int, K3: int, K4p: int, K4v: int = 0, optimal: bool = False):
        """Solve the prefix problem; (U, sides) or None (infeasible, or stopped by a limit).

        Args:
            K1: the polygon groups of steps < K1 are kept (the others dropped).
            K3: the VO groups of steps < K3 are kept.
            K4p: the kept polygon rows of steps < K4p keep their tightening (the others hold
                with the geometry only, `level_one_lower`).
            K4v: likewise for the VO rows.
            optimal: solve to optimality (the cost level), else stop at the first feasible
                point (a check).

        Returns:
            (U (nU,) [m/s²], sides (G,) int of the whole problem), or None.
        """
        start = self.clock()
        left = self.deadline - start
        if left <= max(CHECK_RESERVE, self.last_check):
            self.budget_out = True
            return None
        prob = self.prob
        keep = self._keep(K1, K3)
        lower = self._lower(K4p, K4v)
        g = np.flatnonzero(keep)
        all_sizes = np.diff(prob.group_ptr)
        sizes = all_sizes[g]
        rows = np.flatnonzero(np.repeat(keep, all_sizes))  # the kept groups' rows, in order
        qp, na = prob.qp, prob.n_always
        ptr = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        sub = bnb.DisjunctiveQP(
            qp.P,
            qp.q,
            np.concatenate([qp.A[:na], qp.A[na + rows]]),
            np.concatenate([qp.l[:na], lower[rows]]),
            np.concatenate([qp.u[:na], qp.u[na + rows]]),
            bnb.Groups(na + np.arange(rows.size), ptr),
            lb=qp.lb,
            ub=qp.ub,
            const=qp.const,
        )
        sol = bnb.solve(
            sub,
            warm_sides=self.sides[g],
            node_limit=self.node_limit,
            time_limit=left,
            first_feasible=not optimal,
            priorities=prob.group_step[g] if self.priorities else None,
            links=self._links(g, rows),
            dive_qp_limit=self.dive,
            clock=self.clock,
        )
        self.checks += 1
        self.last_check = self.clock() - start
        self.nodes += sol.nodes
        self.qp_solves += sol.qp_solves
        if sol.status is bnb.Status.TIME_LIMIT:
            self.budget_out = True
        if sol.x is None:
            return None
        sides = self.sides.copy()
        sides[g] = sol.sides
        self.sides = sides
        self.best = (sol.x, sides)
        return self.best

    def prefix(self, lo: int, hi: int, make, hi_known_infeasible: bool = False) -> int:
        """The largest K in [lo, hi] with ``solve(*make(K))`` feasible, given that K = lo is.

        Tries K = hi first (the whole horizon, the common case) unless it is known to fail, then
        gallops up from lo (lo+1, lo+2, lo+4, …: short prefixes are the usual answer in a jam)
        and bisects the last bracket. A check stopped by a limit counts as infeasible.

        Args:
            lo, hi: the range of K; K = lo is known feasible.
            make: K ↦ the arguments of `solve` for the prefix of length K.
            hi_known_infeasible: K = hi is known to fail (skip trying it first).
        """
        if hi <= lo:
            return lo
        if not hi_known_infeasible:
            if self.solve(*make(hi)) is not None:
                return hi
        good, bad, step = lo, hi, 1
        while good + step < bad and not self.budget_out:
            if self.solve(*make(good + step)) is not None:
                good, step = good + step, 2 * step
            else:
                bad = good + step
                break
        while bad - good > 1 and not self.budget_out:
            mid = (good + bad) // 2
            if self.solve(*make(mid)) is not None:
                good = mid
            else:
                bad = mid
        return good
