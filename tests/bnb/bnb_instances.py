"""Shared instance generators for the bnb tests and `bench/bnb.py`.

`mpc_instance` builds the per-agent problem of a velocity-obstacle MPC: a condensed double
integrator (state p, v ∈ R², input u = acceleration), the paper's weights, |u| ≤ 10, |v| ≤ 10,
and per (neighbour, step) a two-row disjunction "the velocity leaves the collision cone on one
side": N_mᵀ v_k ≥ N_mᵀ v_j + g, m = 1, 2, the N_m being the outward normals of the cone's two edges.
"""

from __future__ import annotations

import numpy as np

import bnb

TAU = 0.05
Q = np.diag([10.0, 10.0, 0.1, 0.1])
QN = np.diag([10.0, 10.0, 0.0, 0.0])
R = np.diag([0.1, 0.1])


def prediction(N: int, tau: float = TAU) -> tuple[np.ndarray, np.ndarray]:
    """Sx (4N, 4), Su (4N, 2N): stacked states x_1..x_N = Sx x_0 + Su U of the double integrator."""
    Ad = np.eye(4)
    Ad[0, 2] = Ad[1, 3] = tau
    Bd = np.vstack([0.5 * tau**2 * np.eye(2), tau * np.eye(2)])
    Sx = np.zeros((4 * N, 4))
    Su = np.zeros((4 * N, 2 * N))
    Ak = np.eye(4)
    powers = [np.eye(4)]
    for _ in range(N):
        powers.append(Ad @ powers[-1])
    for k in range(N):
        Ak = powers[k + 1]
        Sx[4 * k : 4 * k + 4] = Ak
        for j in range(k + 1):
            Su[4 * k : 4 * k + 4, 2 * j : 2 * j + 2] = powers[k - j] @ Bd
    return Sx, Su


def _cone_normals(p_rel: np.ndarray, radius: float) -> np.ndarray:
    """(2, 2) outward unit normals of the two edges of the collision cone of a disc at p_rel."""
    d = np.linalg.norm(p_rel)
    theta = np.arctan2(p_rel[1], p_rel[0])
    alpha = np.arcsin(min(radius / d, 0.999))
    left, right = theta + alpha, theta - alpha
    # the edge direction at `left`: a velocity is outside on that side when it is rotated further
    # counter-clockwise; the outward normal is the edge direction rotated by +90°.
    n_left = np.array([-np.sin(left), np.cos(left)])
    n_right = np.array([np.sin(right), -np.cos(right)])
    return np.stack([n_left, n_right])


def mpc_instance(
    N: int = 20,
    n_neighbours: int = 4,
    seed: int = 0,
    *,
    soft: bool = False,
    margin: float = 0.1,
    radius: float = 0.4,
    v_max: float = 10.0,
    u_max: float = 10.0,
    slack_weight: float = 1e3,
) -> bnb.DisjunctiveQP:
    """A random per-agent VO-MPC problem with `n_neighbours` × N two-row groups.

    The agent sits at the origin with a random velocity, its goal 3–6 m away in a random direction;
    neighbours are placed 0.8–3.5 m away roughly between it and its goal, with their own constant
    velocities, and kept only if the agent's current velocity avoids them at every step (so u = 0 is
    feasible, as in closed loop). `soft` adds one slack
    s_r ∈ [0, 2 v_max] per grouped row (A_r U + s_r ≥ l_r) with linear cost `slack_weight`.
    """
    rng = np.random.default_rng(seed)
    Sx, Su = prediction(N)
    heading = rng.uniform(-np.pi, np.pi)
    goal = rng.uniform(3.0, 6.0) * np.array([np.cos(heading), np.sin(heading)])
    v_ang = heading + rng.uniform(-2.0, 2.0)
    speed = rng.uniform(0.5, 2.0)
    x0 = np.array([0.0, 0.0, speed * np.cos(v_ang), speed * np.sin(v_ang)])
    ref = np.tile(np.concatenate([goal, [0.0, 0.0]]), N)
    Qbar = np.kron(np.eye(N), Q)
    Qbar[-4:, -4:] = QN
    Rbar = np.kron(np.eye(N), R)
    e = Sx @ x0 - ref
    P = 2.0 * (Su.T @ Qbar @ Su + Rbar)
    q = 2.0 * Su.T @ Qbar @ e
    const = float(e @ Qbar @ e)
    vel = np.concatenate([[4 * k + 2, 4 * k + 3] for k in range(N)])
    Av = Su[vel]
    v_free = (Sx @ x0)[vel]
    # the always-on velocity bounds: one two-sided row per (step, axis)
    rows_A, rows_l, rows_u = [Av], [-v_max - v_free], [v_max - v_free]
    groups = []
    m = 2 * N
    placed = 0
    for _ in range(50 * n_neighbours):
        if placed == n_neighbours:
            break
        # a neighbour near the way to the goal, moving slowly; kept only if the agent's current
        # velocity already avoids it at every step (so u = 0 is feasible, as in closed loop)
        ang = heading + rng.normal(0.0, 0.6)
        p_j = rng.uniform(0.8, 3.5) * np.array([np.cos(ang), np.sin(ang)])
        v_j = rng.normal(0.0, 0.5, size=2)
        block_A, block_l = [], []
        for k in range(N):
            t = (k + 1) * TAU
            p_rel = p_j + v_j * t - (x0[:2] + x0[2:] * t)
            if np.linalg.norm(p_rel) <= radius * 1.05:
                break
            normals = _cone_normals(p_rel, radius)
            if (normals @ (x0[2:] - v_j)).max() < margin + 0.05:
                break
            block_A.append(normals @ Su[[4 * k + 2, 4 * k + 3]])
            block_l.append(normals @ v_j + margin - normals @ v_free[2 * k : 2 * k + 2])
        else:
            for Ak, lk in zip(block_A, block_l, strict=True):
                rows_A.append(Ak)
                rows_l.append(lk)
                rows_u.append(np.full(2, np.inf))
                groups.append(np.array([m, m + 1]))
                m += 2
            placed += 1
    A = np.vstack(rows_A)
    l = np.concatenate(rows_l)
    u = np.concatenate(rows_u)
    lb, ub = np.full(2 * N, -u_max), np.full(2 * N, u_max)
    if soft:
        grouped = np.concatenate(groups)
        ns = grouped.size
        n = 2 * N
        S = np.zeros((A.shape[0], ns))
        S[grouped, np.arange(ns)] = 1.0
        A = np.hstack([A, S])
        P = np.block([[P, np.zeros((n, ns))], [np.zeros((ns, n)), np.zeros((ns, ns))]])
        q = np.concatenate([q, np.full(ns, slack_weight)])
        lb = np.concatenate([lb, np.zeros(ns)])
        ub = np.concatenate([ub, np.full(ns, 2 * v_max)])
    return bnb.DisjunctiveQP(P, q, A, l, u, groups, lb, ub, const)


