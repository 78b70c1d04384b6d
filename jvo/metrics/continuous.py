"""Continuous-time clearances: closest approach of moving points, segment-to-polygon distance.

Between two samples every agent's centre moves on the straight segment joining them, all agents
over the same interval. These kernels give the exact minimum distances of that motion (SPEC §9),
vectorised over steps, agents and pairs.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._errors import ScenarioError

__all__ = [
    "PairDistances",
    "closest_approach",
    "obstacle_clearance",
    "pairwise_min_distance",
    "segment_polygon_clearance",
]


def _closest(d0: np.ndarray, d1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Min of ``||d0 + s (d1 - d0)||²`` over ``s in [0, 1]``: (..., 2) -> ((...) value, (...) s)."""
    e = d1 - d0
    ee = np.sum(e * e, axis=-1)
    de = np.sum(d0 * e, axis=-1)
    s = np.divide(-de, ee, out=np.zeros_like(ee), where=ee > 0.0)
    s = np.clip(s, 0.0, 1.0)
    d = d0 + s[..., None] * e
    return np.sum(d * d, axis=-1), s


def closest_approach(p0, p1, q0, q1) -> np.ndarray:
    """Minimum distance between two points moving linearly over the same interval.

    Args:
        p0: (..., 2) [m] first point at the start of the interval.
        p1: (..., 2) [m] first point at its end.
        q0: (..., 2) [m] second point at the start; all four broadcast together.
        q1: (..., 2) [m] second point at the end.

    Returns:
        (...) float64 [m]: ``min_{s in [0,1]} ||(p0 + s(p1-p0)) - (q0 + s(q1-q0))||``.
    """
    p0, p1, q0, q1 = (np.asarray(a, dtype=np.float64) for a in (p0, p1, q0, q1))
    return np.sqrt(_closest(p0 - q0, p1 - q1)[0])


@dataclasses.dataclass(frozen=True)
class PairDistances:
    """Minimum centre-to-centre distances of every pair over a run (continuous check).

    Attributes:
        distance: smallest distance over all pairs and times [m]; inf with fewer than 2 agents.
        pair: ``(i, j)`` with ``i < j`` where it happens, or None.
        time: when it happens [s] (inside a step, from the linear motion).
        per_pair: (n, n) float64 symmetric minimum distance per pair [m], inf on the diagonal.
        gap: smallest ``distance - r_i - r_j`` [m] (negative: the discs overlapped).
        gap_pair: the pair of ``gap``, or None.
        gap_time: when it happens [s].
        gaps: (n, n) float64 per-pair minimum gap [m], inf on the diagonal.
    """

    distance: float
    pair: tuple[int, int] | None
    time: float
    per_pair: np.ndarray
    gap: float
    gap_pair: tuple[int, int] | None
    gap_time: float
    gaps: np.ndarray

    @property
    def collisions(self) -> int:
        """Number of pairs whose discs overlapped at some instant."""
        return int(np.sum(np.triu(self.gaps < 0.0, 1)))


