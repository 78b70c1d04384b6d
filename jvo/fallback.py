"""The prioritised fallback of SPEC §6: the plan of an agent whose hard problem has no solution.

Strict priorities, each level solved exactly and never traded for a lower one:

1. the polygons' inflated geometry (rows without the chance tightening), at every step where
   some plan satisfies it; at the first step the rows keep their tightening (the applied step's
   chance constraint: with geometry alone, the noise pushes an agent pinned against a wall into
   it about every other step) and include the stop points (`jvo.problem.stop_gain`), relaxed only
   after the positions;
2. the first predicted step's inflated velocity obstacles;
3. the later steps' velocity-obstacle geometry, earliest step first;
4. the risk tightening, earliest step first;
5. the cost.

The first step is the one the plant applies, and it is a planar problem in ``u_0``
(`jvo.step_one`): where no input in the box clears the polygons at step one, the rows of level
1 at step one are relaxed by the least worst penetration ``t_1`` [m] (ORCA's third linear
program); then, with the polygons so held, the first step's VO rows by the least worst
penetration ``t_2`` [m/s]. Both are exact (vertex enumeration).

Later levels are *prefixes*: the largest ``K_1`` such that the polygons' geometry holds at steps
1…K_1, then the largest ``K_3`` such that the VO geometry holds at steps 1…K_3 as well, then the
largest ``K_4`` such that the tightening holds at steps 1…K_4. A prefix is feasible whenever a
longer one is, so each is found by bisection over feasibility checks (`bnb.solve` with
``first_feasible``, exact unless a limit stops it, which counts as "no": the answer is then a
shorter, still valid prefix). Level 5 minimises the cost with every row of the chosen prefixes
hard and every other row dropped. The result records each level (`FallbackReport`).

Rows beyond the prefixes are dropped rather than penalised: a penalty would let the cost trade
them against each other again, and the plan is recomputed at the next step anyway.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ._prefix_search import PrefixSearch, level_one_lower
from .step_one import PlanarRows, least_penetration

__all__ = [
    "FallbackReport",
    "FallbackPlan",
    "Level",
    "assess",
    "first_step_rows",
    "fallback",
    "level_one_lower",
]


class Level:
    """Priority levels a plan meets, counted from the top (SPEC §6); `assess` computes them.

    0: the polygons' geometry fails at the first step (least penetration applied), counting
       the stop points (`FallbackReport.stop_penetration` > 0 with ``polygon_penetration`` 0:
       the positions clear the walls, only the braking certificate is relaxed);
    1: polygons hold at the first step, its VO geometry fails (least penetration applied);
    2: the whole first step's geometry holds, a later step's fails;
    3: the geometry holds at every step, some tightening fails;
    4: every row holds (the plan is feasible for the hard problem, not proven optimal);
    5: the hard problem's optimum.
    """

    PENETRATION = 0
    POLYGONS = 1
    STEP_ONE = 2
    GEOMETRY = 3
    FEASIBLE = 4
    OPTIMAL = 5
    NAMES = ("penetration", "polygons", "step_one", "geometry", "feasible", "optimal")


@dataclasses.dataclass(frozen=True)
class FallbackReport:
    """What each priority level reached.

    Attributes:
        polygon_penetration: t_1 [m] worst polygon penetration accepted at the first step (0: none).
        vo_penetration: t_2 [m/s] worst first-step VO penetration accepted (0: none).
        polygon_steps: the prefix K_1 of steps whose polygon geometry held (steps 1…K; the
            horizon N when all did).
        vo_steps: the prefix K_3 of steps whose VO geometry held.
        tightened_steps: K_4, the shorter of the polygons' and the VOs' tightening prefixes.
        checks: feasibility solves made.
        budget_out: the time budget ended the search before every level was settled (the
            prefixes are then valid but maybe short).
        polygon_tightened_steps: the prefix of steps whose polygon rows kept their tightening
            (searched first).
        vo_tightened_steps: likewise for the VO rows (searched second).
        stop_penetration: [m] worst penetration of the first step's stop-point rows accepted.
    """

    polygon_penetration: float
    vo_penetration: float
    polygon_steps: int
    vo_steps: int
    tightened_steps: int
    checks: int
    budget_out: bool
    polygon_tightened_steps: int = 0
    vo_tightened_steps: int = 0
    stop_penetration: float = 0.0


@dataclasses.dataclass(frozen=True, eq=False)
class FallbackPlan:
    """U (nU,) the plan; sides (G,) the row chosen in every group of the full problem;
    report: `FallbackReport`; nodes, qp_solves: B&B work of all the solves; shift (R,) the
    relaxation of each grouped row's geometric bound that the later levels kept [m/s for VO rows,
    m for edges], nonzero at the first step only."""

    U: np.ndarray
    sides: np.ndarray
    report: FallbackReport
    nodes: int
    qp_solves: int
    shift: np.ndarray


# ------------------------------------------------------------------------------ rows of a problem
def first_step_rows(
    prob, nu: int, lower: np.ndarray | None = None, groups: np.ndarray | None = None
) -> PlanarRows:
    """The first step's rows of an `jvo.planner.AgentProblem` in the plane of ``u_0``.

    Args:
        prob: the agent problem; its step-0 rows depend on ``u_0`` (the first ``nu`` entries of U)
            only.
        nu: input dimension.
        lower: (R,) lower bounds of the grouped rows to use (default: the hard, tightened ones).
        groups: (G,) bool, the step-0 groups to include (default: all of them).
    """
    qp, na = prob.qp, prob.n_always
    lower = qp.l[na:] if lower is None else lower
    sel = prob.group_step == 0 if groups is None else groups & (prob.group_step == 0)
    all_sizes = np.diff(prob.group_ptr)
    sizes = all_sizes[sel]
    rows = np.flatnonzero(np.repeat(sel, all_sizes))  # the selected groups' rows, in order
    A = qp.A
    always = np.flatnonzero(~np.any(A[:na, nu:], axis=1))
    return PlanarRows(
        a=A[na + rows, :nu],
        b=lower[rows],
        ptr=np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64),
        C=A[always, :nu],
        cl=qp.l[always],
        cu=qp.u[always],
        lo=qp.lb[:nu],
        hi=qp.ub[:nu],
    )


def _group_shortfall(prob, U: np.ndarray, lower: np.ndarray) -> np.ndarray:
    """(G,) by how much each group misses its best row at U: ``min_r (l_r − A_r U)``, ≤ 0 holds."""
    if prob.group_step.size == 0:
        return np.zeros(0)
    short = lower - prob.qp.A[prob.n_always :] @ U
    return np.minimum.reduceat(short, prob.group_ptr[:-1])


def assess(prob, U: np.ndarray, tol: float = 1e-6) -> tuple[int, float, float]:
    """The priority level (`Level`, 0–4) a plan U meets, and its slacks.

    Args:
        prob: the agent's `jvo.agent_problem.AgentProblem`.
        U: (nU,) the plan's inputs [m/s²].
        tol: a row holds when it misses its bound by at most this (the rows' units).

    Returns:
        (level, max_slack, first_slack): level as in `Level` (4 = every hard row holds; the
        caller knows whether it is optimal); the largest shortfall of any group from its tightened
        rows over the horizon, and over the first step [m/s for VO rows, m for polygon edges].
    """
    if prob.group_step.size == 0:
        return Level.FEASIBLE, 0.0, 0.0
    tight = prob.qp.l[prob.n_always :]
    short_t = _group_shortfall(prob, U, tight)
    short_g = _group_shortfall(prob, U, tight - prob.backoff)
    first = prob.group_step == 0
    poly = prob.group_obstacle >= 0
    if np.any(short_g[first & poly] > tol):
        level = Level.PENETRATION
    elif np.any(short_g[first] > tol):
        level = Level.POLYGONS
    elif np.any(short_g > tol):
        level = Level.STEP_ONE
    elif np.any(short_t > tol):
        level = Level.GEOMETRY
    else:
        level = Level.FEASIBLE
    slack = np.maximum(short_t, 0.0)
    return level, float(slack.max(initial=0.0)), float(slack[first].max(initial=0.0))


# ------------------------------------------------------------------------------------ the search
def fallback(
    prob,
    nu: int,
    horizon: int,
    warm: np.ndarray,
    deadline: float,
    node_limit: int,
    brake: np.ndarray,
    branch_by_step: bool = True,
    tight_first_feasible: bool = True,
    proved_infeasible: bool = True,
    linked_dive: int = 0,
    clock=time.perf_counter,
) -> FallbackPlan:
    """The prioritised fallback plan of an agent problem (see the module docstring).

    Args:
        prob: the `jvo.planner.AgentProblem` whose hard problem has no (known) solution.
        nu: input dimension.
        horizon: N.
        warm: (G,) warm-start sides (−1: none).
        deadline: ``clock()`` value after which no new check starts (the budget).
        node_limit: B&B node limit of each check.
        brake: (nU,) a plan to complete the first-step input with when no check finishes in time
            (e.g. braking); its first input is replaced by the planar solution.
        branch_by_step: pass the prediction steps as B&B priorities.
        tight_first_feasible: False when the first step's tightened rows are known to be
            infeasible (`jvo.step_one.feasible_point` said so): no tightening is then tried.
        proved_infeasible: the hard problem is known to be infeasible (not only unsolved within
            the limits), so the whole tightening is not tried again.
        linked_dive: relaxations of the linked dive (`bnb.dive`) allowed in each check, at most
            `jvo._prefix_search.CHECK_DIVE_QPS` (0: none).
        clock: the clock of ``deadline`` (`time.perf_counter`, or `time.thread_time` for
            `SolverOptions.clock` ``"cpu"``).

    Returns:
        `FallbackPlan`; it always has a plan: at worst the exact first-step answer followed by
        ``brake``'s later inputs.
    """
    s = PrefixSearch(prob, warm, node_limit, deadline, branch_by_step, linked_dive, clock)
    row_step, row_poly = s.row_step, s.row_poly
    first_rows = row_step == 0
    # Levels 1 and 2 at the first step, exactly in the plane of u_0.
    g_first = prob.group_step == 0
    planar = first_step_rows(prob, nu, lower=s.geom, groups=g_first)
    row_ids = np.flatnonzero(first_rows)  # same order as planar's rows (groups are contiguous)
    poly_p = row_poly[row_ids]
    stop_g = np.zeros_like(g_first) if prob.group_stop is None else prob.group_stop
    stop_r = stop_g[s.owner[row_ids]]
    positions = first_step_rows(prob, nu, lower=s.geom, groups=g_first & s.group_poly & ~stop_g)
    t1 = least_penetration(positions)[0] if positions.ptr.size > 1 else 0.0
    t1s = 0.0
    if stop_g.any():  # the stop points, with the positions held at t1
        polys = first_step_rows(prob, nu, lower=s.geom, groups=g_first & s.group_poly)
        is_stop = stop_r[poly_p]
        t1s = least_penetration(
            polys, weights=np.where(is_stop, 1.0, 0.0), base_shift=np.where(is_stop, 0.0, t1)
        )[0]
    poly_shift = np.where(stop_r, t1s, t1)
    t2, u0 = least_penetration(
        planar, weights=np.where(poly_p, 0.0, 1.0), base_shift=np.where(poly_p, poly_shift, 0.0)
    )
    s.shift[row_ids] = np.where(poly_p, poly_shift, t2)
    N = horizon
    has_poly, has_vo = s.group_poly.any(), (~s.group_poly).any()
    # Levels 1–3 at once when every step's geometry can hold (the common case: the hard problem
    # failed on its tightening or on a first-step penetration).
    K1 = K3 = N
    all_geometry = s.solve(N, N, 0) is not None
    if not all_geometry:
        # Level 1: the polygons' prefix, without the VO rows.
        K1 = s.prefix(1, N, lambda K: (K, 0, 0)) if has_poly else N
        K3 = 0
        if has_vo and not s.budget_out:
            # Level 2: the first step's VO rows with the polygons' prefix; relaxed further if the
            # later polygon rows, which the planar problem does not see, conflict with them.
            for extra in (0.0, 0.5, 2.0):
                if extra:
                    s.shift[row_ids[~poly_p]] = t2 + extra
                if s.solve(K1, 1, 0) is not None:
                    K3, t2 = 1, t2 + extra
                    break
                if s.budget_out:
                    break
            if K3 == 0:
                s.shift[row_ids[~poly_p]] = 0.0
            else:  # Level 3: the later steps' VO geometry, earliest first.
                K3 = s.prefix(1, N, lambda K: (K1, K, 0), hi_known_infeasible=K1 == N)
        elif not has_vo:
            K3 = N
    # Level 4: the tightening, earliest first, the polygons' before the VOs' (a wall's margin is
    # what keeps the noise from pushing a squeezed agent into it); none when the first step's
    # tightened rows are already infeasible in the plane, and not all of it when the hard
    # problem was proved infeasible with every step's geometry held.
    K4p = K4v = 0
    if has_poly and not s.budget_out:
        K4p = s.prefix(
            0,
            K1,
            lambda K: (K1, K3, K, 0),
            hi_known_infeasible=proved_infeasible and K1 == K3 == N and not has_vo,
        )
    if tight_first_feasible and not s.budget_out:
        if has_vo and K3 > 0:
            K4v = s.prefix(
                0,
                K3,
                lambda K: (K1, K3, K4p, K),
                hi_known_infeasible=proved_infeasible and K1 == K3 == K4p == N,
            )
    K4 = min(K4p if has_poly else N, K4v if has_vo else N)
    # Level 5: the cost.
    best = s.solve(K1, K3, K4p, K4v, optimal=True) or s.best
    if best is None:
        U = np.array(brake, dtype=np.float64)
        U[:nu] = u0
        sides = np.asarray(prob.qp.sides_at(U)) if prob.group_step.size else np.zeros(0, np.int64)
    else:
        U, sides = best
    report = FallbackReport(
        polygon_penetration=float(t1),
        vo_penetration=float(t2) if K3 >= 1 or not has_vo else float("inf"),
        polygon_steps=int(K1),
        vo_steps=int(K3),
        tightened_steps=int(K4),
        checks=s.checks,
        budget_out=s.budget_out,
        polygon_tightened_steps=int(K4p),
        vo_tightened_steps=int(K4v),
        stop_penetration=float(t1s),
    )
    return FallbackPlan(
        U=U, sides=sides, report=report, nodes=s.nodes, qp_solves=s.qp_solves, shift=s.shift.copy()
    )
