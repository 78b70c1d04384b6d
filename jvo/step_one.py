"""The first predicted step as an exact planar problem: feasibility and least penetration.

The first input ``u_0`` alone decides the first predicted state ``x_1 = A x̂_0 + B u_0``, so every
row of the first step is a half-plane in the plane of ``u_0`` (2-D for the double integrator):

    box:        lo ≤ u_0 ≤ hi
    always on:  cl ≤ C u_0 ≤ cu                    (the velocity bounds of step 1)
    groups:     for every group g some row r ∈ g:  a_r · u_0 ≥ b_r − t·w_r

The feasible set is a union over side choices of compact convex polygons. A non-empty one has a
vertex, and a vertex lies on two non-parallel boundary lines (box sides, always-on bounds, group
rows). Testing every pairwise intersection of those lines (and the box corners) is therefore an
*exact* emptiness test, up to the tolerance ``tol`` of each test: ``feasible_point`` either returns a
point that satisfies everything or proves that none exists. It is cheap: L lines give L(L−1)/2
candidates, each checked against every row in one vectorised product.

``least_penetration`` minimises the largest relaxation ``t ≥ 0`` for which the set is non-empty
(the worst penetration, weighted by ``w_r``: the idea of the third linear program of ORCA/RVO2),
by bisection on ``t`` with the exact test, so the answer is exact to ``t_tol``.

Everything here is numpy on small arrays; `jvo.fallback` builds the rows from an agent's problem.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["PlanarRows", "feasible_point", "least_penetration"]

_PARALLEL = 1e-12


@dataclasses.dataclass(frozen=True)
class PlanarRows:
    """The first step's constraints in the plane of ``u_0`` [m/s²].

    Attributes:
        a: (R, 2) grouped row normals.
        b: (R,) lower bounds (a_r · u ≥ b_r).
        ptr: (G+1,) CSR offsets of the groups into the rows (group g is rows ``ptr[g]:ptr[g+1]``).
        C: (K, 2) always-on rows (K may be 0).
        cl, cu: (K,) their bounds cl ≤ C u ≤ cu (infinite bounds mean none).
        lo, hi: (2,) the input box.
    """

    a: np.ndarray
    b: np.ndarray
    ptr: np.ndarray
    C: np.ndarray
    cl: np.ndarray
    cu: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    def group_margin(self, points: np.ndarray, shift: np.ndarray | float = 0.0) -> np.ndarray:
        """(P, G) for each of the points (P, 2) [m/s²] and each group the best row's margin
        ``max_r (a_r·u − b_r + shift_r)``; shift: scalar or (R,) relaxation of the bounds."""
        if self.ptr.size <= 1:
            return np.zeros((points.shape[0], 0))
        m = points @ self.a.T - (self.b - shift)  # shape: (P, R)
        return np.maximum.reduceat(m, self.ptr[:-1], axis=1)

    def hard_margin(self, points: np.ndarray) -> np.ndarray:
        """(P,) the smallest margin of the box and always-on rows at each point (≥ 0: all hold)."""
        box = np.minimum(points - self.lo, self.hi - points).min(axis=1)
        if self.C.shape[0] == 0:
            return box
        c = points @ self.C.T
        with np.errstate(invalid="ignore"):
            rows = np.minimum(
                np.where(np.isfinite(self.cl), c - self.cl, np.inf),
                np.where(np.isfinite(self.cu), self.cu - c, np.inf),
            )
        return np.minimum(box, rows.min(axis=1))

    def _lines(self, shift) -> tuple[np.ndarray, np.ndarray]:
        """Every boundary line ``n · u = d``: the box sides, finite always-on bounds, group rows."""
        eye = np.eye(2)
        normals = [eye, eye]
        offsets = [self.lo, self.hi]
        for bound in (self.cl, self.cu):
            finite = np.isfinite(bound)
            normals.append(self.C[finite])
            offsets.append(bound[finite])
        normals.append(self.a)
        offsets.append(self.b - shift)
        return np.concatenate(normals), np.concatenate(offsets)

    def candidates(self, shift=0.0) -> np.ndarray:
        """(P, 2) every intersection of two non-parallel boundary lines (the vertex candidates)."""
        n, d = self._lines(np.broadcast_to(shift, self.b.shape))
        i, j = np.triu_indices(n.shape[0], k=1)
        det = n[i, 0] * n[j, 1] - n[i, 1] * n[j, 0]
        ok = np.abs(det) > _PARALLEL * np.linalg.norm(n[i], axis=1) * np.linalg.norm(n[j], axis=1)
        i, j, det = i[ok], j[ok], det[ok]
        x = (d[i] * n[j, 1] - d[j] * n[i, 1]) / det
        y = (n[i, 0] * d[j] - n[j, 0] * d[i]) / det
        return np.stack([x, y], axis=1)


def feasible_point(
    rows: PlanarRows, shift: np.ndarray | float = 0.0, tol: float = 1e-9, hints: np.ndarray | None = None
) -> np.ndarray | None:
    """A point of the first-step set with the group rows relaxed by ``shift``, or None (exact).

    Args:
        rows: the planar constraints.
        shift: scalar or (R,) relaxation of each group row's bound (``a_r·u ≥ b_r − shift_r``).
        tol: a row holds when violated by at most this.
        hints: optional (H, 2) points tried first (e.g. the previous plan's input, zero): a hit
            skips the enumeration.

    Returns:
        (2,) a feasible ``u_0``, or None when no point of the box satisfies the rows (a proof, up
        to ``tol``, that every plan violates the first step).
    """
    shift = np.broadcast_to(np.asarray(shift, dtype=np.float64), rows.b.shape)
    sets = [] if hints is None else [lambda: np.atleast_2d(hints)]
    sets.append(lambda: rows.candidates(shift))  # enumerated only when no hint holds
    for make in sets:
        pts = make()
        if pts.size == 0:
            continue
        good = rows.hard_margin(pts) >= -tol
        if rows.ptr.size > 1:
            good &= rows.group_margin(pts, shift).min(axis=1, initial=np.inf) >= -tol
        hit = np.flatnonzero(good)
        if hit.size:
            return np.clip(pts[hit[0]], rows.lo, rows.hi)
    return None


def least_penetration(
    rows: PlanarRows,
    weights: np.ndarray | float = 1.0,
    base_shift=0.0,
    t_tol: float = 1e-6,
    tol: float = 1e-9,
) -> tuple[float, np.ndarray]:
    """The smallest ``t ≥ 0`` for which the set with bounds ``b_r − base_r − t·w_r`` is non-empty.

    Minimises the worst weighted penetration ``max_g min_{r∈g} (b_r − base_r − a_r·u)/w_r`` over
    the box and the always-on rows: rows with ``w_r = 0`` are not relaxed (they must hold with
    ``base_shift``, which the caller has made satisfiable).

    Args:
        rows: the planar constraints.
        weights: scalar or (R,) weight w_r ≥ 0 of each group row's penetration.
        base_shift: scalar or (R,) relaxation base_r applied to every group row first.
        t_tol: the accuracy of t (the bisection's stopping width).
        tol: a row holds when violated by at most this (`feasible_point`).

    Returns:
        (t, u): t to within ``t_tol`` (the set at t is non-empty; at ``t − t_tol`` it is empty unless
        t = 0), and a point u of the set at t.

    Raises:
        ValueError: the rows with zero weight, the box and the always-on rows cannot hold
            together.
    """
    w = np.broadcast_to(np.asarray(weights, dtype=np.float64), rows.b.shape)
    base = np.broadcast_to(np.asarray(base_shift, dtype=np.float64), rows.b.shape)
    u = feasible_point(rows, base, tol)
    if u is not None:
        return 0.0, u
    # An upper bound: the weighted penetration of a point that meets the hard rows and the rows
    # of zero weight (those with positive weight relaxed out of the way).
    p = feasible_point(rows, base + 1e12 * (w > 0), tol, hints=0.5 * (rows.lo + rows.hi))
    if p is None:
        raise ValueError(
            "the box, the always-on rows and the rows of zero weight cannot hold together at the first step"
        )
    viol = rows.b - base - rows.a @ p  # shape: (R,)
    with np.errstate(divide="ignore", invalid="ignore"):
        need = np.where(w > 0, viol / w, np.where(viol <= tol, 0.0, np.inf))
    hi = float(np.max(np.minimum.reduceat(need, rows.ptr[:-1]))) if rows.ptr.size > 1 else 0.0
    hi = max(hi, 0.0) + t_tol
    best = feasible_point(rows, base + hi * w, tol, hints=p)
    if best is None:  # round-off at the upper bound: widen once
        hi = 2.0 * hi + 1e-3
        best = feasible_point(rows, base + hi * w, tol, hints=p)
        if best is None:
            raise ValueError("least_penetration: no point found at the upper bound")
    lo = 0.0
    while hi - lo > t_tol:
        mid = 0.5 * (lo + hi)
        pt = feasible_point(rows, base + mid * w, tol, hints=best)
        if pt is None:
            lo = mid
        else:
            hi, best = mid, pt
    return hi, best
