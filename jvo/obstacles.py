"""Static convex polygon obstacles: validation, edge half-planes and signed distance (SPEC §4).

A convex polygon with counter-clockwise vertices ``v_0 … v_{m-1}`` has, for edge ``n`` from
``v_n`` to ``v_{n+1}``, the unit outward normal ``a_n = R(-π/2) (v_{n+1} − v_n)/‖·‖`` and offset
``c_n = a_nᵀ v_n``: the polygon is ``{p : a_nᵀ p ≤ c_n for all n}``, and a disc of radius ``r``
centred at ``p`` is clear of it when ``a_nᵀ p ≥ c_n + r`` for *some* edge ``n``. That union of
inflated half-planes is contained in the complement of the polygon's Minkowski sum with the disc
(it cuts the rounded corners square), so it is a conservative, exactly representable clearance
condition — one disjunction of ``m`` rows per polygon and prediction step.

Non-convex obstacles are given as a list of convex parts; each part is an obstacle of its own
(its own disjunction and its own share of the risk ``ε_i``).
"""

from __future__ import annotations

import numpy as np

from ._errors import ScenarioError

__all__ = ["check_polygon", "halfplanes", "pack", "signed_distance"]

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
            f"{name} is clockwise (signed area {area2 / 2:.3g} m²); list its vertices "
            "counter-clockwise."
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


def halfplanes(vertices) -> tuple[np.ndarray, np.ndarray]:
    """Unit outward normals ``a`` (m, 2) and offsets ``c`` (m,) [m] of a CCW convex polygon.

    The polygon is ``{p : a @ p ≤ c}``; see the module docstring.
    """
    v = np.asarray(vertices, dtype=np.float64)
    e = np.roll(v, -1, axis=0) - v
    a = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1, keepdims=True)
    return a, np.sum(a * v, axis=1)


def pack(obstacles) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pad the half-planes of several polygons into fixed-shape arrays for the batched step.

    Args:
        obstacles: sequence of O validated CCW convex polygons, (m_o, 2) each.

    Returns:
        normals: (O, E, 2) unit outward normals, E = max m_o (padding rows are zero);
        offsets: (O, E) [m] ``c_n`` (padding 0); valid: (O, E) bool, False on padding rows.
    """
    O = len(obstacles)
    E = max((len(p) for p in obstacles), default=3)
    normals = np.zeros((O, E, 2))
    offsets = np.zeros((O, E))
    valid = np.zeros((O, E), dtype=bool)
    for o, poly in enumerate(obstacles):
        a, c = halfplanes(poly)
        m = a.shape[0]
        normals[o, :m], offsets[o, :m], valid[o, :m] = a, c, True
    return normals, offsets, valid


def signed_distance(points, vertices) -> np.ndarray:
    """Euclidean signed distance from points to a convex polygon (negative inside).

    Computed independently of the half-plane rows (nearest point on the boundary edges), so tests
    can check the rows against it.

    Args:
        points: (..., 2) [m]; vertices: (m, 2) CCW convex polygon.

    Returns:
        (...) [m] distance to the boundary, with a minus sign inside.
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
