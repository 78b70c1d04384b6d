"""Static convex polygon obstacles: validation, clearance rows and signed distance (SPEC §4).

A convex polygon with counter-clockwise vertices ``v_0 … v_{m-1}`` has, for edge ``n`` from
``v_n`` to ``v_{n+1}``, the unit outward normal ``a_n = R(-π/2) (v_{n+1} − v_n)/‖·‖`` and offset
``c_n = a_nᵀ v_n``: the polygon is ``{p : a_nᵀ p ≤ c_n for all n}``, and a disc of radius ``r``
centred at ``p`` is clear of it when ``a_nᵀ p ≥ c_n + r`` for *some* edge ``n``.

Edge rows alone cut the rounded corners of the Minkowski sum (polygon ⊕ disc) square: at a vertex
with exterior angle ``θ`` (the angle between its two edges' outward normals, ``0 < θ < π``) a disc
whose centre lies up to ``r / cos(θ/2)`` from the vertex is clear yet satisfies no edge row (the
band grows without bound as ``θ → π``). So every polygon also gets one **corner row** per vertex:

    ``b_vᵀ p ≥ d_v + r``,  ``b_v = (a_{v-1} + a_v) / ‖a_{v-1} + a_v‖``,  ``d_v = b_vᵀ v``,

``a_{v-1}, a_v`` the normals of the two edges meeting at ``v`` (``‖a_{v-1} + a_v‖ = 2 cos(θ/2) > 0``
for a strictly convex polygon).

*Soundness.* ``b_v`` lies in the normal cone of the vertex: for every ``q`` in the polygon
``a_{v-1}ᵀ q ≤ a_{v-1}ᵀ v`` and ``a_vᵀ q ≤ a_vᵀ v`` (``v`` lies on both edges), so, adding and
dividing by the positive norm, ``b_vᵀ q ≤ b_vᵀ v = d_v``: ``v`` maximises ``b_vᵀ q`` over the polygon.
If ``b_vᵀ p ≥ d_v + r`` then for every ``q`` in the polygon ``‖p − q‖ ≥ b_vᵀ (p − q) ≥ r``
(Cauchy–Schwarz, ``‖b_v‖ = 1``): the disc is clear. The edge rows are the same argument with
``b = a_n`` (every point of edge ``n`` maximises ``a_nᵀ q``). Each row is a supporting half-plane
pushed out by ``r``, so the union of the rows is still a subset of the true clearance set.

*Uncovered band.* Let ``p`` be a disc centre that is clear (signed distance ``s ≥ r``) but satisfies
no row, and ``q`` its nearest polygon point. If ``q`` is inside edge ``n`` then ``s = a_nᵀ p − c_n
< r``, a contradiction; so ``q`` is a vertex ``v`` with exterior angle ``θ`` and ``p = v + s u``
with ``u`` in its normal cone, at angle ``ψ`` from ``b_v`` (``|ψ| ≤ θ/2``). The corner row fails:
``s cos ψ < r``; the edge row on ``u``'s side fails: ``s cos(θ/2 − |ψ|) < r``. The larger cosine
is smallest at ``|ψ| = θ/4``, hence

    ``s < r / cos(θ/4) ≤ r / cos(θ_max/4) < √2 r``    (``θ_max`` the largest exterior angle),

against ``r / cos(θ/2)`` for edge rows alone. The bound is exact: it is the distance from ``v``
of the point ``v + r a_n + r tan(θ/4) t = v + r b_v + r tan(θ/4) w`` where the corner line meets
the line of edge ``n ∈ {v-1, v}`` (``t`` the unit direction of edge ``n`` pointing out past ``v``,
``w ⊥ b_v`` the unit direction of the corner line towards ``a_n``), the supremum of the band
whenever no third row covers that point (e.g. edges longer than ``r (tan(θ/4) + tan(θ'/4))``,
``θ'`` the exterior angle at the edge's other end).
`row_clearance` tells whether a point satisfies some row; the scenario loader rejects starts and
goals that are clear but in the band (the planner's polygon group could never accept them).

*Rows per polygon and risk.* `halfplanes` returns the ``m`` edge rows then the ``m`` corner rows;
`pack` pads several polygons to one fixed shape with the edge rows in the first half of the row
axis and the corner rows in the second, so `jvo.problem` counts the edges ``m_o`` as the valid rows
of the first half. The planner's group per (polygon, step) is the disjunction of all ``2 m_o``
rows, each tightened with ``ε_on = ε_i / (m_o · |obstacles|)`` as SPEC §4 allocates over the
*edges*. This stays sound with the doubled rows: the disc meets polygon ``o`` only if every row of
its group fails, in particular the row the plan chose, whose violation probability is at most
``ε_on``; so any per-row share ``≤ ε_i / |obstacles|`` bounds the collision probability with ``o`` by
that share, and Boole over the obstacles gives ``≤ ε_i`` per step (the division by ``m_o`` is the
SPEC's extra conservatism, kept; it is not a sum over the rows of the group).

Non-convex obstacles are given as a list of convex parts; each part is an obstacle of its own
(its own disjunction and its own share of the risk ``ε_i``).
"""

