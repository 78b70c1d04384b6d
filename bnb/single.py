"""A problem without groups is one convex QP: solved without the tree when P ≻ 0.

Most problems a planner poses in open space have no disjunction at all (83 % of the agent-steps of
the paper's 6-agent circle). For them the presolve, the node queue and the bounding machinery of
`bnb.tree` are pure overhead. When the unconstrained minimiser ``−P⁻¹q`` meets every row (85 % of
those problems on that circle), it is the optimum, and its objective is its own lower bound.
Otherwise one dual active-set solve (`bnb.dual_active_set`) over every row gives the optimum,
exact to round-off, or a Farkas ray that `bnb.bounds.proves_infeasible` verifies. Anything else
(P only semidefinite, a failed or unverified solve, a point that misses a row by more than
``feas_tol``) returns None, and `bnb.solve` runs the general search, which has the ProxQP and
HiGHS fallbacks.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .bounds import dual_bound, proves_infeasible
from .dual_active_set import ActiveSetStatus, DualActiveSet
from .factors import cholesky_factors
from .presolve import PresolveReport
from .problem import DisjunctiveQP
from .solution import Solution, Stats, Status

__all__ = ["solve_single_qp"]

_EMPTY = np.zeros(0, np.int64)


def solve_single_qp(
    prob: DisjunctiveQP, feas_tol: float, gap_tol: float, warm_given: bool, t0: float, engine: str = "daqp"
) -> Solution | None:
    """`prob` (no groups) solved as one QP, or None when the general search must decide.

    Args:
        prob: a problem with ``n_groups == 0``.
        feas_tol: the largest row or box violation accepted at the solution (problem units).
        gap_tol: the largest relative gap between the objective and the verified dual bound
            for which the solution is called optimal (else None).
        warm_given: whether the caller passed warm sides (for `Stats.warm_sides_given`; with no
            group they are empty, and the QP they fix is this one).
        t0: `time.perf_counter` at the start of the solve (`Solution.time` counts from it).
        engine: where the active-set solve runs (`bnb.dual_active_set.ENGINES`).

    Returns:
        an OPTIMAL `Solution` (gap from the verified dual bound), an INFEASIBLE one (a verified
        Farkas ray), or None.
    """
    if prob.n_groups:
        raise ValueError(f"solve_single_qp needs a problem without groups, got {prob.n_groups}")
    P = prob.P
    lam, Pinv = _hessian_terms(P, prob.lambda_min)
    if Pinv is None:
        return None
    # The unconstrained minimiser of the strictly convex objective, when it meets every row,
    # is the optimum, and its objective is a lower bound on the QP's: most open-space problems.
    try:
        x = -(Pinv @ prob.q)
        if prob.violation(x) <= feas_tol:
            obj = prob.objective(x)
            return _solution(prob, x, obj, obj, Status.OPTIMAL, warm_given, t0)
        das = DualActiveSet(P, prob.q, prob.A, engine)
    except np.linalg.LinAlgError:
        return None
    rows = np.arange(prob.m)
    out = das.solve(prob.l, prob.u, prob.lb, prob.ub, rows)
    m = prob.m
    if out.status is ActiveSetStatus.INFEASIBLE:
        if not proves_infeasible(prob.A, prob.l, prob.u, prob.lb, prob.ub, out.z[:m]):
            return None
        return _solution(prob, None, math.inf, math.inf, Status.INFEASIBLE, warm_given, t0)
    if out.status is not ActiveSetStatus.SOLVED or not np.isfinite(out.x).all():
        return None
    x = out.x
    if prob.violation(x) > feas_tol:
        return None
    obj = prob.objective(x)
    bound = dual_bound(P, prob.q, prob.A, prob.l, prob.u, prob.lb, prob.ub, lam, x, out.z[:m]) + prob.const
    if obj - bound > gap_tol * max(1.0, abs(obj)):
        return None
    return _solution(prob, x, obj, min(bound, obj), Status.OPTIMAL, warm_given, t0)


_last: tuple = (None, None)  # (P, (λ, P⁻¹)) of the last call, replaced whole (thread-safe reads)


def _hessian_terms(P: np.ndarray, lambda_min: float) -> tuple[float, np.ndarray | None]:
    """(λ, P⁻¹) for the single-QP path: λ = ``lambda_min`` (P's smallest eigenvalue, from the
    problem) less a round-off margin, and P⁻¹, or None when λ does not clear
    ``1e-8 max(1, max |P|)`` (P not safely ≻ 0).

    A problem's P is read-only and its ``lambda_min`` is a function of P alone; a planner's
    problems share one P object (`bnb.factors` caches the checked Hessian by its bytes, and
    `DisjunctiveQP.with_vectors` keeps it), so the terms of the last P are kept by identity.
    """
    global _last
    held = _last
    if held[0] is P:
        return held[1]
    lam = lambda_min - 1e-10 * float(np.abs(P).sum(1).max())
    Pinv = None
    if lam > 1e-8 * max(1.0, float(np.abs(P).max())):
        try:
            Pinv = cholesky_factors(P)[2]
        except np.linalg.LinAlgError:
            Pinv = None
    if not P.flags.writeable:
        _last = (P, (lam, Pinv))
    return lam, Pinv


def _solution(prob, x, obj, bound, status, warm_given, t0) -> Solution:
    elapsed = time.perf_counter() - t0
    found = x is not None
    stats = Stats(
        qp_iterations=0,
        qp_time=0.0,
        python_time=elapsed,
        root_bound=bound,
        time_to_first_incumbent=elapsed if found else None,
        nodes_to_first_incumbent=0 if found else None,
        warm_sides_given=warm_given,
        warm_sides_feasible=found if warm_given else None,
        warm_sides_optimal=found if warm_given else None,
        presolve=PresolveReport(),
        max_depth=0,
        pruned_by_bound=0,
        pruned_infeasible=0 if found else 1,
        feasible_leaves=1 if found else 0,
        unresolved_nodes=0,
        lp_checks=0,
        polish_failures=0,
    )
    gap = max(0.0, (obj - bound) / max(1.0, abs(obj))) if found else math.inf
    return Solution(
        x=x,
        objective=obj,
        status=status,
        sides=_EMPTY.copy() if found else None,
        nodes=1,
        qp_solves=0,
        gap=gap,
        bound=bound if found else math.inf,
        time=elapsed,
        stats=stats,
    )
