"""Position-based MPC (PB-MPC), the paper's second baseline: a convex QP per agent and step.

Same cost, bounds, horizon and noise as `jvo.Planner` (SPEC §1–2, §7); the collision constraint
is ``‖p_i,k − p_j,k‖ ≥ d_safe`` (0.4 m = 2 r_i in the paper) instead of the velocity obstacles.

Linearisation (about the constant-velocity predictions of SPEC §3). For ego i, neighbour j and
step k = 1..N let ``p̄_i,k = p_i + k·tau·v_i`` and ``p̄_j,k = p_j + k·tau·v_j`` from the observed
states, and ``n_ijk = (p̄_i,k − p̄_j,k) / ‖p̄_i,k − p̄_j,k‖`` (the current ``p_i − p_j`` direction
when the predictions coincide). The row is

    n_ijkᵀ (p_i,k(U) − p̄_j,k) ≥ d_safe + g_ijk,    p_i,k(U) = Lp (Sx_k x̂_0 + Su_k U),

linear in U. Since ``‖a‖ ≥ nᵀa`` for any unit n (Cauchy–Schwarz), every U that satisfies the row
keeps ``‖p_i,k(U) − p̄_j,k‖ ≥ d_safe``: an inner approximation of the non-convex constraint,
exact in the direction n, valid as long as the neighbour follows its prediction (which it does not
in closed loop: it replans too — the method's known weakness).

Chance tightening (option ``chance=True``): ``g_ijk = Φ⁻¹(1 − δ_i/|B_i|)·sqrt(nᵀ Σp_k n)`` with
``Σp_k = Lp Σ_k Lpᵀ`` the ego's predicted position covariance (SPEC §1), so that by Boole over the
|B_i| rows of a step ``Pr(some row fails at step k) ≤ δ_i`` under the Gaussian model; off (g = 0)
by default, as in the paper's comparison.

The QP goes to ProxQP through `qpsolvers`, warm-started with the previous plan shifted by one.
When it is infeasible (the agents are already closer than the linearised rows allow in one step)
the soft fallback first minimises the violation (one slack [m] per neighbour), then the cost with
the rows relaxed by it, and the step is marked soft (status ``soft:optimal``, largest slack in
``max_slack``); should that fail too, the agent brakes (``soft:brake``).
"""

from __future__ import annotations

import time

import numpy as np
import qpsolvers

from ..agent_problem import brake_plan
from ..params import Params
from ..plans import Plan, PlanStats, PlanStatus
from ..problem import qp_matrices
from ..risk import quantile
from ..scenarios import Scenario
from ._common import check_option, check_states, no_obstacles

__all__ = ["PBMPCPlanner", "linearised_rows"]


def linearised_rows(states, LpSu, LpSx, d_safe, mask, backoff_scale=None, SigmaP=None, tau: float = 0.05):
    """The linearised collision rows of every agent: ``a · U ≥ b`` per (neighbour, step).

    Args:
        states: (n, 4) float64 observed states [m, m, m/s, m/s].
        LpSu: (N, 2, nU) float64 position rows of the input prediction matrices.
        LpSx: (N, 2, nx) float64 position rows of the state prediction matrices.
        d_safe: [m] scalar or (n, n) float64 per pair.
        mask: (n, n) bool neighbour sets (False on the diagonal).
        backoff_scale: (n,) float64 ``Φ⁻¹(1 − δ_ij)`` per agent, or None for no tightening.
        SigmaP: (N, 2, 2) float64 [m²] ego position covariance (needed with ``backoff_scale``).
        tau: sampling time [s] of the constant-velocity predictions.

    Returns:
        normals: (n, n, N, 2) float64 unit ``n_ijk``.
        rows: (n, n, N, nU) float64 ``n·LpSu_k``.
        lower: (n, n, N) float64 [m] ``b = n·p̄_j,k + d_safe + g − n·Lp Sx_k x̂_0``.
        backoff: (n, n, N) float64 [m] the tightening g.
    """
    states = np.asarray(states, dtype=np.float64)
    n = states.shape[0]
    N = LpSu.shape[0]
    pos, vel = states[:, :2], states[:, 2:4]
    t = tau * np.arange(1, N + 1)
    pbar = pos[:, None, :] + t[None, :, None] * vel[:, None, :]  # shape: (n, N, 2)
    diff = pbar[:, None] - pbar[None]  # shape: (n, n, N, 2)
    dist = np.linalg.norm(diff, axis=-1, keepdims=True)
    now = pos[:, None] - pos[None]
    now_d = np.linalg.norm(now, axis=-1, keepdims=True)
    idx = np.arange(n)
    index_dir = np.stack([np.where(idx[:, None] < idx[None], 1.0, -1.0), np.zeros((n, n))], -1)
    fallback = np.where(now_d > 1e-9, now / np.maximum(now_d, 1e-300), index_dir)
    normals = np.where(dist > 1e-9, diff / np.maximum(dist, 1e-300), fallback[:, :, None, :])
    free = np.einsum("kax,ix->ika", LpSx, states)  # shape: (n, N, 2), ego free response
    rows = np.einsum("ijkd,kdu->ijku", normals, LpSu)
    backoff = np.zeros((n, n, N))
    if backoff_scale is not None:
        var = np.einsum("ijkd,kde,ijke->ijk", normals, SigmaP, normals)
        backoff = np.asarray(backoff_scale)[:, None, None] * np.sqrt(np.maximum(var, 0.0))
    d_safe = np.broadcast_to(np.asarray(d_safe, dtype=np.float64), (n, n))[:, :, None]
    lower = (
        np.einsum("ijkd,jkd->ijk", normals, pbar)
        + d_safe
        + backoff
        - np.einsum("ijkd,ikd->ijk", normals, free)
    )
    lower = np.where(mask[:, :, None], lower, -np.inf)
    return normals, rows, lower, backoff