from __future__ import annotations

import numpy as np

from ._errors import ScenarioError

__all__ = [
    "band_limit",
    "check_polygon",
    "halfplanes",
    "inflated_outline",
    "pack",
    "row_clearance",
    "signed_distance",
]

_MIN_EDGE = 1e-9  # [m] shortest edge accepted
_CONVEX_TOL = 1e-12  # relative tolerance of the turn test (collinear vertices are rejected)


def check_polygon(vertices, name: str = "obstacle") -> np.ndarray:
    """Validate a convex polygon and return its vertices as a read-only (m, 2) float64 array.

    Args:
        vertices: (m, 2) [m] vertex coordinates, counter-clockwise, m >= 3.
        name: how error messages refer to the polygon (e.g. ``"obstacles[2]"``).

    Raises:
        ScenarioError: not an (m, 2) finite array with m >= 3, a degenerate (zero-length) edge,
            clockwise order, collinear consecutive edges, or a non-convex polygon (give non-convex
            obstacles as a list of convex parts).
    """
    v = np.array(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise ScenarioError(f"{name} must be an (m, 2) vertex array with m >= 3, got shape {v.shape}.")
    if not np.all(np.isfinite(v)):
        raise ScenarioError(f"{name} has NaN or inf vertices: {v.tolist()}.")
    e = np.roll(v, -1, axis=0) - v
    length = np.linalg.norm(e, axis=1)
    if np.any(length < _MIN_EDGE):
        n = int(np.argmin(length))
        raise ScenarioError(
            f"{name} has a degenerate edge {n} (vertices {n} and {(n + 1) % len(v)} coincide)."
        )
    area2 = float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))
    if area2 < 0.0:
        raise ScenarioError(
            f"{name} is clockwise (signed area {area2 / 2:.3g} m²); list its vertices counter-clockwise."
        )
    cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
    scale = length * np.roll(length, -1)
    if np.any(cross <= _CONVEX_TOL * scale):
        n = int(np.argmin(cross / scale))
        kind = "collinear edges" if abs(cross[n]) <= _CONVEX_TOL * scale[n] else "a reflex vertex"
        raise ScenarioError(
            f"{name} is not strictly convex ({kind} at vertex {(n + 1) % len(v)}); split a non-convex "
            "obstacle into a list of convex parts and drop collinear vertices."
        )
    # Simple polygon check: a convex turn everywhere and a total turn of 2π (not a star).
    turn = np.sum(np.arctan2(cross, np.sum(e * np.roll(e, -1, axis=0), axis=1)))
    if not np.isclose(turn, 2.0 * np.pi, atol=1e-6):
        raise ScenarioError(f"{name} winds {turn / (2 * np.pi):.2f} times; it is not a simple polygon.")
    v.setflags(write=False)
    return v


