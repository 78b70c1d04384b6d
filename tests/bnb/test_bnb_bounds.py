"""`bnb.bounds`: Lagrangian bounds and Farkas proofs from arbitrary multipliers.

The functions take a fast path when every row bound is finite (the search's case); the
reference formulas below keep the "drop the multiplier of an infinite bound" rule of the module
docstring written out entry by entry, and both paths must agree with them, finite or not.
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bnb.bounds import dual_bound, proves_infeasible


def _reference_split(z, l, u):
    zz = np.zeros_like(z)
    h = 0.0
    for i, zi in enumerate(z):
        if zi > 0 and np.isfinite(u[i]):
            zz[i], h = zi, h + zi * u[i]
        elif zi < 0 and np.isfinite(l[i]):
            zz[i], h = zi, h + zi * l[i]
    return zz, h


def _reference_bound(P, q, A, l, u, lb, ub, lam, x, z):
    """min over the box of the separable minorant of the Lagrangian, entry by entry."""
    zz, h = _reference_split(z, l, u)
    xb = np.clip(x, lb, ub)
    c = q + A.T @ zz
    g = P @ xb + c
    value = 0.5 * xb @ P @ xb + c @ xb - h
    for j in range(x.size):
        lo, hi = lb[j] - xb[j], ub[j] - xb[j]
        if lam > 0:
            d = min(max(-g[j] / lam, lo), hi)
            value += g[j] * d + 0.5 * lam * d * d
        elif g[j] > 0:
            value += g[j] * lo
        elif g[j] < 0:
            value += g[j] * hi
    return value if np.isfinite(value) else -np.inf


def _reference_infeasible(A, l, u, lb, ub, z, rtol=1e-9):
    zz, h = _reference_split(z, l, u)
    c = A.T @ zz
    lo = sum(cj * (lb[j] if cj > 0 else ub[j]) for j, cj in enumerate(c) if cj != 0)
    if not np.isfinite(lo):
        return False
    scale = sum(abs(cj * (lb[j] if cj > 0 else ub[j])) for j, cj in enumerate(c) if cj != 0)
    scale += sum(abs(zz[i]) * (abs(l[i]) if np.isfinite(l[i]) else 0.0) for i in range(z.size))
    scale += sum(abs(zz[i]) * (abs(u[i]) if np.isfinite(u[i]) else 0.0) for i in range(z.size))
    return bool(lo - h > rtol * max(scale, 1e-300))


@st.composite
def _node(draw, infinite: bool):
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(1, 6)), int(rng.integers(1, 8))
    M = rng.normal(size=(n, n))
    P = M @ M.T + (rng.uniform(0, 1) if rng.uniform() < 0.7 else 0.0) * np.eye(n)
    A = rng.normal(size=(m, n))
    x0 = rng.normal(size=n)  # a point every constraint below holds at
    lb, ub = x0 - rng.uniform(0.1, 2, n), x0 + rng.uniform(0.1, 2, n)
    a = A @ x0
    l, u = a - rng.uniform(0, 2, m), a + rng.uniform(0, 2, m)
    if infinite:
        l[rng.uniform(size=m) < 0.4] = -np.inf
        u[rng.uniform(size=m) < 0.4] = np.inf
        lb[rng.uniform(size=n) < 0.2] = -np.inf
        ub[rng.uniform(size=n) < 0.2] = np.inf
    z = rng.normal(size=m) * rng.choice([0.0, 1.0, 100.0], size=m)
    lam = max(0.0, float(np.linalg.eigvalsh(P)[0]) - 1e-9)
    return P, rng.normal(size=n), A, l, u, lb, ub, lam, rng.normal(size=n) * 2, z, x0


@settings(max_examples=300, deadline=None)
@given(node=_node(infinite=False) | _node(infinite=True))
def test_the_bound_equals_the_reference_and_never_exceeds_a_feasible_value(node):
    P, q, A, l, u, lb, ub, lam, x, z, x0 = node
    got = dual_bound(P, q, A, l, u, lb, ub, lam, x, z)
    want = _reference_bound(P, q, A, l, u, lb, ub, lam, x, z)
    if np.isinf(want):
        assert got == want
    else:
        assert np.isclose(got, want, rtol=1e-10, atol=1e-10)
    # weak duality: below the objective at the feasible point x0
    assert got <= 0.5 * x0 @ P @ x0 + q @ x0 + 1e-9 * (1 + abs(got))


@settings(max_examples=300, deadline=None)
@given(node=_node(infinite=False) | _node(infinite=True))
def test_a_feasible_system_is_never_proved_infeasible(node):
    _, _, A, l, u, lb, ub, _, _, z, _ = node
    assert not proves_infeasible(A, l, u, lb, ub, z)
    assert not _reference_infeasible(A, l, u, lb, ub, z)


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), infinite=st.booleans())
def test_an_infeasible_pair_of_rows_is_proved_as_the_reference_proves_it(seed, infinite):
    """a·x ≥ 1 and a·x ≤ −1 (rows 0 and 1), among random feasible rows: the ray (−1, +1, 0, …)
    proves it; a random z proves it exactly when the entry-by-entry reference does."""
    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(1, 5)), int(rng.integers(2, 7))
    A = rng.normal(size=(m, n))
    A[1] = A[0]
    lb, ub = -rng.uniform(0.5, 3, n), rng.uniform(0.5, 3, n)
    a = A @ rng.uniform(lb, ub)
    l, u = a - 1.0, a + 1.0
    l[0], u[0] = 1.0, np.inf if infinite else 1e3
    l[1], u[1] = -np.inf if infinite else -1e3, -1.0
    if infinite:
        ub[rng.uniform(size=n) < 0.3] = np.inf
    ray = np.zeros(m)
    ray[0], ray[1] = -1.0, 1.0
    assert proves_infeasible(A, l, u, lb, ub, ray)
    z = rng.normal(size=m) * rng.choice([0.0, 1.0], size=m)
    assert proves_infeasible(A, l, u, lb, ub, z) == _reference_infeasible(A, l, u, lb, ub, z)
