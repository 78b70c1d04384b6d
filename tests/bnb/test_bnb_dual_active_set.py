"""The dual active-set method (`bnb.dual_active_set`) on random strictly convex QPs, against an
independent QP solver (DAQP when installed), a numpy check of the KKT conditions, HiGHS for
infeasibility and the Farkas algebra recomputed here; warm starts from a basis and cut-offs."""

import math

import numpy as np
import qpsolvers
from bnb_references import QP_SOLVER
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bnb.bounds import dual_bound, proves_infeasible
from bnb.dual_active_set import ActiveSetStatus, DualActiveSet
from bnb.relaxation import lp_feasible


def _qp(seed: int):
    """P ≻ 0 (n, n), q, A (m, n), l, u with infinite, equal and two-sided rows, box [-2, 2]ⁿ."""
    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(2, 9)), int(rng.integers(1, 14))
    M = rng.standard_normal((n, n))
    P = M @ M.T + 0.1 * np.eye(n)
    q = 3 * rng.standard_normal(n)
    A = rng.standard_normal((m, n))
    l = rng.standard_normal(m) - 2 * rng.random()
    u = l + 3 * rng.random(m)
    l[rng.random(m) < 0.3] = -np.inf
    u[rng.random(m) < 0.3] = np.inf
    eq = (rng.random(m) < 0.1) & np.isfinite(l)
    u[eq] = l[eq]
    return P, q, A, l, u, -2.0 * np.ones(n), 2.0 * np.ones(n)


def _reference(P, q, A, l, u, lb, ub) -> float:
    up, dn = np.isfinite(u), np.isfinite(l)
    G = np.vstack([A[up], -A[dn]])
    h = np.concatenate([u[up], -l[dn]])
    kwargs = {"eps_abs": 1e-11, "eps_rel": 0.0} if QP_SOLVER == "proxqp" else {}
    x = qpsolvers.solve_qp(P, q, G, h, lb=lb, ub=ub, solver=QP_SOLVER, **kwargs)
    return math.inf if x is None else 0.5 * x @ P @ x + q @ x


def _check_kkt(P, q, A, l, u, lb, ub, x, z):
    """Primal feasibility, stationarity Px + q + Gᵀz = 0, signs and complementarity of z."""
    m = A.shape[0]
    G = np.vstack([A, np.eye(len(q))])
    L, U = np.concatenate([l, lb]), np.concatenate([u, ub])
    g = G @ x
    assert (g >= L - 1e-8).all() and (g <= U + 1e-8).all()
    assert np.abs(P @ x + q + G.T @ z).max() <= 1e-8 * max(1.0, np.abs(q).max())
    assert np.all((z <= 1e-12) | (np.abs(g - U) <= 1e-8)), "upper multiplier on a slack row"
    assert np.all((z >= -1e-12) | (np.abs(g - L) <= 1e-8)), "lower multiplier on a slack row"
    assert z.shape == (m + len(q),)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1))
