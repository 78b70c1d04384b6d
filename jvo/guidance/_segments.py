"""Exact distances and clearance tests between segments and convex polygons (numpy).

The geometry of `jvo.guidance`: polygons packed into padded arrays (`pack`), the exact
segment-to-polygon distance (`segment_distance`) and the batched test of whether segments keep
a distance from every polygon (`clear`), with the cheap exact filters in front of the kernel.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["Packed", "clear", "pack", "segment_distance", "within_reach"]

_CHUNK = 2**18  # (segment, polygon) pairs per block of the exact distance kernel


@dataclasses.dataclass(frozen=True)
class Packed:
    """Convex polygons padded to E edges, by components (the padding repeats the closing edge).

    Attributes:
        sx: (O, E) float64 [m] edge start x.
        sy: (O, E) float64 [m] edge start y.
        dx: (O, E) float64 [m] edge vector x.
        dy: (O, E) float64 [m] edge vector y.
        inv: (O, E) float64 [1/m²] ``1 / ‖d‖²`` (0 for a zero edge).
        nx: (O, E) float64 unit outward normal x.
        ny: (O, E) float64 unit outward normal y.
        c: (O, E) float64 [m] edge offsets ``n · s``.
        centre: (O, 2) float64 [m] bounding-circle centres.
        reach: (O,) float64 [m] bounding-circle radii.
    """

    sx: np.ndarray
    sy: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    inv: np.ndarray
    nx: np.ndarray
    ny: np.ndarray
    c: np.ndarray
    centre: np.ndarray
    reach: np.ndarray


def pack(polygons) -> Packed:
    """The polygons as a `Packed` set of padded edge arrays.

    Args:
        polygons: sequence of O (m_o, 2) float64 CCW convex polygons [m] (checked by the caller).

    Returns:
        `Packed` with E = the largest m_o (3 when there are no polygons).
    """
    O = len(polygons)
    E = max((len(p) for p in polygons), default=3)
    s = np.zeros((O, E, 2))
    d = np.zeros((O, E, 2))
    for o, v in enumerate(polygons):
        m = len(v)
        e = np.roll(v, -1, axis=0) - v
        s[o, :m], s[o, m:] = v, v[-1]
        d[o, :m], d[o, m:] = e, e[-1]
    ee = np.sum(d * d, axis=-1)
    inv = np.divide(1.0, ee, out=np.zeros_like(ee), where=ee > 0.0)
    n = np.stack([d[..., 1], -d[..., 0]], axis=-1) * np.sqrt(inv)[..., None]
    centre = 0.5 * (s.min(axis=1) + s.max(axis=1)) if O else np.zeros((0, 2))
    reach = np.linalg.norm(s - centre[:, None], axis=-1).max(axis=1) if O else np.zeros(0)
    return Packed(
        s[..., 0],
        s[..., 1],
        d[..., 0],
        d[..., 1],
        inv,
        n[..., 0],
        n[..., 1],
        np.sum(n * s, axis=-1),
        centre,
        reach,
    )


def _sq_point_segment(px, py, ax, ay, dx, dy, inv):
    """Squared distance from points ``p`` to segments ``a + t d``, t in [0, 1]; broadcast."""
    ux, uy = px - ax, py - ay
    t = np.clip((ux * dx + uy * dy) * inv, 0.0, 1.0)
    ux -= t * dx
    uy -= t * dy
    return ux * ux + uy * uy


def _pair_sq_distance(a, b, P: Packed, o) -> np.ndarray:
    """Exact squared distance between segments and convex polygons, pair by pair; 0 when they meet.

    Disjoint: the minimum of the endpoint-to-edge and vertex-to-segment distances. Meeting: no
    separating axis among the polygon's edge normals and the segment's normal.

    Args:
        a: (K, 2) float64 [m] segment starts.
        b: (K, 2) float64 [m] segment ends.
        P: the packed polygons.
        o: (K,) int polygon of each pair.

    Returns:
        (K,) float64 [m²].
    """
    sx, sy, dx, dy, inv = (np.take(x, o, axis=0) for x in (P.sx, P.sy, P.dx, P.dy, P.inv))
    ax, ay, bx, by = a[:, :1], a[:, 1:], b[:, :1], b[:, 1:]  # shape: (K, 1)
    ex, ey = bx - ax, by - ay
    ee = ex * ex + ey * ey
    einv = np.divide(1.0, ee, out=np.zeros_like(ee), where=ee > np.finfo(float).tiny)  # else a point
    d2 = np.minimum(
        np.minimum(
            _sq_point_segment(ax, ay, sx, sy, dx, dy, inv), _sq_point_segment(bx, by, sx, sy, dx, dy, inv)
        ),
        _sq_point_segment(sx, sy, ax, ay, ex, ey, einv),
    ).min(axis=1)
    nx, ny, c = (np.take(x, o, axis=0) for x in (P.nx, P.ny, P.c))  # shape: (K, E)
    by_edge = np.any(np.minimum(nx * ax + ny * ay, nx * bx + ny * by) > c, axis=1)
    pv = ex * sy - ey * sx  # shape: (K, E), vertices on the segment's normal (-e_y, e_x)
    pm = (ex * ay - ey * ax)[:, 0]
    by_segment = (pm > pv.max(axis=1)) | (pm < pv.min(axis=1))
    return np.where(by_edge | by_segment, d2, 0.0)


def segment_distance(a, b, obstacles) -> np.ndarray:
    """Exact Euclidean distance from segments to convex polygons (0 when they touch or cross).

    Args:
        a: (S, 2) float64 [m] segment starts.
        b: (S, 2) float64 [m] segment ends (a point when ``a == b``).
        obstacles: sequence of O (m_o, 2) CCW convex polygons [m].

    Returns:
        (S, O) float64 [m], ``min_{s in [0,1]} dist(a + s (b − a), polygon)``.
    """
    a = np.atleast_2d(np.asarray(a, dtype=np.float64))
    b = np.atleast_2d(np.asarray(b, dtype=np.float64))
    P = pack([np.asarray(p, dtype=np.float64) for p in obstacles])
    S, O = a.shape[0], P.reach.shape[0]
    ss, oo = (x.ravel() for x in np.meshgrid(np.arange(S), np.arange(O), indexing="ij"))
    return np.sqrt(_pair_sq_distance(a[ss], b[ss], P, oo)).reshape(S, O)


def _meets(num, den) -> np.ndarray:
    """Cyrus–Beck: does ``a + t e``, t in [0, 1], meet ``{p : n_k · p <= c_k for all k}``?

    Args:
        num: (K, E) float64 [m] ``c_k − n_k · a``.
        den: (K, E) float64 [m] ``n_k · e``.

    Returns:
        (K,) bool (touching counts).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / den  # ±inf or NaN where den == 0: masked out below
    enter = np.maximum(np.where(den < 0.0, t, -np.inf).max(axis=1), 0.0)
    leave = np.minimum(np.where(den > 0.0, t, np.inf).min(axis=1), 1.0)
    return (enter <= leave) & ~np.any((den == 0.0) & (num < 0.0), axis=1)


