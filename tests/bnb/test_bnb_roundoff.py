"""Presolve round-off: a row tight at the corner of the box is feasible, not "holds nowhere"."""

from __future__ import annotations

import numpy as np

import bnb


def test_a_row_tight_at_the_box_corner_up_to_round_off_is_feasible():
    # -0.015 u ≥ 0.15 (1 + 2.4e-15) holds only at u = -10, the box's edge, to round-off: the case
    # of a stop-point row whose full braking input just clears the wall. The presolve used to
    # call the group empty (amax = 0.15 < l) and the problem infeasible.
    l = 0.15 * (1 + 2.4e-15)
    qp = bnb.DisjunctiveQP(
        np.eye(2),
        np.zeros(2),
        np.array([[0.0, -0.015], [1.0, 0.0]]),
        np.array([l, 5.0]),
        np.array([np.inf, np.inf]),
        bnb.Groups(np.array([0, 1]), np.array([0, 2])),
        lb=np.full(2, -10.0),
        ub=np.full(2, 10.0),
    )
    assert not np.any(qp.A[0] * np.where(qp.A[0] > 0, qp.ub, qp.lb) >= l)  # strictly past amax
    sol = bnb.solve(qp)
    assert sol.status is bnb.Status.OPTIMAL
    assert abs(sol.x[0] - 5.0) < 1e-6  # the cheaper side, u_x ≥ 5 (cost 12.5 against 50)
    # With the second side gone, the tight row alone is feasible too.
    only = bnb.DisjunctiveQP(
        np.eye(2),
        np.zeros(2),
        qp.A[:1],
        qp.l[:1],
        qp.u[:1],
        bnb.Groups(np.array([0]), np.array([0, 1])),
        lb=qp.lb,
        ub=qp.ub,
    )
    sol = bnb.solve(only)
    assert sol.status is bnb.Status.OPTIMAL and sol.x[1] <= -10.0 + 1e-6
