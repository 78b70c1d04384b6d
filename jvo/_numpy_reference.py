"""A per-agent numpy loop computing the arrays of `jvo.problem.team_problems`.

An independent, deliberately plain re-derivation (rotation matrices by angle, explicit block
matrices, scipy's normal quantile) used by the tests as a reference and by ``bench/step.py`` as
the baseline that the batched JAX step is timed against. Not part of the API.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import norm

from .params import Params


def _rot(theta: float) -> np.ndarray:
    return np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])


def condensed(A: np.ndarray, B: np.ndarray, N: int):
    """The prediction matrices by explicit powers.

    Args:
        A: (nx, nx) float64 state matrix.
        B: (nx, nu) float64 input matrix.
        N: horizon steps.

    Returns:
        Sx: (N, nx, nx) float64.
        Su: (N, nx, N*nu) float64.
    """
    nx, nu = B.shape
    Sx = np.stack([np.linalg.matrix_power(A, k) for k in range(1, N + 1)])
    Su = np.zeros((N, nx, N * nu))
    for k in range(1, N + 1):
        for l in range(k):
            Su[k - 1, :, l * nu : (l + 1) * nu] = np.linalg.matrix_power(A, k - 1 - l) @ B
    return Sx, Su


def agent_arrays(states, refs, radii, deltas, params: Params, agent: int) -> dict:
    """Agent ``agent``'s arrays (keys as the fields of `TeamProblems`, without the agent axis).

    Args:
        states: (n, 4) float64 observed states [m, m, m/s, m/s].
        refs: (n, 4) float64 reference states [m, m, m/s, m/s].
        radii: (n,) float64 [m].
        deltas: (n,) float64 collision risk bounds δ_i.
        params: the formulation (obstacle rows are not computed).
        agent: the ego agent's index.
    """
    p = params
    m = p.model
    N, tau = p.horizon, p.tau
    n = states.shape[0]
    Sx, Su = condensed(m.A, m.B, N)
    Sigma = []
    S = p.P.copy()
    for _ in range(N):
        S = m.A @ S @ m.A.T + p.W
        Sigma.append(S)
    x0 = states[agent]
    Qbar = np.zeros((N * m.nx, N * m.nx))
    for k in range(N):
        Qbar[k * m.nx : (k + 1) * m.nx, k * m.nx : (k + 1) * m.nx] = p.Q if k < N - 1 else p.QN
    Sx_big, Su_big = Sx.reshape(N * m.nx, m.nx), Su.reshape(N * m.nx, -1)
    e = Sx_big @ x0 - np.tile(refs[agent], N)
    out = {"q": 2 * Su_big.T @ Qbar @ e, "const": float(e @ Qbar @ e)}
    vel_lower, vel_upper = [], []
    for k in range(N):
        LvSu = m.Lv @ Su[k]
        v_free = m.Lv @ Sx[k] @ x0
        reach = p.u_max * np.abs(LvSu).sum(axis=1)
        hi = np.maximum(p.v_max, v_free - reach + 1e-9)
        lo = np.minimum(-p.v_max, v_free + reach - 1e-9)
        vel_lower.append(lo - v_free)
        vel_upper.append(hi - v_free)
    out["vel_lower"] = np.concatenate(vel_lower)
    out["vel_upper"] = np.concatenate(vel_upper)
    # Neighbour set.
    pos, vel = states[:, :2], states[:, 2:4]
    mask = np.zeros(n, dtype=bool)
    ttc = np.zeros(n)
    dists = np.array([np.linalg.norm(pos[agent] - pos[j]) for j in range(n)])
    for j in range(n):
        if j == agent:
            continue
        pr, wr = pos[agent] - pos[j], vel[agent] - vel[j]
        t_star = 0.0 if wr @ wr == 0 else float(np.clip(-(pr @ wr) / (wr @ wr), 0.0, p.filter_window))
        ttc[j] = t_star
        d_min = np.linalg.norm(pr + t_star * wr)
        nb = p.neighbours
        if nb.rule == "all":
            mask[j] = True
        elif nb.rule == "radius":
            mask[j] = dists[j] <= nb.radius
        elif nb.rule == "knn":
            ranked = np.where(np.arange(n) == agent, np.inf, dists)
            mask[j] = np.argsort(ranked, kind="stable").tolist().index(j) < nb.k
        else:
            r = radii[agent] + radii[j]
            mask[j] = d_min < r + nb.margin or dists[j] < nb.radius
    count = max(int(mask.sum()), 1)
    row_risk = deltas[agent] / (2 * count if p.risk_allocation == "paper" else count)
    z = norm.ppf(1.0 - row_risk)
    M = p.n_sides
    normals = np.zeros((n, N, M, 2))
    offsets = np.zeros((n, N, M))
    backoff = np.zeros((n, N, M))
    lower = np.zeros((n, N, M))
    overlap = np.zeros((n, N), dtype=bool)
    for j in range(n):
        for k in range(N):
            t = (k + 1) * tau
            pij = (pos[agent] + t * vel[agent]) - (pos[j] + t * vel[j])
            d = np.linalg.norm(pij)
            r = radii[agent] + radii[j] + p.vo_inflation
            if d < 1e-9:
                p_hat = np.array([1.0 if agent < j else -1.0, 0.0])
            else:
                p_hat = pij / d
            overlap[j, k] = d <= r and mask[j]
            a = np.arcsin(min(r / max(d, 1e-9), 1 - 1e-9))
            T1, T2 = _rot(a) @ p_hat, _rot(-a) @ p_hat
            Ns = [_rot(-np.pi / 2) @ T1, _rot(np.pi / 2) @ T2]
            apex = vel[agent] + p.responsibility * (vel[j] - vel[agent])
            cs = [Nm @ apex for Nm in Ns]
            if p.vo_horizon is not None:
                Ns.append(p_hat)
                cs.append(p_hat @ apex - (d - r) / p.vo_horizon)
            Sv = m.Lv @ Sigma[k] @ m.Lv.T
            v_free = m.Lv @ Sx[k] @ x0
            for mm in range(M):
                normals[j, k, mm] = Ns[mm]
                offsets[j, k, mm] = cs[mm]
                backoff[j, k, mm] = z * np.sqrt(Ns[mm] @ Sv @ Ns[mm])
                lower[j, k, mm] = cs[mm] + backoff[j, k, mm] - Ns[mm] @ v_free
    out.update(
        vo_normals=normals,
        vo_lower=lower,
        vo_backoff=backoff,
        mask=mask,
        overlap=overlap,
        ttc=ttc,
        row_risk=row_risk,
    )
    return out
