"""The soft problem of SPEC §6: what an agent flies when no side choice is feasible.

Every grouped row of group g gets two non-negative slacks shared by the group's rows,

    n_m · Lv Su_k U + s_risk,g + s_geom,g ≥ l_m,     0 ≤ s_risk,g ≤ max_m g_m,   0 ≤ s_geom,g,

with the penalty ``w_g (s_risk,g + 10 · s_geom,g) + ½ ρ (s_risk,g² + s_geom,g²)``.
``s_risk`` gives up the chance tightening (the margin ``g`` of SPEC §4) and is used before
``s_geom``, which gives up the velocity obstacle itself; both are cheaper at far horizon steps
and for neighbours whose closest approach is far in time:
``w_g = soft_weight / ((k_g + 1)(1 + ttc_g / 1 s))``. Only one row per group has to hold, so one
pair of slacks per group suffices. Units: the rows have unit normals, so slacks are in m/s
(m for polygon edges). The planner solves this problem only when the hard one has no solution,
so the weights need not be exact-penalty large; they are kept moderate (and the small quadratic
term ρ present) because ProxQP, an augmented-Lagrangian method, converges poorly on
nearly-linear objectives with 1e6-sized gradients.

Polygon groups get the risk slack only (``s_geom = 0``): a static obstacle does not move out of
the way, and with moderate weights a soft plan would rather cut a corner than brake (measured on
the corridor: 0.16 m into the wall at 5 m/s). Their rows may lose the chance tightening, never the
inflated geometry; when even that is impossible the soft problem is infeasible and the planner
brakes (`jvo.planner`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

import bnb

from .params import Params

__all__ = ["SoftProblem", "soften", "GEOMETRY_FACTOR"]

GEOMETRY_FACTOR = 10.0
_SLACK_RIDGE = 10.0
_MAX_SLACK = 100.0  # [m/s or m] finite box for the geometry slack (velocities differ by < 30 m/s)


@dataclasses.dataclass(frozen=True, eq=False)
class SoftProblem:
    """The softened QP over ``[U; s_risk; s_geom]`` and how to split its solution."""

    qp: bnb.DisjunctiveQP
    n_u: int
    n_groups: int
    first: np.ndarray | None = None  # (G,) bool: the group constrains the first predicted step

    def split(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        """(U, largest total slack of a group [m/s, m for polygon edges])."""
        U, largest, _ = self.split_first(x)
        return U, largest

    def split_first(self, x: np.ndarray) -> tuple[np.ndarray, float, float]:
        """(U, largest slack of any group, largest slack of a first-step group): the second is
        how close the step that is applied came to its rows ("how close each soft step came",
        SPEC §6); far-step slacks are cheap by design and often large."""
        U = x[: self.n_u]
        s = np.maximum(x[self.n_u :].reshape(2, self.n_groups).sum(axis=0), 0.0)
        first = s[self.first] if self.first is not None else s
        return U, float(s.max(initial=0.0)), float(first.max(initial=0.0))


def soften(prob, params: Params) -> SoftProblem:
    """The soft version of an `jvo.planner.AgentProblem` (SPEC §6)."""
    qp = prob.qp
    n_u = qp.P.shape[0]
    G = prob.group_step.size
    weights = params.soft_weight / ((prob.group_step + 1.0) * (1.0 + prob.ttc))  # shape: (G,)
    P = np.zeros((n_u + 2 * G, n_u + 2 * G))
    P[:n_u, :n_u] = qp.P
    P[n_u:, n_u:] = _SLACK_RIDGE * np.eye(2 * G)
    q = np.concatenate([qp.q, weights, GEOMETRY_FACTOR * weights])
    n_rows = qp.A.shape[0]
    A = np.zeros((n_rows, n_u + 2 * G))
    A[:, :n_u] = qp.A
    R = prob.group_ptr[-1]
    grouped = prob.n_always + np.arange(R)
    owner = np.repeat(np.arange(G), np.diff(prob.group_ptr))
    A[grouped, n_u + owner] = 1.0
    A[grouped, n_u + G + owner] = 1.0
    lb = np.concatenate([qp.lb, np.zeros(2 * G)])
    geom_max = np.where(prob.group_obstacle >= 0, 0.0, _MAX_SLACK)  # shape: (G,)
    ub = np.concatenate([qp.ub, prob.group_max(prob.backoff), geom_max])
    groups = bnb.Groups(grouped, prob.group_ptr)
    soft = bnb.DisjunctiveQP(P, q, A, qp.l, qp.u, groups, lb=lb, ub=ub, const=qp.const)
    return SoftProblem(qp=soft, n_u=n_u, n_groups=G, first=prob.group_step == 0)