def test_cold_solve_matches_a_qp_solver_or_proves_infeasibility(seed):
    P, q, A, l, u, lb, ub = _qp(seed)
    m = A.shape[0]
    rows = np.arange(m)
    out = DualActiveSet(P, q, A).solve(l, u, lb, ub, rows)
    ref = _reference(P, q, A, l, u, lb, ub)
    assert out.status in (ActiveSetStatus.SOLVED, ActiveSetStatus.INFEASIBLE), out.status
    if out.status is ActiveSetStatus.SOLVED:
        assert math.isfinite(ref)
        value = 0.5 * out.x @ P @ out.x + q @ out.x
        assert abs(value - ref) <= 1e-7 * max(1.0, abs(ref)), (value, ref)
        _check_kkt(P, q, A, l, u, lb, ub, out.x, out.z)
        lam = float(np.linalg.eigvalsh(P)[0])
        assert abs(dual_bound(P, q, A, l, u, lb, ub, lam, out.x, out.z[:m]) - value) <= 1e-7 * max(
            1.0, abs(value)
        )
        return
    assert math.isinf(ref) and lp_feasible(A, l, u, lb, ub) is False
    assert proves_infeasible(A, l, u, lb, ub, out.z[:m])
    # the Farkas algebra by hand: y ≥ 0 on the rows' sides, Σ y g = 0, Σ y·bound < 0
    z = out.z
    G = np.vstack([A, np.eye(len(q))])
    L, U = np.concatenate([l, lb]), np.concatenate([u, ub])
    y_up, y_lo = np.maximum(z, 0.0), np.maximum(-z, 0.0)
    assert np.all(np.isfinite(U[y_up > 0])) and np.all(np.isfinite(L[y_lo > 0]))
    assert np.abs(G.T @ z).max() <= 1e-8 * max(1.0, np.abs(z).max())
    assert y_up[y_up > 0] @ U[y_up > 0] - y_lo[y_lo > 0] @ L[y_lo > 0] < 0


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), tighten=st.integers(0, 2**31 - 1))
def test_a_child_from_its_parents_basis_matches_the_cold_solve(seed, tighten):
    """Tighten one row of a solved QP (a branch-and-bound child): resuming from the parent's
    basis gives what a cold solve and the reference give."""
    P, q, A, l, u, lb, ub = _qp(seed)
    m = A.shape[0]
    rows = np.arange(m)
    das = DualActiveSet(P, q, A)
    parent = das.solve(l, u, lb, ub, rows)
    if parent.status is not ActiveSetStatus.SOLVED:
        return
    r = tighten % m
    a = float(A[r] @ parent.x)
    l2, u2 = l.copy(), u.copy()
    l2[r] = a + 0.5 + (tighten % 7) / 7.0  # violated at the parent's point
    u2[r] = max(u2[r], l2[r])
    child = das.solve(l2, u2, lb, ub, rows, parent.z, parent.basis)
    cold = das.solve(l2, u2, lb, ub, rows)
    ref = _reference(P, q, A, l2, u2, lb, ub)
    assert child.status is cold.status
    if child.status is ActiveSetStatus.SOLVED:
        value = 0.5 * child.x @ P @ child.x + q @ child.x
        assert abs(value - ref) <= 1e-7 * max(1.0, abs(ref)), (value, ref)
        _check_kkt(P, q, A, l2, u2, lb, ub, child.x, child.z)
    else:
        assert math.isinf(ref) and proves_infeasible(A, l2, u2, lb, ub, child.z[:m])
    # the multipliers alone (no basis) start it too
    again = das.solve(l2, u2, lb, ub, rows, parent.z)
    assert again.status is child.status


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), frac=st.floats(0.0, 1.0))
def test_a_cutoff_stops_with_a_valid_bound(seed, frac):
    """A cutoff below the optimum stops the solve once the dual objective passes it; the bound
    it reports, and the Lagrangian bound of its multipliers, are at most the optimum."""
    P, q, A, l, u, lb, ub = _qp(seed)
    m = A.shape[0]
    rows = np.arange(m)
    das = DualActiveSet(P, q, A)
    full = das.solve(l, u, lb, ub, rows)
    if full.status is not ActiveSetStatus.SOLVED:
        return
    opt = 0.5 * full.x @ P @ full.x + q @ full.x
    free = float(q @ das.Ct_inv @ das.w0) * 0.5  # the unconstrained minimum, ½ qᵀx*
    cutoff = free + frac * (opt - free)
    out = das.solve(l, u, lb, ub, rows, cutoff=cutoff)
    assert out.status in (ActiveSetStatus.CUTOFF, ActiveSetStatus.SOLVED)
    assert out.bound <= opt + 1e-9 * max(1.0, abs(opt))
    if out.status is ActiveSetStatus.CUTOFF:
        assert out.bound >= cutoff
        lam = float(np.linalg.eigvalsh(P)[0])
        assert dual_bound(P, q, A, l, u, lb, ub, lam, out.x, out.z[:m]) <= opt + 1e-9 * max(1.0, abs(opt))
