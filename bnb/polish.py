"""Active-set polishing: the exact solution of a QP from an approximate one.

Given an approximate primal-dual point of  min ½xᵀPx + qᵀx  s.t.  L ≤ G x ≤ U  (G = [A; I], the box
as rows), guess the active set from the multipliers and from the violated rows, solve the equality
constrained KKT system

    [P  G_Sᵀ] [x]   [−q ]
    [G_S  0 ] [ν] = [b_S]     (b_S = U_S on upper-active rows, L_S on lower-active ones)

and accept if x is feasible and the multipliers have the right signs; otherwise add the most
violated row / drop the wrong-signed multiplier and repeat a few times (a small primal-dual
active-set loop).
Accepted points are exact to round-off, so leaf objectives are accurate to ~1e-12 relative.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Polished:
    """x (n,) and multipliers z (m + n,) in ProxQP's convention (positive on upper bounds)."""

    x: np.ndarray
    z: np.ndarray
    rounds: int


def polish(
    P,
    q,
    G,
    L,
    U,
    z0: np.ndarray,
    x0: np.ndarray,
    *,
    tol: float = 1e-9,
    max_rounds: int = 8,
    singular: bool = True,
) -> Polished | None:
    """Polish (x0, z0) for the QP above. P (n, n), q (n,), G (k, n), L, U (k,), z0 (k,), x0 (n,).
    None on failure; tol: the largest row violation accepted; max_rounds: active-set rounds.

    With `singular` (the default) a singular KKT system is solved by least squares (slow on
    large systems); without it the polish gives up on it.
    """
    n = P.shape[0]
    k = G.shape[0]
    gx = G @ x0
    scale = 1.0 + np.abs(np.where(np.isfinite(U), U, 0.0))
    scale += np.abs(np.where(np.isfinite(L), L, 0.0))
    zmax = max(1.0, float(np.abs(z0).max(initial=0.0)))
    upper = (z0 > 1e-10 * zmax) | (gx > U - 1e-9 * scale)
    lower = ((z0 < -1e-10 * zmax) | (gx < L + 1e-9 * scale)) & ~upper
    upper &= np.isfinite(U)
    lower &= np.isfinite(L)
    for rounds in range(1, max_rounds + 1):
        act = np.flatnonzero(upper | lower)
        Ga = G[act]
        b = np.where(upper[act], U[act], L[act])
        na = act.size
        K = np.zeros((n + na, n + na))
        K[:n, :n] = P
        K[:n, n:] = Ga.T
        K[n:, :n] = Ga
        rhs = np.concatenate([-q, b])
        limit = 1e-8 * (1.0 + np.abs(rhs).max())
        try:
            sol = np.linalg.solve(K, rhs)
        except np.linalg.LinAlgError:
            sol = None
        if sol is None or not np.isfinite(sol).all() or np.abs(K @ sol - rhs).max() > limit:
            if singular:
                sol = np.linalg.lstsq(K, rhs, rcond=None)[0] if sol is None else sol
            else:
                sol = None
        if sol is None or not np.isfinite(sol).all():
            return None
        x, nu = sol[:n], sol[n:]
        if np.abs(K @ sol - rhs).max() > limit:
            return None  # singular, inconsistent active set
        gx = G @ x
        viol = np.maximum(gx - U, L - gx) / scale
        # wrong sign: an upper-active row pulling (ν < 0) or a lower-active row pushing (ν > 0),
        # except on equality rows (L = U) where either sign is right
        eq = L[act] == U[act]
        sgn = np.where(upper[act], nu, -nu)
        numax = max(1.0, float(np.abs(nu).max(initial=0.0)))
        wrong = (sgn < -1e-9 * numax) & ~eq
        worst = int(np.argmax(viol)) if k else 0
        if (k == 0 or viol[worst] <= tol) and not wrong.any():
            z = np.zeros(k)
            z[act] = nu
            return Polished(x, z, rounds)
        if wrong.any():
            drop = act[wrong]
            upper[drop] = lower[drop] = False
        if k and viol[worst] > tol:
            bad = np.flatnonzero(viol > tol)
            up = gx[bad] > U[bad]
            upper[bad[up]] = True
            lower[bad[~up]] = True
    return None