def halfplanes(vertices, corners: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Clearance rows of a CCW convex polygon: unit normals and offsets [m].

    A disc of radius ``r`` at ``p`` is clear of the polygon if ``normals[k] @ p ≥ offsets[k] + r``
    for some row ``k`` (see the module docstring for the proof).

    Args:
        vertices: (m, 2) float64 [m] CCW strictly convex polygon (`check_polygon`).
        corners: also return the corner rows (default). False gives the edge rows only (the
            square-cut condition; the polygon itself is ``{p : normals @ p ≤ offsets}``).

    Returns:
        normals: (2m, 2) float64 unit normals with corners — rows ``0 … m-1`` the edges (edge
            ``n`` from ``v_n`` to ``v_{n+1}``), rows ``m … 2m-1`` the corners (row ``m + v`` at
            vertex ``v``, between edges ``v-1`` and ``v``) — or (m, 2) without.
        offsets: (2m,) or (m,) float64 [m].
    """
    v = np.asarray(vertices, dtype=np.float64)
    e = np.roll(v, -1, axis=0) - v
    a = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1, keepdims=True)
    c = np.sum(a * v, axis=1)
    if not corners:
        return a, c
    bis = np.roll(a, 1, axis=0) + a  # a_{v-1} + a_v, norm 2 cos(θ_v/2) > 0 (strictly convex)
    b = bis / np.linalg.norm(bis, axis=1, keepdims=True)
    return np.concatenate([a, b]), np.concatenate([c, np.sum(b * v, axis=1)])


def row_clearance(points, vertices, radii, corners: bool = True) -> np.ndarray:
    """Best row margin ``max_k (normals[k] @ p − offsets[k] − r)`` [m] of discs at ``points``.

    ``≥ 0`` exactly when the disc satisfies some clearance row of the polygon (`halfplanes`), i.e.
    when an agent at rest there satisfies its (untightened) polygon group; ``≥ 0`` implies
    ``signed_distance ≥ r``, and the converse fails only in the band ``r ≤ s < r / cos(θ/4)``.

    Args:
        points: (..., 2) float64 [m] disc centres.
        vertices: (m, 2) float64 [m] CCW convex polygon.
        radii: float64 [m] disc radii, broadcastable to ``points.shape[:-1]``.
        corners: include the corner rows (default).

    Returns:
        (...) float64 [m] the best margins.
    """
    a, c = halfplanes(vertices, corners=corners)
    p = np.asarray(points, dtype=np.float64)
    return (p @ a.T - c).max(axis=-1) - np.asarray(radii, dtype=np.float64)


def band_limit(vertices, radius, corners: bool = True) -> np.ndarray:
    """Per vertex, the bound [m] on the signed distance of clear points that satisfy no row.

    ``r / cos(θ_v/4)`` with corner rows (``r / cos(θ_v/2)`` with edge rows only), ``θ_v`` the
    exterior angle at vertex ``v``: a disc centre whose nearest polygon point is ``v`` and whose
    distance is at least this satisfies some row (module docstring); the bound is attained where
    a corner line meets an edge line unless a third row covers that point.

    Args:
        vertices: (m, 2) float64 [m] CCW convex polygon.
        radius: r [m].
        corners: as in `halfplanes`.

    Returns:
        (m,) float64 [m]; ``max`` of it bounds the band of the whole polygon (``< √2 r`` with
        corners).
    """
    a, _ = halfplanes(vertices, corners=False)
    cos_theta = np.clip(np.sum(np.roll(a, 1, axis=0) * a, axis=1), -1.0, 1.0)  # a_{v-1} · a_v
    cos_half = np.sqrt((1.0 + cos_theta) / 2.0)
    cos_div = np.sqrt((1.0 + cos_half) / 2.0) if corners else cos_half
    return np.asarray(radius, dtype=np.float64) / cos_div


def inflated_outline(vertices, radius: float, corners: bool = True) -> np.ndarray:
    """CCW vertices of the region a centre must avoid: ``{p : no row holds}`` (closure).

    With corners (default) the polygon grown by ``radius`` with its corners chamfered by the
    corner rows; without, the square-cut grown polygon (its edges pushed out by ``radius``).

    Args:
        vertices: (m, 2) float64 [m] CCW convex polygon.
        radius: [m] > 0.
        corners: chamfer the corners with the corner rows (default).

    Returns:
        (K, 2) float64 [m] CCW vertices, ``m ≤ K ≤ 2m``.
    """
    a, c = halfplanes(vertices, corners=False)
    a2, c2 = np.roll(a, -1, axis=0), np.roll(c, -1)
    # Pushing every edge of a convex polygon out keeps every edge: consecutive lines meet at the
    # grown polygon's vertices.
    poly = np.array(
        [np.linalg.solve(np.stack([a[k], a2[k]]), [c[k] + radius, c2[k] + radius]) for k in range(len(a))]
    )
    if not corners:
        return poly
    m = len(a)
    b, d = halfplanes(vertices)
    for n, off in zip(b[m:], d[m:] + radius, strict=True):  # clip by each corner row's half-plane
        s = poly @ n - off  # > 0: beyond the corner line
        nxt = np.roll(poly, -1, axis=0)
        s_nxt = np.roll(s, -1)
        out = []
        for k in range(len(poly)):
            if s[k] <= 0.0:
                out.append(poly[k])
            if (s[k] < 0.0 < s_nxt[k]) or (s_nxt[k] < 0.0 < s[k]):
                t = s[k] / (s[k] - s_nxt[k])
                out.append(poly[k] + t * (nxt[k] - poly[k]))
        poly = np.array(out)
    return poly


def pack(obstacles, corners: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pad the clearance rows of several polygons into fixed-shape arrays for the batched step.

    Layout (with or without corners): polygon ``o``'s edge rows fill columns ``0 … m_o-1`` and its
    corner rows columns ``M … M+m_o-1``, ``M = max m_o``; every other column is padding. So the
    first half of the row axis holds exactly the edges, which `jvo.problem` counts for the risk
    allocation ``ε_on = ε_i / (m_o · |obstacles|)`` (see the module docstring).

    Args:
        obstacles: sequence of O validated CCW convex polygons, (m_o, 2) float64 [m] each.
        corners: include the corner rows (default; the planner's groups). False leaves the
            corner columns as padding (the square-cut edge rows only).

    Returns:
        normals: (O, E, 2) float64 unit normals, E = 2·max m_o (padding rows are zero).
        offsets: (O, E) float64 [m] (padding 0).
        valid: (O, E) bool, False on padding rows.
    """
    O = len(obstacles)
    M = max((len(p) for p in obstacles), default=3)
    normals = np.zeros((O, 2 * M, 2))
    offsets = np.zeros((O, 2 * M))
    valid = np.zeros((O, 2 * M), dtype=bool)
    for o, poly in enumerate(obstacles):
        a, c = halfplanes(poly, corners=True)
        m = len(poly)
        cols = np.r_[0:m, M : M + m] if corners else np.arange(m)
        normals[o, cols], offsets[o, cols], valid[o, cols] = a[: cols.size], c[: cols.size], True
    return normals, offsets, valid


def signed_distance(points, vertices) -> np.ndarray:
    """Euclidean signed distance from points to a convex polygon (negative inside).

    Computed independently of the half-plane rows (nearest point on the boundary edges), so tests
    can check the rows against it.

    Args:
        points: (..., 2) float64 [m] the points.
        vertices: (m, 2) float64 [m] CCW convex polygon.

    Returns:
        (...) float64 [m] distance to the boundary, with a minus sign inside.
    """
    p = np.asarray(points, dtype=np.float64)[..., None, :]
    v = np.asarray(vertices, dtype=np.float64)
    w = np.roll(v, -1, axis=0)
    e = w - v
    t = np.clip(np.sum((p - v) * e, axis=-1) / np.sum(e * e, axis=-1), 0.0, 1.0)
    dist = np.linalg.norm(p - v - t[..., None] * e, axis=-1).min(axis=-1)
    cross = e[:, 0] * (p[..., 1] - v[:, 1]) - e[:, 1] * (p[..., 0] - v[:, 0])  # > 0: left of edge
    inside = np.all(cross > 0.0, axis=-1)
    return np.where(inside, -dist, dist)
