"""Velocity-obstacle half-planes and neighbour filters (SPEC §3).

The neighbour sets B_i come from `neighbour_mask` (dense, every ordered pair) or, without n × n
work, from `neighbour_candidates` (a uniform grid) in a layout of K slots per agent
(`NeighbourSets`); both give the same sets.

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

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = [
    "OVERLAP_SIN",
    "NeighbourSets",
    "closest_approach_time",
    "dense_sets",
    "neighbour_candidates",
    "neighbour_mask",
    "vo_halfplanes",
]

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
        p_rel: (..., 2) float64 [m] relative position.
        w_rel: (..., 2) float64 [m/s] relative velocity.
        t_max: horizon [s].

    Returns:
        t_star: (...) float64 [s] the time of closest approach.
        d_min: (...) float64 [m] the distance then.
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
        positions: (n, 2) observed [m].
        velocities: (n, 2) observed [m/s].
        radii: (n,) [m].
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


class NeighbourSets(NamedTuple):
    """The neighbour sets B_i in a fixed-capacity layout of K slots per agent.

    Attributes:
        index: (n, K) int, the agent j held in slot s of agent i; the members of B_i come first,
            in increasing j, and every other slot holds i itself.
        is_member: (n, K) bool, slot s holds a member of B_i.
        ttc: (n, K) float64 [s] time of closest approach within ``[0, horizon_time]`` of the pair
            (i, index[i, s]).
        count: (n,) int |B_i|.
        need: (2,) int what the layout would have needed: the largest number of agents in one
            grid cell (0 without a grid) and the largest |B_i|.
        overflow: () bool, the capacity was too small (some cell held more than
            ``cell_capacity`` agents, or some B_i more than K): the sets are then incomplete and
            must not be used; `need` says how large to make the capacity.
    """

    index: jax.Array
    is_member: jax.Array
    ttc: jax.Array
    count: jax.Array
    need: jax.Array
    overflow: jax.Array


def dense_sets(mask, ttc) -> NeighbourSets:
    """`neighbour_mask`'s output in the slot layout with K = n (slot s holds agent s).

    Args:
        mask: (n, n) bool, the neighbour sets.
        ttc: (n, n) float64 [s] times of closest approach.

    Returns:
        `NeighbourSets` with K = n.
    """
    n = mask.shape[0]
    index = jnp.broadcast_to(jnp.arange(n), (n, n))
    count = jnp.sum(mask, axis=1)
    need = jnp.stack([jnp.zeros((), count.dtype), jnp.max(count, initial=0)])
    return NeighbourSets(index, mask, ttc, count, need, jnp.zeros((), bool))


_CELL_BITS = 20  # cells per axis at most 2**20 (+ margin): keys fit an int64 with room
_NEAR = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 0), (0, 1), (1, -1), (1, 0), (1, 1))


def _search_radius(
    positions, velocities, radii, rule, horizon_time, sensing_radius, k_nearest, ttc_margin, near_radius
):
    """Grid centres (n, 2) [m] and a radius h [m] such that every pair the rule can select has
    centres within h of each other."""
    n = positions.shape[0]
    if rule == "radius":
        return positions, jnp.asarray(sensing_radius, positions.dtype)
    if rule == "ttc":
        # |c_i − c_j| = |p_ij + (T/2) w_ij| ≤ |p_ij + t w_ij| + (T/2)|w_ij| for t in [0, T]: a pair
        # within r_ij + margin at some t, or within near_radius at t = 0, has centres within h.
        speed = jnp.max(jnp.sqrt(jnp.sum(velocities * velocities, axis=-1)))
        r_max = jnp.max(radii)
        h = jnp.maximum(near_radius, 2.0 * r_max + ttc_margin) + horizon_time * speed
        return positions + 0.5 * horizon_time * velocities, h
    if rule == "knn":
        # The k-th distance to 2k agents taken around i in x order bounds i's k-th nearest.
        w = min(2 * k_nearest + 1, n)
        order = jnp.argsort(positions[:, 0], stable=True)
        rank = jnp.argsort(order, stable=True)
        start = jnp.clip(rank - k_nearest, 0, n - w)
        window = order[start[:, None] + jnp.arange(w)[None]]  # shape: (n, w)
        p_rel = positions[:, None, :] - positions[window]
        d = jnp.sqrt(jnp.sum(p_rel * p_rel, axis=-1))
        d = jnp.where(window == jnp.arange(n)[:, None], -jnp.inf, d)  # i itself sorts first
        kth = jnp.sort(d, axis=1)[:, min(k_nearest, n - 1)]
        return positions, jnp.max(kth)
    raise ValueError(f"no grid for neighbour rule {rule!r}: use neighbour_mask")


def _grid_candidates(centres, h, C):
    """(n, 9C) the agents of each agent's 3 × 3 cells of side h (at most C per cell) in increasing
    index, n on empty places; and (n, 9) the number of agents in each of those cells."""
    n = centres.shape[0]
    lo = jnp.min(centres, axis=0)
    span = jnp.max(jnp.max(centres, axis=0) - lo)
    h = jnp.maximum(h * (1.0 + 1e-6) + 1e-9, span * 2.0**-_CELL_BITS)  # rounding; key range
    cell = jnp.floor((centres - lo) / h).astype(jnp.int64)  # shape: (n, 2)
    stride = 2 ** (_CELL_BITS + 2)
    key = cell[:, 0] * stride + cell[:, 1]
    order = jnp.argsort(key, stable=True)
    sorted_key = key[order]
    near = jnp.asarray(_NEAR)
    keys = (cell[:, None, 0] + near[None, :, 0]) * stride + cell[:, None, 1] + near[None, :, 1]  # (n, 9)
    start = jnp.searchsorted(sorted_key, keys, side="left")
    load = jnp.searchsorted(sorted_key, keys, side="right") - start  # shape: (n, 9)
    at = start[..., None] + jnp.arange(C)  # shape: (n, 9, C)
    cand = jnp.where(jnp.arange(C) < load[..., None], order[jnp.minimum(at, n - 1)], n)
    return jnp.sort(cand.reshape(n, 9 * C), axis=1), load  # by index; n: an empty place


def neighbour_candidates(
    positions,
    velocities,
    radii,
    rule,
    *,
    horizon_time,
    sensing_radius,
    k_nearest,
    ttc_margin,
    near_radius,
    cell_capacity,
    slots,
) -> NeighbourSets:
    """The sets of `neighbour_mask` from a uniform grid, without n × n work (rules ``"radius"``,
    ``"knn"``, ``"ttc"``).

    Agents are hashed to square cells of side h, the largest centre distance a selected pair can
    have (``sensing_radius``; for ``"ttc"`` the midpoints ``p + (T/2) v`` of the look-ahead with
    ``h = max(near_radius, 2 max r + ttc_margin) + T max |v|``; for ``"knn"`` an upper bound of
    every agent's k-th nearest distance). A sort by cell key and a binary search give each agent
    the agents of its 3 × 3 cells, at most ``cell_capacity`` per cell: ``9 · cell_capacity``
    candidates, which the rule then filters with the same arithmetic as `neighbour_mask`
    (k-nearest ties broken by index); when those places would be n or more, every agent is a
    candidate instead (no grid). The selected sets are exactly `neighbour_mask`'s unless
    ``overflow`` is set.

    Args:
        positions: (n, 2) observed [m].
        velocities: (n, 2) observed [m/s].
        radii: (n,) [m].
        rule: ``"radius" | "knn" | "ttc"`` (static).
        cell_capacity: agents per cell read (static).
        slots: K, members kept per agent (static).

    Returns:
        `NeighbourSets` with K = ``slots``.
    """
    with jax.named_scope("neighbour_grid"):
        n = positions.shape[0]
        C = cell_capacity
        centres, h = _search_radius(
            positions,
            velocities,
            radii,
            rule,
            horizon_time,
            sensing_radius,
            k_nearest,
            ttc_margin,
            near_radius,
        )
        if 9 * C >= n:  # the 3 × 3 cells would read every agent: read them all, once
            cand = jnp.broadcast_to(jnp.arange(n), (n, n))
            load = jnp.zeros((), jnp.int64)
        else:
            cand, load = _grid_candidates(centres, h, C)
        ego = jnp.arange(n)[:, None]
        valid = (cand < n) & (cand != ego)
        j = jnp.minimum(cand, n - 1)
        p_rel = positions[:, None, :] - positions[j]  # shape: (n, L, 2)
        w_rel = velocities[:, None, :] - velocities[j]
        dist = jnp.sqrt(jnp.sum(p_rel * p_rel, axis=-1))
        t_star, d_min = closest_approach_time(p_rel, w_rel, horizon_time)
        if rule == "radius":
            member = valid & (dist <= sensing_radius)
        elif rule == "knn":
            ranked = jnp.where(valid, dist, jnp.inf)
            rank = jnp.argsort(jnp.argsort(ranked, axis=1, stable=True), axis=1, stable=True)
            member = valid & (rank < k_nearest)  # candidates are in index order: ties by index
        else:
            r = radii[:, None] + radii[j]
            member = valid & ((d_min < r + ttc_margin) | (dist < near_radius))
        count = jnp.sum(member, axis=1)
        take = jnp.argsort(~member, axis=1, stable=True)[:, :slots]  # members first, by index
        if take.shape[1] < slots:  # fewer candidate places than slots
            pad = jnp.full((n, slots - take.shape[1]), take.shape[1])
            member, cand, t_star = (
                jnp.pad(a, ((0, 0), (0, slots - take.shape[1]))) for a in (member, cand, t_star)
            )
            take = jnp.concatenate([take, pad], axis=1)
        is_member = jnp.take_along_axis(member, take, axis=1)
        index = jnp.where(is_member, jnp.take_along_axis(cand, take, axis=1), ego)
        ttc = jnp.where(is_member, jnp.take_along_axis(t_star, take, axis=1), 0.0)
        need = jnp.stack([jnp.max(load), jnp.max(count)])
        overflow = (need[0] > C) | (need[1] > slots)
        return NeighbourSets(index, is_member, ttc, count, need, overflow)
