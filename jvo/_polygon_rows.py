"""The polygon-edge and stop-point rows of every agent's QP (see `jvo.problem` for the math).

`stop_gain` is re-exported and documented by `jvo.problem`; `obstacle_rows` is the part of its
team step that builds the rows, returned as `ObstacleRows`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import risk
from ._condensed import QPMatrices
from .params import Params

__all__ = ["ObstacleRows", "obstacle_rows", "stop_gain"]


class ObstacleRows(NamedTuple):
    """The polygon-edge and stop-point rows of one run, from `obstacle_rows`.

    ``n`` agents, ``N`` steps, ``O`` polygons padded to ``E`` edges. Each field is the
    `jvo.problem.TeamProblems` field named in brackets.

    Attributes:
        lower: (n, N, O, E) float64 [m] lower bounds of the rows ``(a_n · LpSu_k) U``
            (``obs_lower``; 0 on padding).
        backoff: (n, N, O, E) float64 [m] the chance tightening g_n included in `lower`
            (``obs_backoff``; 0 on padding).
        active: (n, N, O) bool, the group can be violated by some input in the box
            (``obs_active``).
        risk: (n, O) float64 ε_on, the risk bound of each agent's rows on polygon o
            (``obs_risk``).
        usable: (n, N, O, E) bool, rows the group may choose: the valid ones, and at the first
            step only those ``p_0`` already satisfies when it satisfies any (``obs_usable``).
        stop_gain: (n,) float64 [s] the gain c of ``s_1 = p_1 + c v_1`` (``stop_gain``).
        stop_lower: (n, O, E) float64 [m] lower bounds of the rows
            ``(a_n · (LpSu_0 + c LvSu_0)) U`` (``obs_stop_lower``; 0 on padding).
        stop_active: (n, O) bool, the stop-point group can be violated by some input in the box;
            all False when ``Params.stop_point`` is off (``obs_stop_active``).
        stop_usable: (n, O, E) bool, the stop-point group's rows: the first step's usable rows
            (``obs_stop_usable``).
    """

    lower: jax.Array
    backoff: jax.Array
    active: jax.Array
    risk: jax.Array
    usable: jax.Array
    stop_gain: jax.Array
    stop_lower: jax.Array
    stop_active: jax.Array
    stop_usable: jax.Array


def stop_gain(speed_inf, u_max, tau):
    """The stop-point gain ``c = |v_0|_∞ / u_max + 3τ/2`` [s] (any array shapes broadcast).

    The first step's stop point is ``s_1 = p_1 + c v_1``. What it certifies, for the double
    integrator without noise: let p_1 and s_1 lie on the free side of one edge, H. With
    ``c̃ = |v_1|_∞ / u_max + τ/2 ≤ c`` (because ``|v_1|_∞ ≤ |v_0|_∞ + τ u_max``), the constant
    braking law ``u = −v / (c̃ + τ/2)`` is in the box at every later step (the speed only falls) and
    keeps ``p + c̃ v`` fixed:

        p_2 + c̃ v_2 = p_1 + c̃ v_1 + τ (v_1 + (c̃ + τ/2) u) = p_1 + c̃ v_1 ∈ [p_1, s_1] ⊂ H,

    while the path runs straight along v_1 and stops short of that point (c̃ ≥ τ/2). So from x_1
    a manoeuvre exists whose every position, sampled or continuous, clears the edge: the next
    step's polygon position rows are feasible at every prediction step. The next step's own stop
    rows use the gain of v_1, which exceeds c̃ by τ, so after a step that sped up toward the edge
    they can miss by up to about ``τ |v_1|``; `jvo.fallback` then holds the positions and relaxes
    the stop rows by the least amount, i.e. brakes. (The gain ``v_max/u_max + τ/2`` would make the
    rows themselves invariant, at the price of a stop point a full second ahead at any speed.)

    Args:
        speed_inf: (...) float64 [m/s] observed ``|v_0|_∞``.
        u_max: (...) float64 [m/s²] input bound per axis.
        tau: sampling time [s].

    Returns:
        (...) float64 [s] the gain c.
    """
    return speed_inf / u_max + 1.5 * tau


def obstacle_rows(
    states, radii, epsilons, u_max, normals, offsets, valid, mats: QPMatrices, s: Params
) -> ObstacleRows:
    """Tightened polygon-edge rows of every agent, step and polygon, and the stop-point rows.

    The rows of `jvo.problem` (see its docstring) for one run: ``N`` steps, ``O`` polygons padded
    to ``E`` edges.

    Args:
        states: (n, 4) float64 observed states [m, m, m/s, m/s].
        radii: (n,) float64 [m] agent radii.
        epsilons: (n,) float64 obstacle risk bounds ε_i.
        u_max: (n,) float64 [m/s²] input bounds per axis.
        normals: (O, E, 2) float64 unit outward edge normals.
        offsets: (O, E) float64 [m] edge offsets.
        valid: (O, E) bool, False on padding (`jvo.obstacles.pack`).
        mats: the formulation's `QPMatrices`.
        s: its `Params` (static).

    Returns:
        The rows as `ObstacleRows`.
    """
    O = offsets.shape[0]
    p_free = jnp.einsum("kax,ix->ika", mats.LpSx, states)  # shape: (n, N, 2)
    n_edges = jnp.maximum(jnp.sum(valid[:, : valid.shape[1] // 2], axis=1), 1)  # (O,): edges, `pack`
    obs_risk = epsilons[:, None] / (n_edges[None, :] * max(O, 1))  # shape: (n, O)
    backoff = risk.tightening(
        normals[None, None], mats.SigmaP[None, :, None, None], obs_risk[:, None, :, None]
    )  # shape: (n, N, O, E)
    lower = (
        offsets[None, None]
        + radii[:, None, None, None]
        + backoff
        - jnp.einsum("oed,ikd->ikoe", normals, p_free)
    )
    # Smallest value of the row over the input box: -u_max,i Σ_u |(a_n · LpSu_k)_u|.
    spread = jnp.sum(jnp.abs(jnp.einsum("oed,kdu->koeu", normals, mats.LpSu)), axis=-1)  # (N, O, E)
    row_min = -u_max[:, None, None, None] * spread[None]
    # The applied step moves straight from p_0 to p_1: at the first step only rows that p_0
    # already satisfies (untightened) may be chosen, when there is one, so that the whole chord
    # stays in that row's half-plane (no corner cutting, no tunnelling through a thin wall).
    now = jnp.einsum("oed,id->ioe", normals, states[:, :2]) - offsets[None] - radii[:, None, None]
    holds = valid[None] & (now >= 0.0)  # shape: (n, O, E)
    first = jnp.where(jnp.any(holds, axis=-1, keepdims=True), holds, valid[None])
    usable = jnp.broadcast_to(valid[None, None], lower.shape).at[:, 0].set(first)
    always = jnp.any(usable & (row_min >= lower), axis=-1)  # shape: (n, N, O)
    lower = jnp.where(valid[None, None], lower, 0.0)
    backoff = jnp.where(valid[None, None], backoff, 0.0)
    # Stop-point rows of the first step: s_1 = (LpSx_0 + c LvSx_0) x̂_0 + (LpSu_0 + c LvSu_0) U.
    # With a tightened input box the braking from x_1 has u_late per axis, after a first step
    # of up to u_max: the gain grows by τ (u_max / u_late − 1) (0 without feedback).
    u_late = u_max - jnp.max(mats.input_backoff)
    gain = stop_gain(jnp.max(jnp.abs(states[:, 2:4]), axis=-1), u_late, s.tau) + s.tau * (
        u_max / u_late - 1.0
    )  # shape: (n,)
    s_free = p_free[:, 0] + gain[:, None] * jnp.einsum("ax,ix->ia", mats.LvSx[0], states)  # (n, 2)
    stop_lower = offsets[None] + radii[:, None, None] - jnp.einsum("oed,id->ioe", normals, s_free)
    LsSu = mats.LpSu[0][None] + gain[:, None, None] * mats.LvSu[0][None]  # shape: (n, 2, nU)
    stop_spread = jnp.sum(jnp.abs(jnp.einsum("oed,idu->ioeu", normals, LsSu)), axis=-1)
    stop_min = -u_max[:, None, None] * stop_spread  # shape: (n, O, E)
    # The rows of the positions' chord rule only: with the rows beside them by angle as well, a
    # stop point past a corner (beside the next edge) accepts a braking path through the corner.
    stop_usable = first  # shape: (n, O, E)
    stop_always = jnp.any(stop_usable & (stop_min >= stop_lower), axis=-1)  # shape: (n, O)
    stop_active = ~stop_always & s.stop_point
    stop_lower = jnp.where(valid[None], stop_lower, 0.0)
    return ObstacleRows(
        lower=lower,
        backoff=backoff,
        active=~always,
        risk=obs_risk,
        usable=usable,
        stop_gain=gain,
        stop_lower=stop_lower,
        stop_active=stop_active,
        stop_usable=stop_usable,
    )
