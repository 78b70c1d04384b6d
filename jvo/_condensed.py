"""The arrays of the condensed QPs of `jvo.problem` (re-exported and documented there).

`QPMatrices` (from `qp_matrices`) are shared by every agent and step of one formulation;
`TeamProblems` is one control step's data of every agent, from `jvo.problem.team_problems`.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .params import Params
from .prediction import covariances, prediction_matrices

__all__ = ["QPMatrices", "TeamProblems", "qp_matrices"]


class QPMatrices(NamedTuple):
    """Per-model, per-horizon matrices shared by every agent and step (computed once).

    With ``Params.feedback`` the covariances are those of the feedback policy (`jvo.prediction`).

    Attributes:
        Sx: (N, nx, nx) state prediction matrices.
        Su: (N, nx, nU) input prediction matrices.
        H: (nU, nU) cost Hessian.
        Qbar: (N, nx, nx) stage weights (Q for k < N, QN at k = N).
        LvSx: (N, 2, nx) velocity rows of ``Sx``.
        LvSu: (N, 2, nU) velocity rows of ``Su``.
        reach: (N, 2) [m/s] largest velocity change reachable by step k with ``|u| ≤ u_max``.
        SigmaV: (N, 2, 2) velocity covariance used for the back-off.
        SigmaP: (N, 2, 2) position covariance (never capped: obstacle rows keep their
            guarantee at every step).
        LpSx: (N, 2, nx) position rows of ``Sx``.
        LpSu: (N, 2, nU) position rows of ``Su``.
        input_backoff: (N, nu) [m/s²] the tightening of the input box per step
            (`jvo.Params.feedback_input_backoff`; zeros without feedback).
        reach_loss: (N, 2) [m/s] what that tightening takes off ``reach``.
    """

    Sx: jax.Array
    Su: jax.Array
    H: jax.Array
    Qbar: jax.Array
    LvSx: jax.Array
    LvSu: jax.Array
    reach: jax.Array
    SigmaV: jax.Array
    SigmaP: jax.Array
    LpSx: jax.Array
    LpSu: jax.Array
    input_backoff: jax.Array
    reach_loss: jax.Array


class TeamProblems(NamedTuple):
    """Every agent's QP data for one control step; leading axes ``...`` are runs.

    Velocity obstacles come in K slots per agent (`jvo.geometry.NeighbourSets`; K = n and slot
    s = agent s in the dense layout). Polygon rows: O convex polygons padded to E edges (O = 0
    when the scenario has none). Stop-point rows: see `stop_gain`.

    Attributes:
        q: (..., n, nU) linear cost terms.
        const: (..., n) cost constants.
        vel_lower: (..., n, 2N) lower bounds of the always-on rows ``LvSu U``.
        vel_upper: (..., n, 2N) their upper bounds.
        vo_normals: (..., n, K, N, M, 2) unit normals of ego i, slot s, step k.
        vo_lower: (..., n, K, N, M) lower bounds of the rows ``(n_m · LvSu_k) U``.
        vo_backoff: (..., n, K, N, M) [m/s] chance tightening g included in ``vo_lower``.
        mask: (..., n, K) slot s holds a member of B_i (members in increasing j).
        overlap: (..., n, K, N) predicted overlaps (SPEC §3 fallback).
        ttc: (..., n, K) [s] time of closest approach.
        row_risk: (..., n) δ_ij of each agent.
        neighbours: (..., n, K) int, the agent j of slot s of ego i.
        layout_need: (..., 2) int the largest grid cell load and the largest |B_i|
            (`jvo.geometry.NeighbourSets.need`).
        overflow: (...) bool, the capacity was too small and the sets are incomplete
            (`team_problems` recomputes with a larger one unless it is traced).
        obs_normals: (..., O, E, 2) unit outward edge normals a_n.
        obs_valid: (..., O, E) False on padding.
        obs_lower: (..., n, N, O, E) [m] lower bounds of the rows ``(a_n · LpSu_k) U``.
        obs_backoff: (..., n, N, O, E) [m] the tightening g_n included in ``obs_lower``.
        obs_active: (..., n, N, O) the group can be violated by some input in the box.
        obs_risk: (..., n, O) ε_on of each agent's rows on polygon o.
        obs_usable: (..., n, N, O, E) rows the group may choose: the valid ones, and at the
            first step only those the current position already satisfies when it satisfies
            any (the chord rule).
        stop_gain: (..., n) [s] the gain c of ``s_1 = p_1 + c v_1``.
        obs_stop_lower: (..., n, O, E) [m] lower bounds of the rows
            ``(a_n · (LpSu_0 + c LvSu_0)) U``.
        obs_stop_active: (..., n, O) the group can be violated by some input in the box (all
            False when ``Params.stop_point`` is off).
        obs_stop_usable: (..., n, O, E) its rows: the first step's usable rows (the chord
            rule's: those ``p_0`` satisfies), as for ``p_1``.
    """

    q: jax.Array
    const: jax.Array
    vel_lower: jax.Array
    vel_upper: jax.Array
    vo_normals: jax.Array
    vo_lower: jax.Array
    vo_backoff: jax.Array
    mask: jax.Array
    overlap: jax.Array
    ttc: jax.Array
    row_risk: jax.Array
    neighbours: jax.Array
    layout_need: jax.Array
    overflow: jax.Array
    obs_normals: jax.Array
    obs_valid: jax.Array
    obs_lower: jax.Array
    obs_backoff: jax.Array
    obs_active: jax.Array
    obs_risk: jax.Array
    obs_usable: jax.Array
    stop_gain: jax.Array
    obs_stop_lower: jax.Array
    obs_stop_active: jax.Array
    obs_stop_usable: jax.Array


@functools.lru_cache(maxsize=16)
def qp_matrices(params: Params) -> QPMatrices:
    """The shared matrices of `QPMatrices` for ``params`` (float64).

    Cached by ``params`` (`jvo.Params` hashes every field, the matrices by their bytes): a study
    builds a planner per run, and the matrices are immutable JAX arrays.
    """
    m = params.model
    N = params.horizon
    A, B = jnp.asarray(m.A), jnp.asarray(m.B)
    Sx, Su = prediction_matrices(A, B, N)
    A_cl = None if params.closed_loop is None else jnp.asarray(params.closed_loop)
    Sigma = covariances(A, jnp.asarray(params.W), jnp.asarray(params.P), N, A_cl)
    input_backoff = jnp.asarray(params.feedback_input_backoff)
    Qbar = jnp.concatenate(
        [jnp.broadcast_to(jnp.asarray(params.Q), (N - 1, m.nx, m.nx)), jnp.asarray(params.QN)[None]]
    )
    Rbar = jnp.kron(jnp.eye(N), jnp.asarray(params.R))
    H = 2.0 * (jnp.einsum("kai,kab,kbj->ij", Su, Qbar, Su) + Rbar)
    H = 0.5 * (H + H.T)
    Lv, Lp = jnp.asarray(m.Lv), jnp.asarray(m.Lp)
    LvSu = jnp.einsum("ax,kxu->kau", Lv, Su)
    SigmaV = jnp.einsum("ax,kxy,by->kab", Lv, Sigma, Lv)
    SigmaP = jnp.einsum("ax,kxy,by->kab", Lp, Sigma, Lp)
    return QPMatrices(
        Sx=Sx,
        Su=Su,
        H=H,
        Qbar=Qbar,
        LvSx=jnp.einsum("ax,kxy->kay", Lv, Sx),
        LvSu=LvSu,
        reach=params.u_max * jnp.sum(jnp.abs(LvSu), axis=-1),
        SigmaV=SigmaV,
        SigmaP=SigmaP,
        LpSx=jnp.einsum("ax,kxy->kay", Lp, Sx),
        LpSu=jnp.einsum("ax,kxu->kau", Lp, Su),
        input_backoff=input_backoff,
        reach_loss=jnp.einsum("kau,u->ka", jnp.abs(LvSu), input_backoff.reshape(-1)),
    )