def random_small(
    rng: np.random.Generator,
    n: int,
    n_groups: int,
    rows_per_group: int,
    n_always: int,
    box: float | None = 2.0,
    psd: bool = False,
) -> bnb.DisjunctiveQP:
    """A small random disjunctive QP (for brute-force comparison).

    Most grouped rows are violated at the unconstrained minimiser, so the search has to branch;
    `psd` zeroes the first row and column of P; `box=None` leaves the variables unbounded.
    """
    Lm = rng.standard_normal((n, n))
    P = Lm @ Lm.T + (0.0 if psd else 0.1) * np.eye(n)
    if psd:
        P[:, 0] = P[0, :] = 0.0
    q = rng.standard_normal(n) * 3
    m = n_always + n_groups * rows_per_group
    A = rng.standard_normal((m, n))
    x_ref = np.clip(-np.linalg.pinv(P) @ q, -(box or 3.0), box or 3.0)
    a_ref = A @ x_ref
    l = np.where(rng.random(m) < 0.7, a_ref + rng.uniform(0.05, 1.5, m), a_ref - rng.uniform(0, 1, m))
    u = np.where(rng.random(m) < 0.6, np.inf, l + rng.uniform(0.2, 2.0, m))
    flip = rng.random(m) < 0.2  # some rows with only an upper bound
    l, u = np.where(flip, -np.inf, l), np.where(flip, a_ref - rng.uniform(0.05, 1.5, m), u)
    l[:n_always] = a_ref[:n_always] - rng.uniform(0.5, 2.0, n_always)
    u[:n_always] = np.where(rng.random(n_always) < 0.5, np.inf, a_ref[:n_always] + 1.0)
    groups = [
        np.arange(n_always + g * rows_per_group, n_always + (g + 1) * rows_per_group) for g in range(n_groups)
    ]
    lb = None if box is None else np.full(n, -box)
    ub = None if box is None else np.full(n, box)
    return bnb.DisjunctiveQP(P, q, A, l, u, groups, lb, ub, rng.normal())


def small_from_seed(seed: int, box: float, psd: bool) -> bnb.DisjunctiveQP:
    """A `random_small` problem whose sizes come from ``seed`` (1–5 variables, 1–4 groups of 1–3
    rows, 0–3 always-on rows) rather than from hypothesis, which favours the trivial corner
    (n = 1, no groups) when shrinking is not needed."""
    rng = np.random.default_rng(seed)
    n, ng, rpg, na = (
        int(rng.integers(1, 6)),
        int(rng.integers(1, 5)),
        int(rng.integers(1, 4)),
        int(rng.integers(0, 4)),
    )
    return random_small(rng, n, ng, rpg, na, box=box, psd=psd)
