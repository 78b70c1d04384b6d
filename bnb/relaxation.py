"""Node relaxations: one ProxQP dense problem per `bnb.solve`, with only the row bounds changing.

The only module that imports proxsuite. OSQP names (P, q, A, l, u) come in; ProxSuite's
(H, g, C, l, u) are formed here, once, with the variable box appended to C as identity rows:

    C = [A; I]  (m + n, n),   l_C = [l_node; lb],   u_C = [u_node; ub].

The box is kept as rows rather than ProxQP's `box_constraints` because ProxQP 0.8.0 cannot
warm-start the box multipliers (`solve(x, y, z)` takes z of size n_in only), and warm starts that
drop them send it into long runs ending in false "primal infeasible" answers. Free grouped rows get
finite, loose bounds from interval arithmetic (never ±inf when the box is finite), so infeasibility
certificates stay meaningful.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import Enum

import numpy as np
from proxsuite import proxqp
from scipy.optimize import linprog

_IG = proxqp.InitialGuess
_OUT = proxqp.QPSolverOutput


class QPStatus(Enum):
    """Outcome of one relaxation solve."""

    SOLVED = "solved to the requested accuracy"
    INFEASIBLE = "primal infeasible (ProxQP's certificate; verify before pruning)"
    UNBOUNDED = "dual infeasible: the relaxation is unbounded below"
    UNKNOWN = "iteration limit or numerical trouble: neither solved nor proven infeasible"


@dataclass(frozen=True, eq=False)
class QPResult:
    """x (n,), z (m + n,) ProxQP multipliers (positive on upper, negative on lower bounds; the last
    n for the box), the iteration count and the seconds spent inside ProxQP."""

    status: QPStatus
    x: np.ndarray
    z: np.ndarray
    iterations: int
    seconds: float


class Relaxation:
    """Reusable ProxQP model of min ½xᵀPx + qᵀx s.t. l ≤ A x ≤ u, lb ≤ x ≤ ub, bounds per call.

    P (n, n), q (n,), A (m, n), lb, ub (n,). `eps_abs` is ProxQP's absolute tolerance at nodes;
    `max_iter` its iteration limit (hitting it gives `QPStatus.UNKNOWN`).
    """

    def __init__(
        self, P, q, A, lb, ub, l0, u0, *, eps_abs: float = 1e-7, max_iter: int = 200, max_iter_in: int = 30
    ):
        n, m = P.shape[0], A.shape[0]
        self.n, self.m = n, m
        self.lb, self.ub = lb, ub
        self._H, self._g = np.ascontiguousarray(P), np.ascontiguousarray(q)
        self._C = np.ascontiguousarray(np.vstack([A, np.eye(n)]))
        self._qp = proxqp.dense.QP(
            n, 0, m + n, False, proxqp.dense.HessianType.Dense, proxqp.dense.DenseBackend.PrimalDualLDLT
        )
        s = self._qp.settings
        s.eps_abs, s.eps_rel, s.max_iter, s.verbose = eps_abs, 0.0, max_iter, False
        s.max_iter_in = max_iter_in
        s.check_duality_gap = True
        s.default_mu_in = 1e-3
        s.primal_infeasibility_solving = True
        self.eps_abs, self.max_iter = eps_abs, max_iter
        self._lC = np.concatenate([l0, lb])
        self._uC = np.concatenate([u0, ub])
        self._qp.init(self._H, self._g, None, None, self._C, self._lC, self._uC)

    def solve(
        self,
        l: np.ndarray,
        u: np.ndarray,
        warm: tuple[np.ndarray, np.ndarray] | None = None,
        eps_abs: float | None = None,
        max_iter: int | None = None,
    ) -> QPResult:
        """Solve with row bounds l, u (m,), warm-started from (x (n,), z (m + n,)) when given.

        `eps_abs` and `max_iter` (ProxQP outer iterations) override the defaults for this call.
        """
        m = self.m
        lC, uC = self._lC, self._uC
        lC[:m] = l
        uC[:m] = u
        qp = self._qp
        qp.update(l=lC, u=uC)
        qp.settings.eps_abs = self.eps_abs if eps_abs is None else eps_abs
        qp.settings.max_iter = self.max_iter if max_iter is None else max_iter
        t0 = time.perf_counter()
        if warm is None:
            qp.settings.initial_guess = _IG.NO_INITIAL_GUESS
            qp.solve()
        else:
            qp.settings.initial_guess = _IG.WARM_START
            qp.solve(warm[0], None, warm[1])
        seconds = time.perf_counter() - t0
        r = qp.results
        out = r.info.status
        if out == _OUT.PROXQP_SOLVED:
            status = QPStatus.SOLVED
        elif out == _OUT.PROXQP_PRIMAL_INFEASIBLE:
            status = QPStatus.INFEASIBLE
        elif out == _OUT.PROXQP_DUAL_INFEASIBLE:
            status = QPStatus.UNBOUNDED
        else:
            status = QPStatus.UNKNOWN
        x, z = r.x.copy(), r.z.copy()
        if not (np.isfinite(x).all() and np.isfinite(z).all()):
            status = QPStatus.UNKNOWN
        return QPResult(status, x, z, int(r.info.iter), seconds)


def lp_feasible(
    A: np.ndarray, l: np.ndarray, u: np.ndarray, lb: np.ndarray, ub: np.ndarray, tol: float = 1e-9
) -> bool | None:
    """Is {x : l ≤ A x ≤ u, lb ≤ x ≤ ub} non-empty? An independent check (HiGHS through scipy).

    A (m, n); returns None when HiGHS gives no verdict. Rows are loosened by `tol`.
    """
    n = A.shape[1]
    lo_rows, hi_rows = np.isfinite(l), np.isfinite(u)
    A_ub = np.vstack([A[hi_rows], -A[lo_rows]])
    b_ub = np.concatenate([u[hi_rows] + tol, -l[lo_rows] + tol])
    bounds = np.column_stack([np.where(np.isfinite(lb), lb, -np.inf), np.where(np.isfinite(ub), ub, np.inf)])
    res = linprog(
        np.zeros(n),
        A_ub=A_ub if A_ub.size else None,
        b_ub=b_ub if A_ub.size else None,
        bounds=bounds,
        method="highs",
    )
    if res.status == 0:
        return True
    if res.status == 2:
        return False
    return None


def lp_unbounded(P, q, A, l, u, lb, ub, rtol: float = 1e-9) -> bool:
    """Does ½xᵀPx + qᵀx decrease without bound along a recession direction of the polyhedron?

    A (m, n), l, u (m,), lb, ub (n,). Looks for d = N w with N a basis of P's null space, d in the
    recession cone (A_r d ≥ 0 where l_r is finite, ≤ 0 where u_r is finite, d_i ≥ 0 where lb_i is
    finite, ≤ 0 where ub_i is finite), |w| ≤ 1, and qᵀd < 0. Only meaningful on a feasible
    polyhedron.
    """
    eig, vec = np.linalg.eigh(P)
    N = vec[:, eig <= rtol * max(1.0, float(np.abs(eig).max()))]
    if N.shape[1] == 0:
        return False
    G = (
        np.vstack(
            [
                -A[np.isfinite(l)],
                A[np.isfinite(u)],
                -np.eye(P.shape[0])[np.isfinite(lb)],
                np.eye(P.shape[0])[np.isfinite(ub)],
            ]
        )
        @ N
    )
    c = q @ N
    res = linprog(
        c,
        A_ub=G if G.size else None,
        b_ub=np.zeros(G.shape[0]) if G.size else None,
        bounds=[(-1.0, 1.0)] * N.shape[1],
        method="highs",
    )
    return bool(res.status == 0 and res.fun < -rtol * max(1.0, float(np.abs(q).max())))
