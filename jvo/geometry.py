"""Velocity-obstacle half-planes and neighbour filters, for all ordered pairs and steps (SPEC §3).

Kernels are written for one pair and one step and batched with `vmap`. Normals are *unit*
vectors (the paper's ``N_m`` scaled by ``1/‖p_ij‖``): the rows are the same sets, and slacks and
margins read in m/s.

For ``p = p_i − p_j`` (``d = ‖p‖``, ``p̂ = p/d``) and combined radius ``r``, with
``sin a = r/d``, ``cos a = sqrt(1 − sin² a)``:
``N1 = R(a − π/2) p̂``, ``N2 = R(π/2 − a) p̂``, ``c_m = N_m · v_j``; the velocity obstacle is
``{v : N1·v ≤ c1 and N2·v ≤ c2}`` and collision-free means ``N_m · v ≥ c_m`` for some m.
The truncated VO adds ``N3 = p̂``, ``c3 = p̂ · v_j − (d − r)/T``: relative velocities that close
the gap ``d − r`` slower than in ``T`` seconds are collision-free for ``T`` seconds.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["vo_halfplanes", "closest_approach_time", "OVERLAP_SIN"]

OVERLAP_SIN = 1.0 - 1e-9
_TINY = 1e-9


def vo_halfplanes(p_rel, v_j, r, fallback, t_cut=None):
    """The half-planes of one velocity obstacle.

    Args:
        p_rel: (2,) [m] ego minus neighbour position, ``p_i − p_j``.
        v_j: (2,) [m/s] neighbour velocity.
        r: combined radius [m].
        fallback: (2,) unit direction used for ``p̂`` when the agents coincide (``d < 1e-9``).
        t_cut: None for the paper's cone, else the truncation time T [s] (adds a third row).

    Returns:
        normals: (M, 2) unit normals, M = 2 or 3.
        offsets: (M,) [m/s] ``c_m``; collision-free iff ``normals[m] · v_i ≥ offsets[m]`` for some m.
        overlap: bool, ``d ≤ r`` (``sin a`` clamped to ``1 − 1e-9``: both rows become
            ``p̂ · (v_i − v_j) ≥ 0``, "separate").
    """
    with jax.named_scope("vo_halfplanes"):
        d = jnp.sqrt(p_rel @ p_rel)
        coincide = d < _TINY
        p_hat = jnp.where(coincide, fallback, p_rel / jnp.where(coincide, 1.0, d))
        overlap = d <= r
        s = jnp.minimum(r / jnp.maximum(d, _TINY), OVERLAP_SIN)
        c = jnp.sqrt(1.0 - s * s)
        px, py = p_hat[0], p_hat[1]
        n1 = jnp.stack([s * px + c * py, -c * px + s * py])
        n2 = jnp.stack([s * px - c * py, c * px + s * py])
        rows = [n1, n2]
        if t_cut is not None:
            rows.append(p_hat)
        normals = jnp.stack(rows)  # shape: (M, 2)
        offsets = normals @ v_j
        if t_cut is not None:
            offsets = offsets.at[2].add(-(d - r) / t_cut)
        return normals, offsets, overlap


def closest_approach_time(p_rel, w_rel, t_max):
    """Time in ``[0, t_max]`` and distance of closest approach of ``p_rel + t · w_rel``.

    Args:
        p_rel: (..., 2) [m] relative position; w_rel: (..., 2) [m/s] relative velocity.
        t_max: horizon [s].

    Returns:
        t_star: (...) [s]; d_min: (...) [m].
    """
    ww = jnp.sum(w_rel * w_rel, axis=-1)
    t_star = jnp.clip(-jnp.sum(p_rel * w_rel, axis=-1) / jnp.maximum(ww, 1e-18), 0.0, t_max)
    closest = p_rel + t_star[..., None] * w_rel
    return t_star, jnp.sqrt(jnp.sum(closest * closest, axis=-1))


def neighbour_mask(
    positions, velocities, radii, rule, *, horizon_time, sensing_radius, k_nearest, ttc_margin, near_radius
):
    """Which ordered pairs (i, j) are in the neighbour set B_i (SPEC §3 and `jvo.Params`).

    Args:
        positions, velocities: (n, 2) observed [m], [m/s]; radii: (n,) [m].
        rule: ``"all" | "radius" | "knn" | "ttc"`` (static).

    Returns:
        mask: (n, n) bool, False on the diagonal.
        ttc: (n, n) [s] time of closest approach within ``[0, horizon_time]`` (for soft weights).
    """
    n = positions.shape[0]
    p_rel = positions[:, None, :] - positions[None, :, :]  # shape: (n, n, 2)
    w_rel = velocities[:, None, :] - velocities[None, :, :]
    dist = jnp.sqrt(jnp.sum(p_rel * p_rel, axis=-1))
    off_diag = ~jnp.eye(n, dtype=bool)
    t_star, d_min = closest_approach_time(p_rel, w_rel, horizon_time)
    if rule == "all":
        mask = off_diag
    elif rule == "radius":
        mask = off_diag & (dist <= sensing_radius)
    elif rule == "knn":
        ranked = jnp.where(off_diag, dist, jnp.inf)
        rank = jnp.argsort(jnp.argsort(ranked, axis=1, stable=True), axis=1, stable=True)
        mask = off_diag & (rank < k_nearest)  # ties broken by index
    elif rule == "ttc":
        r = radii[:, None] + radii[None, :]
        mask = off_diag & ((d_min < r + ttc_margin) | (dist < near_radius))
    else:
        raise ValueError(f"unknown neighbour rule {rule!r}")
    return mask, t_star