def _segments(states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end positions of every step: (T+1, n, 4) -> two (max(T,1), n, 2) arrays."""
    pos = states[..., :2]
    if pos.shape[0] == 1:
        return pos, pos
    return pos[:-1], pos[1:]


def pairwise_min_distance(states, radii, tau: float = 1.0) -> PairDistances:
    """Minimum distances of all agent pairs on the straight-line motion between samples.

    Args:
        states: (T+1, n, >=2) float64 [m, ...] sampled states; columns 0, 1 are the position.
        radii: (n,) float64 [m] disc radii.
        tau: sampling time [s], for the reported times (1.0 gives them in steps).

    Returns:
        A `PairDistances`. Vectorised over steps and pairs (T = 500, n = 50 in well under a second).
    """
    states = np.asarray(states, dtype=np.float64)
    radii = np.asarray(radii, dtype=np.float64)
    n = states.shape[1]
    ii, jj = np.triu_indices(n, 1)
    per_pair = np.full((n, n), np.inf)
    gaps = np.full((n, n), np.inf)
    if ii.size == 0:
        return PairDistances(math.inf, None, math.nan, per_pair, math.inf, None, math.nan, gaps)
    a, b = _segments(states)
    dist2, s = _closest(a[:, ii] - a[:, jj], b[:, ii] - b[:, jj])  # shape: (T, P)
    k = np.argmin(dist2, axis=0)  # shape: (P,)
    cols = np.arange(ii.size)
    dmin = np.sqrt(dist2[k, cols])
    tmin = (k + s[k, cols]) * tau if states.shape[0] > 1 else np.zeros(ii.size)
    gmin = dmin - radii[ii] - radii[jj]
    per_pair[ii, jj] = per_pair[jj, ii] = dmin
    gaps[ii, jj] = gaps[jj, ii] = gmin
    p, g = int(np.argmin(dmin)), int(np.argmin(gmin))
    return PairDistances(
        distance=float(dmin[p]),
        pair=(int(ii[p]), int(jj[p])),
        time=float(tmin[p]),
        per_pair=per_pair,
        gap=float(gmin[g]),
        gap_pair=(int(ii[g]), int(jj[g])),
        gap_time=float(tmin[g]),
        gaps=gaps,
    )


def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` to segments ``[a, b]``; (..., 2) broadcast -> (...)."""
    e = b - a
    ee = np.sum(e * e, axis=-1)
    t = np.divide(
        np.sum((p - a) * e, axis=-1), ee, out=np.zeros(np.broadcast(ee, p[..., 0]).shape), where=ee > 0.0
    )
    return np.linalg.norm(p - a - np.clip(t, 0.0, 1.0)[..., None] * e, axis=-1)


def _edges(poly) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CCW vertices (m, 2), unit outward normals (m, 2) and offsets (m,) of a convex polygon."""
    v = np.asarray(poly, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3 or not np.all(np.isfinite(v)):
        raise ScenarioError(f"an obstacle must be a finite (m, 2) vertex array with m >= 3, got {v.shape}.")
    w = np.roll(v, -1, axis=0)
    if np.sum(v[:, 0] * w[:, 1] - w[:, 0] * v[:, 1]) < 0.0:  # clockwise: reverse
        v = v[::-1]
        w = np.roll(v, -1, axis=0)
    keep = np.linalg.norm(w - v, axis=1) > 1e-12  # drop repeated vertices
    v, w = v[keep], w[keep]
    e = w - v
    normals = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1, keepdims=True)
    return v, normals, np.sum(normals * v, axis=1)


def segment_polygon_clearance(a, b, poly) -> np.ndarray:
    """Signed distance from segments to a convex polygon: ``min_{s in [0,1]} sd(a + s (b - a))``.

    ``sd`` is the polygon's signed distance: the Euclidean distance outside, minus the distance to
    the boundary inside (``max_n a_nᵀp - b_n`` there, for unit outward normals ``a_n``).

    Args:
        a: (..., 2) float64 [m] segment starts (broadcast with ``b``).
        b: (..., 2) float64 [m] segment ends.
        poly: (m, 2) float64 [m] vertices of a convex polygon, CCW (clockwise is accepted).

    Returns:
        (...) float64 [m]; <= 0 exactly when the segment touches or enters the polygon.
    """
    a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    shape = a.shape[:-1]
    a, b = a.reshape(-1, 2), b.reshape(-1, 2)
    v, normals, offsets = _edges(poly)
    w = np.roll(v, -1, axis=0)
    # Disjoint case: distance between the segment and the nearest edge (segment-segment distance of
    # non-crossing segments = min of the four endpoint-to-segment distances).
    dist = np.minimum.reduce(
        [
            _point_segment(a[:, None], v[None], w[None]).min(axis=1),
            _point_segment(b[:, None], v[None], w[None]).min(axis=1),
            _point_segment(v[None], a[:, None], b[:, None]).min(axis=1),
        ]
    )  # shape: (K,)
    # Touching case: h(s) = max_n alpha_n + beta_n s is convex piecewise linear; its minimum over
    # [0, 1] lies at an end or where two lines cross. Only segments whose box meets the polygon's.
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    near = np.flatnonzero(np.all((lo <= v.max(axis=0)) & (hi >= v.min(axis=0)), axis=1))
    pen = np.full(a.shape[0], np.inf)
    iu, ju = np.triu_indices(v.shape[0], 1)
    chunk = max(1, 2**21 // ((iu.size + 2) * v.shape[0]))  # bounds the (k, c, m) block below
    for start in range(0, near.size, chunk):
        idx = near[start : start + chunk]
        alpha = a[idx] @ normals.T - offsets  # shape: (k, m)
        beta = (b[idx] - a[idx]) @ normals.T  # shape: (k, m)
        den = beta[:, iu] - beta[:, ju]
        cross = np.divide(
            alpha[:, ju] - alpha[:, iu], den, out=np.zeros_like(den), where=np.abs(den) > 1e-300
        )
        ends = np.broadcast_to([0.0, 1.0], (idx.size, 2))
        s = np.clip(np.concatenate([ends, cross], axis=1), 0.0, 1.0)  # shape: (k, c)
        h = np.max(alpha[:, None, :] + s[:, :, None] * beta[:, None, :], axis=2)  # shape: (k, c)
        pen[idx] = h.min(axis=1)
    return np.where(pen <= 0.0, pen, dist).reshape(shape)


def obstacle_clearance(states, radii, obstacles) -> np.ndarray:
    """Per agent and obstacle: min over steps of (signed distance from the centre's segment) - r_i.

    Args:
        states: (T+1, n, >=2) float64 [m] sampled states.
        radii: (n,) float64 [m].
        obstacles: sequence of (m_o, 2) convex polygons [m] (CCW; CW is accepted).

    Returns:
        (n, n_obstacles) float64 [m]; negative where the disc intersected the polygon.
    """
    states = np.asarray(states, dtype=np.float64)
    radii = np.asarray(radii, dtype=np.float64)
    a, b = _segments(states)
    out = np.empty((states.shape[1], len(obstacles)))
    for o, poly in enumerate(obstacles):  # few obstacles; each call is vectorised over (T, n)
        out[:, o] = segment_polygon_clearance(a, b, poly).min(axis=0) - radii
    return out
