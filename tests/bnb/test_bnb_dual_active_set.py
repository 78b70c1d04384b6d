"""The dual active-set method (`bnb.dual_active_set`), both engines (DAQP's C solver with the
elastic-QP certificates, and the Python method), on random strictly convex QPs: against an
independent QP solver (DAQP through qpsolvers for the Python method; ProxQP cold with tight
tolerances for the DAQP engine), a numpy check of the KKT conditions, HiGHS for infeasibility and
the Farkas algebra recomputed here; warm starts from a basis and cut-offs."""

import math

import numpy as np
import pytest
import qpsolvers
from bnb_references import QP_SOLVER
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from bnb.bounds import dual_bound, proves_infeasible
from bnb.dual_active_set import ENGINES, ActiveSetStatus, DualActiveSet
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


def _reference(P, q, A, l, u, lb, ub, engine: str = "python") -> float:
    """The optimum by a solver that is not the engine under test (ProxQP for DAQP's)."""
    up, dn = np.isfinite(u), np.isfinite(l)
    G = np.vstack([A[up], -A[dn]])
    h = np.concatenate([u[up], -l[dn]])
    solver = "proxqp" if engine == "daqp" else QP_SOLVER
    kwargs = {"eps_abs": 1e-11, "eps_rel": 0.0} if solver == "proxqp" else {}
    x = qpsolvers.solve_qp(P, q, G, h, lb=lb, ub=ub, solver=solver, **kwargs)
    if x is None or (A[up] @ x > u[up] + 1e-6).any() or (A[dn] @ x < l[dn] - 1e-6).any():
        return math.inf
    return 0.5 * x @ P @ x + q @ x


def _agrees(value: float, ref: float, engine: str) -> bool:
    """The optimum against the reference's. DAQP's (the Python method's reference) is exact to
    round-off: 1e-7 relative both ways. ProxQP's (the DAQP engine's) can sit a few 1e-6 above the
    optimum and slightly outside the rows: the engine's value must not be above it (1e-7) and not
    far below it (1e-4); the KKT check is the exact test of optimality."""
    scale = max(1.0, abs(ref))
    if engine == "daqp":
        return -1e-4 * scale <= value - ref <= 1e-7 * scale
    return abs(value - ref) <= 1e-7 * scale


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


@pytest.mark.parametrize("engine", ENGINES)
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1))
@example(seed=437307)  # ProxQP, the DAQP engine's reference, fails on this feasible problem
@example(seed=25432227)  # ProxQP's optimum 2.7e-6 (relative) above the exact one
def test_cold_solve_matches_a_qp_solver_or_proves_infeasibility(engine, seed):
    P, q, A, l, u, lb, ub = _qp(seed)
    m = A.shape[0]
    rows = np.arange(m)
    out = DualActiveSet(P, q, A, engine).solve(l, u, lb, ub, rows)
    ref = _reference(P, q, A, l, u, lb, ub, engine)
    assert out.status in (ActiveSetStatus.SOLVED, ActiveSetStatus.INFEASIBLE), out.status
    if out.status is ActiveSetStatus.SOLVED:
        _check_kkt(P, q, A, l, u, lb, ub, out.x, out.z)  # the exact certificate of optimality
        value = 0.5 * out.x @ P @ out.x + q @ out.x
        if engine == "daqp" and not math.isfinite(ref):
            # ProxQP gives up on some feasible problems (seed 437307): HiGHS confirms feasibility
            assert lp_feasible(A, l, u, lb, ub) is True
            return
        assert math.isfinite(ref)
        assert _agrees(value, ref, engine), (value, ref)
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