class PBMPCPlanner:
    """Position-based MPC: `jvo.Planner`'s cost and bounds, linearised distance constraints.

    Args:
        params: the shared formulation (horizon, tau, Q, QN, R, v_max, u_max, W, P, delta).
        scenario: goals and radii (obstacles are not supported: `ScenarioError`).
        d_safe: the distance bound [m] between centres (paper: 0.4 m = 2 r_i); None uses
            ``r_i + r_j`` of each pair.
        chance: tighten each row by the ego's position uncertainty (see the module docstring).
        neighbours: ``"all"`` (default) or ``"radius"`` (within ``sensing_radius`` m now).
    """

    name = "pbmpc"

    def __init__(
        self,
        params: Params,
        scenario: Scenario,
        *,
        d_safe: float | None = 0.4,
        chance: bool = False,
        neighbours: str = "all",
        sensing_radius: float = 4.0,
    ):
        no_obstacles(scenario, "pbmpc")
        check_option("neighbours", neighbours, ("all", "radius"))
        self.params, self.scenario = params, scenario
        self.d_safe, self.chance = d_safe, bool(chance)
        self.neighbours, self.sensing_radius = neighbours, float(sensing_radius)
        mats = qp_matrices(params)
        m = params.model
        self._Sx, self._Su = np.asarray(mats.Sx), np.asarray(mats.Su)
        self._H, self._Qbar = np.asarray(mats.H), np.asarray(mats.Qbar)
        self._LvSx, self._LvSu = np.asarray(mats.LvSx), np.asarray(mats.LvSu)
        self._reach, self._SigmaP = np.asarray(mats.reach), np.asarray(mats.SigmaP)
        self._LpSu = np.einsum("ax,kxu->kau", m.Lp, self._Su)
        self._LpSx = np.einsum("ax,kxy->kay", m.Lp, self._Sx)
        self._nU = self._Su.shape[-1]
        self.reset()

    def reset(self) -> None:
        """Forget the previous plans (the warm start)."""
        self._prev = [None] * self.scenario.n_agents

    def _pair_d_safe(self):
        r = self.scenario.radii
        if self.d_safe is None:
            return r[:, None] + r[None]
        return np.full((r.size, r.size), float(self.d_safe))

    def plan_all(self, states) -> list[Plan]:
        """One control step: every agent's optimal plan of the linearised QP.

        Args:
            states: (n, 4) float64 [m, m, m/s, m/s] observed team states.
        """
        p = self.params
        n, N = self.scenario.n_agents, p.horizon
        t0 = time.perf_counter()
        states = check_states(states, n)
        free = np.einsum("kxy,iy->ikx", self._Sx, states)  # shape: (n, N, nx)
        err = free - self.scenario.references[:, None, :]
        q = 2.0 * np.einsum("kxu,kxy,iky->iu", self._Su, self._Qbar, err)
        const = np.einsum("ikx,kxy,iky->i", err, self._Qbar, err)
        v_free = np.einsum("kax,ix->ika", self._LvSx, states)
        vel_upper = (np.maximum(p.v_max, v_free - self._reach + 1e-9) - v_free).reshape(n, 2 * N)
        vel_lower = (np.minimum(-p.v_max, v_free + self._reach - 1e-9) - v_free).reshape(n, 2 * N)
        pos = states[:, :2]
        mask = ~np.eye(n, dtype=bool)
        if self.neighbours == "radius":
            mask &= np.linalg.norm(pos[:, None] - pos[None], axis=-1) <= self.sensing_radius
        scale = None
        if self.chance:
            count = np.maximum(mask.sum(axis=1), 1)
            scale = np.asarray(quantile(p.delta / count))
        d_pair = self._pair_d_safe()
        _, rows, lower, _ = linearised_rows(
            states, self._LpSu, self._LpSx, d_pair, mask, scale, self._SigmaP, p.tau
        )
        share = (time.perf_counter() - t0) / n
        vel_rows = self._LvSu.reshape(2 * N, self._nU)
        plans = []
        for i in range(n):
            t1 = time.perf_counter()
            js = np.flatnonzero(mask[i])
            A = rows[i, js].reshape(-1, self._nU)
            b = lower[i, js].reshape(-1)
            U, status, soft, slack = self._solve(
                i, states[i], q[i], vel_rows, vel_lower[i], vel_upper[i], A, b, js.size
            )
            objective = float(0.5 * U @ self._H @ U + q[i] @ U + const[i])
            self._prev[i] = U
            x = self._Sx @ states[i] + self._Su @ U
            stats = PlanStats(
                time=time.perf_counter() - t1 + share,
                nodes=0,
                qp_solves=1 + int(soft),
                soft=soft,
                max_slack=slack,
                gap=0.0,
                n_neighbours=int(js.size),
                n_groups=int(b.size),
                overlaps=0,
            )
            plans.append(Plan(u=U.reshape(N, -1), x=x, objective=objective, status=status, stats=stats))
        return plans

    def _solve(self, i, x0, q, vel_rows, vel_lower, vel_upper, A, b, n_neighbours):
        """Hard QP, then the soft one if it has no solution: (U, status, soft, max_slack [m]).
        Agent ``i`` at the observed state ``x0`` (4,); the rest is its QP data.

        Soft, lexicographically (avoidance before cost, as SPEC §6 asks of our planner): first
        the smallest violation, one slack ``s_j ≥ 0`` [m] per neighbour shared by its N rows
        (``a_jk·U + s_j ≥ b_jk``): minimise ``Σ s_j + ½‖s‖² + 1e-4/2·‖U‖²`` (ProxQP, not
        preconditioned: it solved 15 of 15 recorded ones of the 20-agent circle at N = 40 so, 11
        with a near-LP regularisation, 0 preconditioned); then the
        original cost with every row of neighbour j relaxed by that ``s_j``. A single weighted
        QP (cost + ``w·Σ s``) was tried first: at w = 1e4 ProxQP reported most such QPs of the
        20-agent circle primal infeasible (they are feasible, LP-checked), at w = 1e3 the 4-agent
        swap collided (0.011 m) because the penalty lost to the goal cost.
        """
        p = self.params
        nU = self._nU
        G = np.concatenate([vel_rows, -vel_rows, -A])
        h = np.concatenate([vel_upper, -vel_lower, -b])
        ub = p.u_max - np.asarray(p.feedback_input_backoff).reshape(-1)  # the feedback's box
        lb = -ub
        init = None
        if self._prev[i] is not None:
            init = np.concatenate([self._prev[i][2:], self._prev[i][-2:]])
        U = self._qp(self._H, q, G, h, lb, ub, init)
        if U is not None:
            return U, PlanStatus.OPTIMAL, False, 0.0
        m = max(int(n_neighbours), 1)
        per = b.size // m
        E = np.kron(np.eye(m), np.ones((per, 1)))  # shape: (m·N, m), row -> its neighbour's slack
        Ps = np.diag(np.concatenate([np.full(nU, 1e-4), np.ones(m)]))
        qs = np.concatenate([np.zeros(nU), np.ones(m)])
        Gs = np.zeros((G.shape[0], nU + m))
        Gs[:, :nU] = G
        Gs[G.shape[0] - b.size :, nU:] = -E
        lbs = np.concatenate([lb, np.zeros(m)])
        ubs = np.concatenate([ub, np.full(m, np.inf)])
        x = self._qp(Ps, qs, Gs, h, lbs, ubs, None, compute_preconditioner=False, max_iter=4000)
        if x is None:
            box = np.full(nU, p.u_max)
            brake = brake_plan(p.model, x0, -box, box, p.horizon)  # as `jvo.Planner`'s last resort
            return brake, PlanStatus.SOFT_BRAKE, True, float("inf")
        slack = np.maximum(x[nU:], 0.0) + 1e-6
        h2 = np.concatenate([vel_upper, -vel_lower, -(b - E @ slack)])
        U = self._qp(self._H, q, G, h2, lb, ub, x[:nU])
        if U is None:  # the first stage's plan is feasible for the relaxed rows
            U = np.clip(x[:nU], lb, ub)
        return U, PlanStatus.SOFT_OPTIMAL, True, float(slack.max())

    @staticmethod
    def _qp(P, q, G, h, lb, ub, init, **options) -> np.ndarray | None:
        """ProxQP (dense, through qpsolvers): the solution, or None when none was found."""
        kw = {"eps_abs": 1e-7, "max_iter": 2000, **options}
        sol = qpsolvers.solve_problem(
            qpsolvers.Problem(P, q, G, h, lb=lb, ub=ub), solver="proxqp", initvals=init, backend="dense", **kw
        )
        if sol.found and sol.x is not None and np.all(np.isfinite(sol.x)):
            return np.clip(sol.x, lb, ub)
        return None