def within_reach(a, b, need, P: Packed) -> np.ndarray:
    """Whether each segment comes within ``need`` of each polygon's bounding circle.

    Args:
        a: (S, 2) float64 [m] segment starts.
        b: (S, 2) float64 [m] segment ends.
        need: (S,) float64 [m] the clearance each segment needs.
        P: the packed polygons (O of them).

    Returns:
        (S, O) bool (a cheap test: False means the pair is clear by more than ``need``).
    """
    ex, ey = b[:, :1] - a[:, :1], b[:, 1:] - a[:, 1:]  # shape: (S, 1)
    ee = ex * ex + ey * ey
    d2 = _sq_point_segment(
        P.centre[None, :, 0],
        P.centre[None, :, 1],
        a[:, :1],
        a[:, 1:],
        ex,
        ey,
        np.divide(1.0, ee, out=np.zeros_like(ee), where=ee > 0.0),
    )
    return d2 < (P.reach[None] + need[:, None]) ** 2


def clear(a, b, need, P: Packed) -> np.ndarray:
    """Whether each segment keeps a distance ``>= need`` from every polygon.

    Filters, each exact for what it decides: the segment clears the polygon's bounding circle
    by ``need`` (clear); every vertex is farther than ``need`` on one side of the segment's line
    (clear); the segment meets the polygon (Cyrus–Beck clipping: blocked); the remaining pairs
    go through `_pair_sq_distance`.

    Args:
        a: (S, 2) float64 [m] segment starts.
        b: (S, 2) float64 [m] segment ends.
        need: (S,) float64 [m] the clearance each segment needs (at least 1e-9: a segment that
            touches a polygon is never clear).
        P: the packed polygons.

    Returns:
        (S,) bool.
    """
    S = a.shape[0]
    ok = np.ones(S, dtype=bool)
    if S == 0 or P.reach.shape[0] == 0:
        return ok
    need = np.maximum(need, 1e-9)
    ex, ey = b[:, :1] - a[:, :1], b[:, 1:] - a[:, 1:]  # shape: (S, 1)
    ee = ex * ex + ey * ey
    ss, oo = np.nonzero(within_reach(a, b, need, P))  # shape: (K,) each
    for k in range(0, ss.size, _CHUNK):
        s, o = ss[k : k + _CHUNK], oo[k : k + _CHUNK]
        ax, ay, sx, sy = a[s, :1], a[s, 1:], ex[s], ey[s]  # shape: (k, 1)
        # the segment's line: every vertex farther than need on one side -> clear
        side = sx * (np.take(P.sy, o, axis=0) - ay) - sy * (np.take(P.sx, o, axis=0) - ax)
        reach = need[s, None] * np.sqrt(ee[s])  # shape: (k, 1)
        keep = np.flatnonzero(~(np.all(side > reach, axis=1) | np.all(side < -reach, axis=1)))
        s, o, ax, ay, sx, sy = s[keep], o[keep], ax[keep], ay[keep], sx[keep], sy[keep]
        nx, ny = np.take(P.nx, o, axis=0), np.take(P.ny, o, axis=0)  # shape: (k', E)
        inside = _meets(np.take(P.c, o, axis=0) - nx * ax - ny * ay, nx * sx + ny * sy)
        ok[s[inside]] = False
        s, o = s[~inside], o[~inside]
        d2 = _pair_sq_distance(a[s], b[s], P, o)
        ok[s[d2 < need[s] ** 2]] = False
    return ok
