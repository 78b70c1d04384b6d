"""Node relaxations: one ProxQP dense problem per `bnb.solve`, with only the row bounds changing.

The only module that imports proxsuite. OSQP names (P, q, A, l, u) come in; ProxSuite's
(H, g, C, l, u) are formed here, once, with the variable box appended to C as identity rows:

    C = [A; I]  (m + n, n),   l_C = [l_node; lb],   u_C = [u_node; ub].

The box is kept as rows rather than ProxQP's `box_constraints` because ProxQP 0.8.0 cannot
warm-start the box multipliers (`solve(x, y, z)` takes z of size n_in only), and warm starts that
drop them send it into long runs ending in false "primal infeasible" answers. Free grouped rows get
finite, loose bounds from interval arithmetic (never ±inf when the box is finite), so infeasibility
certificates stay meaningful. Since those bounds hold on the whole box, a node may solve over the
other rows only (`Relaxation.solve(..., rows=...)`): the same QP with far fewer constraints when
most groups are free, which is what the branch-and-bound does.
"""

from __future__ import annotations

import functools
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
    """A relaxation's answer.

    Attributes:
        status: how the solve ended (`QPStatus`).
        x: (n,) the point.
        z: (m + n,) multipliers in ProxQP's convention (positive on upper, negative on lower
            bounds; the last n for the box).
        iterations: ProxQP's iteration count (0 for the active-set method and the polish).
        seconds: the time spent inside ProxQP.
        exact: x solves its relaxation to round-off (the dual active-set method's or the
            polish's point, not a ProxQP iterate), so a leaf there needs no polish.
    """

    status: QPStatus
    x: np.ndarray
    z: np.ndarray
    iterations: int
    seconds: float
    exact: bool = False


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
        self._A = A
        self.eps_abs, self.max_iter, self.max_iter_in = eps_abs, max_iter, max_iter_in
        self._lC = np.concatenate([l0, lb])
        self._uC = np.concatenate([u0, ub])
        self._full = None  # the model over every row, built on the first call without `rows`
        self._sub = None  # (rows, model, l_C, u_C) of the last row subset, see `solve`

    @functools.cached_property
    def _C(self) -> np.ndarray:
        """(m + n, n) [A; I], built at the first ProxQP solve (most searches settle every node by
        the dual active-set method and never need it)."""
        return np.ascontiguousarray(np.vstack([self._A, np.eye(self.n)]))

    def _full_model(self):
        if self._full is None:
            n, m = self.n, self.m
            qp = proxqp.dense.QP(
                n, 0, m + n, False, proxqp.dense.HessianType.Dense, proxqp.dense.DenseBackend.PrimalDualLDLT
            )
            self._configure(qp.settings, self.eps_abs, self.max_iter)
            qp.init(self._H, self._g, None, None, self._C, self._lC, self._uC)
            self._full = qp
        return self._full

    def solve(
        self,
        l: np.ndarray,
        u: np.ndarray,
        warm: tuple[np.ndarray, np.ndarray] | None = None,
        eps_abs: float | None = None,
        max_iter: int | None = None,
        rows: np.ndarray | None = None,
        robust: bool = False,
    ) -> QPResult:
        """Solve with row bounds l, u (m,), warm-started from (x (n,), z (m + n,)) when given.

        `eps_abs` and `max_iter` (ProxQP outer iterations) override the defaults for this call.
        `rows` (k,) sorted int: solve over these rows of A only (the others are dropped, their
        multipliers are 0 in the result); a caller passes the rows whose bounds are not implied
        by the box, so the answer is the same and ProxQP works on k + n constraints instead of
        m + n. The model of the last `rows` is kept, so the stages of one node share it.
        `robust` runs a fresh model with the settings of `_configure(robust=True)`.
        """
        m, n = self.m, self.n
        if rows is None and not robust:
            qp, lC, uC = self._full_model(), self._lC, self._uC
            lC[:m] = l
            uC[:m] = u
            start_z = None if warm is None else warm[1]
        else:
            rows = np.arange(m) if rows is None else rows
            qp, lC, uC = self._subset(rows, robust)
            k = rows.size
            lC[:k] = l[rows]
            uC[:k] = u[rows]
            start_z = None if warm is None else np.concatenate([warm[1][rows], warm[1][m:]])
        qp.update(l=lC, u=uC)
        qp.settings.eps_abs = self.eps_abs if eps_abs is None else eps_abs
        qp.settings.max_iter = self.max_iter if max_iter is None else max_iter
        t0 = time.perf_counter()
        if warm is None:
            qp.settings.initial_guess = _IG.NO_INITIAL_GUESS
            qp.solve()
        else:
            qp.settings.initial_guess = _IG.WARM_START
            qp.solve(warm[0], None, start_z)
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
        x = r.x.copy()
        if rows is None:
            z = r.z.copy()
        else:
            z = np.zeros(m + n)
            z[rows] = r.z[: rows.size]
            z[m:] = r.z[rows.size :]
        if not (np.isfinite(x).all() and np.isfinite(z).all()):
            status = QPStatus.UNKNOWN
        return QPResult(status, x, z, int(r.info.iter), seconds)

    def _subset(self, rows: np.ndarray, robust: bool = False):
        """The ProxQP model over C = [A[rows]; I], built on first use and kept until `rows` changes
        (a `robust` one is built afresh each time)."""
        if not robust and self._sub is not None and np.array_equal(self._sub[0], rows):
            return self._sub[1:]
        n = self.n
        C = np.ascontiguousarray(np.vstack([self._C[rows], self._C[self.m :]]))
        qp = proxqp.dense.QP(
            n, 0, C.shape[0], False, proxqp.dense.HessianType.Dense, proxqp.dense.DenseBackend.PrimalDualLDLT
        )
        self._configure(qp.settings, self.eps_abs, self.max_iter, robust)
        lC = np.concatenate([self._lC[rows], self.lb])
        uC = np.concatenate([self._uC[rows], self.ub])
        qp.init(self._H, self._g, None, None, C, lC, uC)
        if not robust:
            self._sub = (rows.copy(), qp, lC, uC)
        return qp, lC, uC

    def _configure(self, s, eps_abs: float, max_iter: int, robust: bool = False) -> None:
        """ProxQP settings. The default ones (μ_in 1e-3, primal infeasibility solving) suit warm
        starts; on some feasible but thin relaxations they stall at a residual of ~1e-4, where the
        `robust` ones (μ_in 1e-2, no infeasibility solving), from a cold start, converge."""
        s.eps_abs, s.eps_rel, s.max_iter, s.verbose = eps_abs, 0.0, max_iter, False
        s.max_iter_in = self.max_iter_in
        s.check_duality_gap = True
        s.default_mu_in = 1e-2 if robust else 1e-3
        s.primal_infeasibility_solving = not robust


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

    P (n, n), q (n,), A (m, n), l, u (m,), lb, ub (n,); rtol: the relative size of a null-space
    eigenvalue and of a decrease that count. Looks for d = N w with N a basis of P's null space, d in the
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
