"""The node relaxation as the search solves it: over the rows the box does not imply, by the
active-set polish from the parent's point when it converges, else by ProxQP. Checked against
brute-force enumeration of sides on MPC-structured instances (groups per neighbour and step,
sides correlated over the steps) and against the full relaxation over every row."""

import math

import numpy as np
from bnb_instances import mpc_instance, random_small
from bnb_references import QP_SOLVER, brute_force
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bnb
from bnb import presolve
from bnb.relaxation import QPStatus
from bnb.tree import Tree

REL = 1e-6


def _close(a, b, rel=REL):
    return abs(a - b) <= rel * max(1.0, abs(b))


def _tree(prob):
    return Tree(prob, presolve.presolve(prob), gap_tol=1e-9, feas_tol=1e-6, eps_abs=1e-9, max_iter=1000)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    size=st.sampled_from([(3, 2), (4, 2), (3, 3)]),
    radius=st.sampled_from([0.4, 0.8, 1.2]),
    seed=st.integers(0, 2**31 - 1),
    soft=st.booleans(),
)
def test_mpc_structured_instances_match_brute_force(size, radius, seed, soft):
    N, n_neighbours = size
    prob = mpc_instance(N, n_neighbours, seed=seed, soft=soft, margin=0.3, radius=radius)
    ref = brute_force(prob).objective
    sol = bnb.solve(prob)
    if math.isinf(ref):
        assert sol.status is bnb.Status.INFEASIBLE, sol
        return
    assert sol.status is bnb.Status.OPTIMAL, sol
    assert _close(sol.objective, ref), (sol.objective, ref)
    assert prob.violation(sol.x) <= 1e-6


def _exact(prob, rows, l, u) -> float:
    """min ½xᵀPx + qᵀx + const s.t. l ≤ A x ≤ u on `rows` and the box, by an active-set solver
    (DAQP through qpsolvers when installed); inf when infeasible."""
    import qpsolvers

    A, lo, hi = prob.A[rows], l[rows], u[rows]
    up, dn = np.isfinite(hi), np.isfinite(lo)
    G = np.vstack([A[up], -A[dn]])
    h = np.concatenate([hi[up], -lo[dn]])
    kwargs = {"eps_abs": 1e-11, "eps_rel": 0.0} if QP_SOLVER == "proxqp" else {}
    x = qpsolvers.solve_qp(
        prob.P.copy(), prob.q.copy(), G, h, lb=prob.lb.copy(), ub=prob.ub.copy(), solver=QP_SOLVER, **kwargs
    )
    return math.inf if x is None else prob.objective(x)


def _node(tree, rng):
    """A random node: one fixed side for a random subset of the groups (no exclusions)."""
    n_groups = tree.gp.size - 1
    take = rng.random(n_groups) < 0.5
    fixed = np.array([rng.integers(tree.gp[g], tree.gp[g + 1]) for g in np.flatnonzero(take)], dtype=np.int64)
    return fixed[tree.can_hold[fixed]] if fixed.size else fixed


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1))
def test_row_subset_relaxation_and_polish_against_an_exact_qp_solver(seed):
    """Over the active rows only, the node's ProxQP iterate bounds the exact optimum (an
    active-set solver on the same rows) from below, and is near it when solved; the polish from
    the root's point, when it converges, is that optimum."""
    rng = np.random.default_rng(seed)
    prob = random_small(rng, int(rng.integers(2, 6)), int(rng.integers(1, 5)), 3, 2, box=2.0, psd=False)
    tree = _tree(prob)
    empty = np.zeros(0, np.int64)
    root_l, root_u = tree._bounds(empty)
    root = tree.relax.solve(root_l, root_u, None, rows=tree._active(empty))
    fixed = _node(tree, rng)
    l, u = tree._bounds(fixed)
    rows = tree._active(fixed)
    ref = _exact(prob, rows, l, u)
    sub = tree.relax.solve(l, u, None, rows=rows)
    assert np.all(sub.z[np.setdiff1d(np.arange(prob.m), rows)] == 0.0)
    if math.isinf(ref):
        a = prob.A[rows] @ sub.x
        miss = max(np.max(l[rows] - a, initial=0.0), np.max(a - u[rows], initial=0.0))
        assert sub.status is not QPStatus.SOLVED or miss > 1e-7
        return
    # the Lagrangian bound of any iterate is valid; a solved one is also near the optimum
    bound = tree._bound(l, u, sub.x, sub.z[: prob.m])
    assert bound <= ref + 1e-9 * max(1.0, abs(ref))
    if sub.status is QPStatus.SOLVED:
        assert _close(prob.objective(sub.x), ref, 1e-4)
        assert _close(bound, ref, 1e-4)
    if root.status is QPStatus.SOLVED:
        pol = tree._polish_node(l, u, rows, (root.x, root.z))
        if pol is not None:
            assert _close(prob.objective(pol.x), ref, 1e-9), (prob.objective(pol.x), ref)
            pbound = tree._bound(l, u, pol.x, pol.z[: prob.m])
            assert pbound <= ref + 1e-9 * max(1.0, abs(ref))
            assert _close(pbound, ref, 1e-9)
