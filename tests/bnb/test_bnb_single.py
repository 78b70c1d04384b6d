"""Problems without groups: one QP solved without the tree (`bnb.single`), against a QP solver."""

import math

import numpy as np
from bnb_references import fixed_sides_qp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bnb
from bnb import single


def _no_groups(seed: int, psd: bool = False, infeasible: bool = False) -> bnb.DisjunctiveQP:
    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(1, 7)), int(rng.integers(0, 8))
    L = rng.standard_normal((n, n))
    P = L @ L.T + (0.0 if psd else 0.05) * np.eye(n)
    if psd:
        P[:, 0] = P[0, :] = 0.0
    A = rng.standard_normal((m, n))
    x_ref = rng.uniform(-1, 1, n)
    l = A @ x_ref - rng.uniform(0.0, 1.0, m)
    u = np.where(rng.random(m) < 0.5, np.inf, A @ x_ref + rng.uniform(0.0, 1.0, m))
    l = np.where(rng.random(m) < 0.3, -np.inf, l)
    if infeasible and m:
        l[0], u[0] = np.abs(A[0]).sum() * 2.0 + 1.0, np.inf  # beyond the box's reach
    return bnb.DisjunctiveQP(
        P, 5 * rng.standard_normal(n), A, l, u, [], -np.ones(n), np.ones(n), rng.normal()
    )


@settings(deadline=None, max_examples=120, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), infeasible=st.booleans())
def test_the_single_qp_equals_a_qp_solver(seed, infeasible):
    prob = _no_groups(seed, infeasible=infeasible)
    ref = fixed_sides_qp(prob, np.zeros(0, np.int64))
    sol = bnb.solve(prob)
    if math.isinf(ref.objective):
        assert sol.status is bnb.Status.INFEASIBLE and sol.x is None
        return
    assert sol.status is bnb.Status.OPTIMAL
    assert prob.violation(sol.x) <= 1e-6
    assert abs(sol.objective - ref.objective) <= 1e-6 * max(1.0, abs(ref.objective))
    assert sol.bound <= sol.objective and sol.gap <= 1e-7
    assert sol.sides.shape == (0,)
    # the general search (the tree) gives the same optimum
    tree = bnb.solve(prob, active_set=False)
    assert abs(tree.objective - sol.objective) <= 1e-6 * max(1.0, abs(sol.objective))


def test_the_tree_is_skipped_only_for_definite_problems_without_groups(monkeypatch):
    used = []
    real = single.solve_single_qp
    monkeypatch.setattr(bnb.search, "solve_single_qp", lambda *a: used.append(real(*a)) or used[-1])
    sol = bnb.solve(_no_groups(1))
    assert len(used) == 1 and used[0] is sol
    # semidefinite P: the tree (with its polish and ProxQP stages) decides
    psd = _no_groups(2, psd=True)
    assert single.solve_single_qp(psd, 1e-6, 1e-7, False, 0.0) is None
    sol = bnb.solve(psd)
    ref = fixed_sides_qp(psd, np.zeros(0, np.int64))
    assert sol.status is bnb.Status.OPTIMAL
    assert abs(sol.objective - ref.objective) <= 1e-6 * max(1.0, abs(ref.objective))


def test_warm_statistics_of_a_single_qp():
    prob = _no_groups(3)
    cold, warm = bnb.solve(prob), bnb.solve(prob, warm_sides=np.zeros(0, np.int64))
    assert not cold.stats.warm_sides_given and cold.stats.warm_sides_feasible is None
    assert warm.stats.warm_sides_given and warm.stats.warm_sides_feasible and warm.stats.warm_sides_optimal
    assert warm.objective == cold.objective


@settings(
    deadline=None,
    max_examples=80,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(seed=st.integers(0, 2**31 - 1), scale=st.sampled_from([0.01, 0.3, 1.0]))
def test_an_interior_unconstrained_minimiser_is_the_optimum_without_an_active_set_solve(
    seed, scale, monkeypatch
):
    """When ``−P⁻¹q`` meets every row it is returned, with its objective as the bound, and no
    active-set solve runs; otherwise the active set decides. Both against an independent QP."""
    prob = _no_groups(seed)
    prob = bnb.DisjunctiveQP(prob.P, scale * prob.q, prob.A, prob.l, prob.u, [], prob.lb, prob.ub, prob.const)
    x_free = np.linalg.solve(prob.P, -prob.q)
    interior = prob.violation(x_free) <= 1e-6
    with monkeypatch.context() as patch:
        if interior:
            patch.setattr(single, "DualActiveSet", None)  # calling it would raise
        sol = bnb.solve(prob)
    ref = fixed_sides_qp(prob, np.zeros(0, np.int64))
    assert sol.status is bnb.Status.OPTIMAL
    assert abs(sol.objective - ref.objective) <= 1e-6 * max(1.0, abs(ref.objective))
    assert sol.bound <= sol.objective + 1e-12 and sol.gap <= 1e-7
    if interior:
        np.testing.assert_allclose(sol.x, x_free, atol=1e-9)
        assert sol.bound == sol.objective


def test_the_hessian_terms_follow_the_problem_s_p():
    """The single-QP path keeps the last P's (λ, P⁻¹) by identity: problems that alternate
    between two P (and a semidefinite one, which must go to the tree) each get their own, and
    every answer equals a fresh solve of the same problem with the cache cleared."""
    probs = [_no_groups(s) for s in (3, 4)] + [_no_groups(5, psd=True)]
    probs += [p.with_vectors(q=-p.q) for p in probs]
    for _ in range(2):
        for p in probs:
            got = single.solve_single_qp(p, 1e-6, 1e-7, False, 0.0)
            single._last = (None, None)
            fresh = single.solve_single_qp(p, 1e-6, 1e-7, False, 0.0)
            assert (got is None) == (fresh is None)
            if got is not None:
                assert got.status is fresh.status
                np.testing.assert_array_equal(got.x, fresh.x)
            single.solve_single_qp(probs[0], 1e-6, 1e-7, False, 0.0)  # leave another P cached
    assert single.solve_single_qp(probs[2], 1e-6, 1e-7, False, 0.0) is None  # P only semidefinite