@pytest.mark.parametrize("engine", ENGINES)
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), tighten=st.integers(0, 2**31 - 1))
def test_a_child_from_its_parents_basis_matches_the_cold_solve(engine, seed, tighten):
    """Tighten one row of a solved QP (a branch-and-bound child): resuming from the parent's
    basis gives what a cold solve and the reference give."""
    P, q, A, l, u, lb, ub = _qp(seed)
    m = A.shape[0]
    rows = np.arange(m)
    das = DualActiveSet(P, q, A, engine)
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
    ref = _reference(P, q, A, l2, u2, lb, ub, engine)
    assert child.status is cold.status
    if child.status is ActiveSetStatus.SOLVED:
        _check_kkt(P, q, A, l2, u2, lb, ub, child.x, child.z)
        value = 0.5 * child.x @ P @ child.x + q @ child.x
        if engine == "daqp" and not math.isfinite(ref):
            assert lp_feasible(A, l2, u2, lb, ub) is True  # ProxQP gave up on a feasible problem
        else:
            assert _agrees(value, ref, engine), (value, ref)
    else:
        assert math.isinf(ref) and proves_infeasible(A, l2, u2, lb, ub, child.z[:m])
    # the multipliers alone (no basis) start it too
    again = das.solve(l2, u2, lb, ub, rows, parent.z)
    assert again.status is child.status


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), tighten=st.integers(0, 2**31 - 1))
def test_the_elastic_qp_from_the_parents_active_set_gives_the_cold_ray(seed, tighten):
    """A child that DAQP reports infeasible gets its ray from the elastic QP started at the
    parent's active set. The elastic QP has one optimum, so the ray is the cold start's (to
    round-off); a ray flagged as checked proves the child infeasible (checked here again)."""
    P, q, A, l, u, lb, ub = _qp(seed)
    m = A.shape[0]
    rows = np.arange(m)
    das = DualActiveSet(P, q, A, "daqp")
    parent = das.solve(l, u, lb, ub, rows)
    if parent.status is not ActiveSetStatus.SOLVED:
        return
    r = tighten % m
    l2, u2 = l.copy(), u.copy()
    l2[r] = float(A[r] @ parent.x) + 2.0 + (tighten % 11)  # violated at the parent, often out of reach
    u2[r] = max(u2[r], l2[r])
    child = das.solve(l2, u2, lb, ub, rows, parent.z)
    if child.status is not ActiveSetStatus.INFEASIBLE:
        return
    assert proves_infeasible(A, l2, u2, lb, ub, child.z[:m])
    if not child.ray_checked:  # the Python method's ray
        return
    bu, bl = das._daqp_bounds(l2, u2, lb, ub, rows)
    warm = das._warm_marks(bu, bl, parent.z, None)
    warm_ray = das._daqp_ray(l2, u2, lb, ub, rows, bu, bl, warm)
    cold_ray = das._daqp_ray(l2, u2, lb, ub, rows, bu, bl, None)
    assert warm_ray is not None and np.array_equal(warm_ray, child.z)
    if cold_ray is not None:
        scale = np.abs(cold_ray).max()
        assert np.abs(warm_ray - cold_ray).max() <= 1e-6 * scale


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


def test_the_daqp_engine_certifies_infeasibility_without_the_python_method(monkeypatch):
    """x₁ + x₂ ≥ 3 in the box [-1, 1]²: DAQP reports it infeasible and its elastic QP gives the
    ray (the Python method, the other source of rays, is not called); with ``certify=False``
    the report comes back without a ray."""

    def forbidden(*args, **kwargs):
        raise AssertionError("the Python method ran")

    monkeypatch.setattr(DualActiveSet, "_python_solve", forbidden)
    P, q, A = np.eye(2), np.zeros(2), np.array([[1.0, 1.0], [1.0, -1.0]])
    l, u = np.array([3.0, -np.inf]), np.array([np.inf, 0.5])
    lb, ub = -np.ones(2), np.ones(2)
    das = DualActiveSet(P, q, A, "daqp")
    out = das.solve(l, u, lb, ub, np.arange(2))
    assert out.status is ActiveSetStatus.INFEASIBLE
    assert proves_infeasible(A, l, u, lb, ub, out.z[:2])
    G = np.vstack([A, np.eye(2)])
    assert np.abs(G.T @ out.z).max() <= 1e-9 * np.abs(out.z).max()  # an exact ray of [A; I]
    quick = das.solve(l, u, lb, ub, np.arange(2), certify=False)
    assert quick.status is ActiveSetStatus.INFEASIBLE and not quick.z.any()
    # the second row alone is feasible: solved by DAQP, KKT-checked here
    sol = das.solve(l, u, lb, ub, np.array([1]))
    assert sol.status is ActiveSetStatus.SOLVED
    _check_kkt(P, q, A[[1]], l[[1]], u[[1]], lb, ub, sol.x, np.r_[sol.z[1], sol.z[2:]])


def test_read_only_problem_data_are_accepted():
    """`bnb.DisjunctiveQP` holds read-only arrays; DAQP's workspace needs writable buffers, so
    the engine copies them (a read-only P once raised inside DAQP's setup)."""
    P, q, A, l, u, lb, ub = _qp(3)
    for arr in (P, q, A):
        arr.setflags(write=False)
    out = DualActiveSet(P, q, A, "daqp").solve(l, u, lb, ub, np.arange(A.shape[0]))
    ref = DualActiveSet(P, q, A, "python").solve(l, u, lb, ub, np.arange(A.shape[0]))
    assert out.status is ref.status
    if out.status is ActiveSetStatus.SOLVED:
        assert np.allclose(out.x, ref.x, atol=1e-7)


def test_an_unknown_engine_is_refused():
    with pytest.raises(ValueError, match="engine"):
        DualActiveSet(np.eye(1), np.zeros(1), np.ones((1, 1)), "fortran")
