"""Valid lower bounds and infeasibility proofs from (possibly inexact) multipliers.

For the node QP  min f(x) = ½xᵀPx + qᵀx  s.t.  l ≤ A x ≤ u,  lb ≤ x ≤ ub, and any row multipliers
z (m,) split as z = z⁺ − z⁻ (z⁺ kept only where u is finite, z⁻ only where l is finite), weak
duality gives for every feasible x

    f(x) ≥ φ(x) − h,   φ(x) = ½xᵀPx + (q + Aᵀz)ᵀx,   h = z⁺ᵀu − z⁻ᵀl.

φ is convex with Hessian P ⪰ λ I (λ = smallest eigenvalue), so around any x̄ in the box
φ(x) ≥ φ(x̄) + ∇φ(x̄)ᵀd + ½λ‖d‖², d = x − x̄, which is separable and minimised over the box in
closed form. The result is a lower bound whatever the accuracy of z and x̄; it is tight when they
are optimal. The same algebra along a ray (z → ∞) proves infeasibility (Farkas).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .factors import cholesky_factors


def _split(z: np.ndarray, l: np.ndarray, u: np.ndarray):
    """(z⁺ − z⁻, h(z), whether every bound is finite), with z⁺ kept only where u is finite and
    z⁻ only where l is. Call it inside ``np.errstate(invalid="ignore", over="ignore")``: an
    infinite bound makes the first try inf or nan, which is how it is detected."""
    zp = np.maximum(z, 0.0)
    zn = z - zp  # min(z, 0)
    h = float(zp @ u + zn @ l)
    if math.isfinite(h):  # every bound finite (an infinite one gives inf or nan): z as it is
        return z, h, True
    zp = np.where(np.isfinite(u), zp, 0.0)
    zn = np.where(np.isfinite(l), -zn, 0.0)
    h = zp @ np.where(zp > 0, u, 0.0) - zn @ np.where(zn > 0, l, 0.0)
    return zp - zn, h, False


def dual_bound(P, q, A, l, u, lb, ub, lam: float, x: np.ndarray, z: np.ndarray) -> float:
    """Lower bound on the node QP (module docstring) from x (n,) and row multipliers z (m,).

    P (n, n), q (n,), A (m, n), l, u (m,), lb, ub (n,), lam ≥ 0 a lower bound on P's eigenvalues.
    Returns -inf when the box is unbounded along a direction the bound cannot control.
    """
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        zz, h, _ = _split(z, l, u)
        xb = np.minimum(np.maximum(x, lb), ub)  # x clipped to the box
        Px = P @ xb
        c = q + A.T @ zz
        g = Px + c
        phi = 0.5 * (xb @ Px) + c @ xb
        if lam > 0.0:
            d = np.minimum(np.maximum(-g / lam, lb - xb), ub - xb)
            rest = g @ d + 0.5 * lam * (d @ d)
        else:
            d = np.where(g > 0, lb - xb, np.where(g < 0, ub - xb, 0.0))
            rest = np.where(g != 0, g * d, 0.0).sum()
    value = phi + rest - h
    return float(value) if np.isfinite(value) else -np.inf


def proves_infeasible(A, l, u, lb, ub, z: np.ndarray, rtol: float = 1e-9) -> bool:
    """Does the ray z (m,) prove {l ≤ A x ≤ u, lb ≤ x ≤ ub} empty?

    It does when min over the box of (Aᵀz)ᵀx exceeds h(z) = z⁺ᵀu − z⁻ᵀl (a Farkas certificate),
    by more than `rtol` times the size of the terms (to stay clear of round-off).
    """
    with np.errstate(invalid="ignore", over="ignore"):
        zz, h, finite = _split(z, l, u)
        c = A.T @ zz
        terms = np.maximum(c, 0.0) * lb + np.minimum(c, 0.0) * ub
        lo = float(terms.sum())
        if not math.isfinite(lo):  # an infinite end of the box where c is 0 (0·inf): skip it
            terms = np.where(c > 0, c * lb, np.where(c < 0, c * ub, 0.0))
            lo = float(terms.sum())
    if not math.isfinite(lo):
        return False
    az = np.abs(zz)
    if finite:
        bounds = az @ (np.abs(l) + np.abs(u))
    else:
        bounds = az @ np.where(np.isfinite(l), np.abs(l), 0.0) + az @ np.where(np.isfinite(u), np.abs(u), 0.0)
    scale = np.abs(terms).sum() + bounds
    return bool(lo - h > rtol * max(scale, 1e-300))


class ChildBounds:
    """Closed-form bounds for "parent plus one more row", used to rank and prune children unsolved.

    Needs P ≻ 0 (else `ok` is False and nothing is estimated). With G = [A; I] (the box as rows) and
    any multipliers z (m + n,) of the parent, the dual function is d(z) = −½cᵀP⁻¹c − h(z),
    c = q + Gᵀz, minimised at x₀ = −P⁻¹c. Adding a row a x ≥ b with multiplier μ ≥ 0 gives
    d(z) + μ(b − aᵀx₀) − ½μ²aᵀP⁻¹a, maximised at μ = δ⁺/w: the child's bound is
    d(z) + ½(δ⁺)²/w, δ = b − aᵀx₀, w = aᵀP⁻¹a (a x ≤ b likewise with δ = aᵀx₀ − b).
    Valid for any z (weak duality), tight when z is optimal and only the new row becomes active.
    """

    def __init__(self, P, A, lam_min: float, rows: np.ndarray):
        self.ok = lam_min > 1e-8 * max(1.0, float(np.abs(P).max()))
        if not self.ok:
            return
        try:
            self.chol, Li, self.Pinv = cholesky_factors(P)  # Li = L⁻¹, so P⁻¹ = L⁻ᵀL⁻¹
        except np.linalg.LinAlgError:
            self.ok = False
            return
        self._A = A
        Ar = A[rows]
        Y = Li @ Ar.T  # L⁻¹ aᵀ, so w = ‖L⁻¹ a‖²
        self.w = (Y * Y).sum(0)
        self.Ar = Ar

    @functools.cached_property
    def G(self) -> np.ndarray:
        """(m + n, n) [A; I], built when a bound is first asked for (a search settled at its
        root never needs it)."""
        return np.vstack([self._A, np.eye(self._A.shape[1])])

    def parent(self, q, l, u, lb, ub, z: np.ndarray):
        """(d(z), x₀ (n,)) for the parent with linear cost q (n,), row bounds l, u (m,), box
        lb, ub (n,) and multipliers z (m + n,)."""
        L, U = np.concatenate([l, lb]), np.concatenate([u, ub])
        with np.errstate(invalid="ignore", over="ignore"):
            zz, h, _ = _split(z, L, U)
        c = q + self.G.T @ zz
        x0 = -(self.Pinv @ c)
        return float(0.5 * (c @ x0) - h), x0

    def gain(self, a: np.ndarray, lo: np.ndarray, hi: np.ndarray, idx: np.ndarray | None = None):
        """(k,) bound increase of each child adding one row with lo ≤ a x ≤ hi (lo, hi (k,)).

        Args:
            a: (k,) the rows' values aᵀx₀ at the parent's unconstrained minimiser x₀ of `parent`
                (``Ar @ x0``, or its entries ``idx``).
            lo, hi: (k,) the child's bounds on each row.
            idx: (k,) indices into `rows` of the rows (None: all of them, in order).
        """
        delta = np.maximum(np.maximum(lo - a, a - hi), 0.0)
        return 0.5 * delta * delta / (self.w if idx is None else self.w[idx])
