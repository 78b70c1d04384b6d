"""Dual active-set (Goldfarb–Idnani) solution of a node QP, warm-started from a parent's active set.

    min ½xᵀPx + qᵀx   s.t.   L ≤ G x ≤ U,   G = [A[rows]; I]  (the box as rows),   P ≻ 0.

With P = C Cᵀ (Cholesky, once per search) and w = Cᵀx this is the least-distance problem

    min ½‖w − w₀‖²   s.t.   L ≤ Y w ≤ U,   Y = G C⁻ᵀ,   w₀ = −C⁻¹q,

so a solve needs only rows of Y (precomputed for every row of A) and a QR factorisation
Nᵀ = Q R of the active rows N (signed: +Yᵢ for an upper bound, −Yᵢ for a lower one, right-hand
sides d). The method keeps a dual-feasible point: w minimises the Lagrangian of the active set,
whose rows are tight, with multipliers u ≥ 0. It then adds violated rows one at a time. For the
row p it adds (n_pᵀw > d_p), the step

    w ← w − t z,   u ← u − t r,   u_p ← u_p + t,    r = R⁻¹Qᵀn_p,   z = n_p − Nᵀr,

keeps the active rows tight and the Lagrangian stationary; t is the full step (row p tight,
t = (n_pᵀw − d_p)/‖z‖²) unless an active multiplier reaches 0 first (a partial step: that row
leaves). Every step raises the dual objective f(w) + u_p (n_pᵀw − d_p), a lower bound on the
node, so the solve can stop once it passes a cutoff (a node pruned by bound). When n_p lies in
span Nᵀ (z = 0) and r ≤ 0, no step helps: (1 on p, −r on the active rows) is a Farkas ray, the
nonnegative combination Σ yᵢnᵢ = 0 with Σ yᵢdᵢ < 0, and the node is infeasible.

Any dual-feasible start works; a child node differs from its parent by a few tightened rows, so
the parent's optimal active set is one, and a few steps settle the child. `DualActiveSet.solve`
takes it from the parent's multipliers (rows with z ≠ 0, thinned by a pivoted QR to independent
rows with u ≥ 0); without them it starts from the unconstrained minimiser. Pruning on what it
returns is the caller's job, after checking the certificate or the bound independently
(`bnb.bounds`).

Engines. The same method (Goldfarb–Idnani, with LDLᵀ updates) is DAQP's C solver (Arnström,
Bemporad & Axehill, IEEE TAC 2022). With the default engine ``"daqp"`` a search sets up one DAQP
workspace over every row of A and the box, and each solve only changes the bounds (rows not kept
are unbounded) and marks the parent's active rows as the warm start: about a tenth of the Python
method's time per node. Its optimum is checked here (every kept row within ``tol``) and returned
with DAQP's multipliers, which the callers verify through `bnb.bounds`. DAQP does not return a
Farkas ray; for a relaxation it reports infeasible, the ray comes from the elastic QP of the same
workspace (`DualActiveSet._daqp_ray`), and only when that one does not prove it (a few per cent of
the infeasible nodes of the dense scenes) from the Python method. ``"python"`` runs the Python
method alone (the only one that returns a `Basis` and stops at a cut-off).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from enum import Enum

import numpy as np
from scipy.linalg import blas, lapack, qr_delete

from .bounds import proves_infeasible
from .factors import cholesky_factors

try:
    import daqp as _daqp
except ImportError:  # pragma: no cover - daqp is a dependency; the Python method still works
    _daqp = None

ENGINES = ("daqp", "python")
"""Where `DualActiveSet.solve` runs: DAQP's C solver first (the Python method for what it leaves),
or the Python method alone."""

_DAQP_INF = 1e30  # DAQP's infinity: bounds at or beyond it are absent
_DAQP_PRIMAL_TOL = 1e-9  # DAQP adds a row violated by more; the answer is checked against `tol`
_DAQP_RHO_SOFT = 1e-9  # the weight 1/ρ of a soft row's squared violation (`_daqp_ray`)
_DAQP_OPTIMAL, _DAQP_SOFT_OPTIMAL, _DAQP_INFEASIBLE = 1, 2, -1  # DAQP's exit flags
_ACTIVE, _LOWER, _SOFT = 1, 2, 8  # DAQP's sense bits: a warm-start active row, on its lower bound; soft
_WARM_BITS = np.array([_ACTIVE | _LOWER, _ACTIVE], np.intc)  # a warm row's sense, by "on its upper bound"


def _limits(lo: np.ndarray, hi: np.ndarray, tol: float) -> np.ndarray:
    """The largest violation accepted on each row with bounds lo, hi (K,): tol (1 + |L| + |U|),
    infinite bounds counting 0."""
    lo0, hi0 = np.where(np.isfinite(lo), lo, 0.0), np.where(np.isfinite(hi), hi, 0.0)
    return tol * (1.0 + np.abs(lo0) + np.abs(hi0))


class ActiveSetStatus(Enum):
    """How a dual active-set solve ended."""

    SOLVED = "solved: primal feasible with multipliers of the right sign, exact to round-off"
    INFEASIBLE = "infeasible: z is a Farkas ray (verify it with bnb.bounds.proves_infeasible)"
    CUTOFF = "stopped once the dual objective passed the cutoff: (x, z) give a Lagrangian bound"
    FAILED = "no answer: step limit, or a step too ill-conditioned to take"


@dataclass(frozen=True, eq=False)
class ActiveSetResult:
    """x (n,); z (m + n,) multipliers in ProxQP's convention (positive on upper bounds, the last n
    for the box; the ray when INFEASIBLE); bound, the method's own dual value (not verified);
    steps, the adds and drops taken; ray_checked, whether `bnb.bounds.proves_infeasible`
    already accepted the ray for the very arrays the solve was given (A, l, u, lb, ub), so that
    a caller's check of it would repeat that call."""

    status: ActiveSetStatus
    x: np.ndarray
    z: np.ndarray
    bound: float
    steps: int
    basis: Basis | None = None
    ray_checked: bool = False


@dataclass(frozen=True, eq=False)
class Basis:
    """A solved active set to resume from: rows (k,) indices into [A; I] (m + n), their signs
    (+1 upper, −1 lower), multipliers u (k,) and right-hand sides d (k,), the thin QR factors
    Q (n, k), R (k, k) of their signed rows of Y, and the point w (n,) (module docstring)."""

    rows: np.ndarray
    sgn: np.ndarray
    u: np.ndarray
    d: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    w: np.ndarray


_qr_delete = getattr(qr_delete, "__wrapped__", qr_delete)
"""SciPy's Cython update itself: from SciPy 1.15 the public name wraps it in a batching layer that
costs four times the update (8 against 2 µs for a 40 × 20 factor)."""

_DEPENDENT = 1e-10
"""A row is taken as in the span of the active rows when its part outside is below this times its norm."""


class DualActiveSet:
    """The factor of P and the rows Y = [A; I] C⁻ᵀ of one search (module docstring).

    P (n, n) positive definite, q (n,), A (m, n). Raises `numpy.linalg.LinAlgError` when the
    Cholesky factorisation of P fails.
    """

    def __init__(self, P: np.ndarray, q: np.ndarray, A: np.ndarray, engine: str = "daqp"):
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
        n, m = P.shape[0], A.shape[0]
        self.n, self.m = n, m
        self.P, self.q, self.A = P, q, A
        _, Ci, _ = cholesky_factors(P)  # Ci: (n, n), C⁻¹; raises LinAlgError when P is not ≻ 0
        self._Ci = Ci
        self.box = np.arange(m, m + n)
        self.engine = engine if _daqp is not None else "python"
        self._model = None  # the DAQP workspace, set up at the first solve
        self._free_bounds = None  # (n + m,) DAQP's infinity, the template of `_daqp_bounds`
        self._iter_limit = None  # its iteration limit as last set

    # The rows of the Python method, computed at its first solve (most solves never need them).
    @functools.cached_property
    def Y(self) -> np.ndarray:
        """(m + n, n) rows [A; I] C⁻ᵀ."""
        return np.ascontiguousarray(np.vstack([self.A, np.eye(self.n)]) @ self._Ci.T)

    @functools.cached_property
    def norms(self) -> np.ndarray:
        """(m + n,) ‖Yᵢ‖."""
        return np.sqrt((self.Y * self.Y).sum(1))

    @functools.cached_property
    def Y2(self) -> np.ndarray:
        """Both sides of every row as "≤" rows: +Yᵢ w ≤ Uᵢ (first m + n), −Yᵢ w ≤ −Lᵢ (last m + n)."""
        return np.vstack([self.Y, -self.Y])

    @functools.cached_property
    def inv_norms2(self) -> np.ndarray:
        """(2 (m + n),) 1/‖Yᵢ‖ for both signed copies of every row (the rows of Y2)."""
        return np.tile(1.0 / np.maximum(self.norms, 1e-300), 2)

    @functools.cached_property
    def w0(self) -> np.ndarray:
        """(n,) w₀ = −C⁻¹q, the unconstrained minimiser in w."""
        return -(self._Ci @ self.q)

    @functools.cached_property
    def Ct_inv(self) -> np.ndarray:
        """C⁻ᵀ: x = C⁻ᵀ w."""
        return np.ascontiguousarray(self._Ci.T)

    def solve(
        self,
        l: np.ndarray,
        u: np.ndarray,
        lb: np.ndarray,
        ub: np.ndarray,
        rows: np.ndarray,
        warm_z: np.ndarray | None = None,
        warm_basis: Basis | None = None,
        cutoff: float = np.inf,
        max_steps: int = 200,
        tol: float = 1e-9,
        certify: bool = True,
    ) -> ActiveSetResult:
        """The QP over rows `rows` (k,) of A with bounds l, u (m,) and the box lb, ub (n,).

        With the ``"daqp"`` engine the solve runs in DAQP's C implementation of the same method
        (`_daqp_solve`, warm-started from the same active set); its answer is returned when it is
        optimal and meets every row within ``tol``. Otherwise (DAQP reports the relaxation
        infeasible, or fails) the Python method below runs: it alone produces the Farkas ray an
        infeasibility proof needs and the cut-off's early stop. ``certify=False`` skips it for an
        infeasible report and returns INFEASIBLE with a zero ray (for callers that prove nothing
        from it: dives and heuristics).

        Args:
            l, u: (m,) row bounds (only the entries of ``rows`` are read).
            lb, ub: (n,) the variable box.
            rows: (k,) sorted int indices of the rows of A kept.
            warm_z: (m + n,) multipliers whose nonzero entries give the starting active set
                (ProxQP's convention), or None; used when ``warm_basis`` does not apply.
            warm_basis: the `Basis` of a solve with the same bounds on its rows (a parent
                node's): the start when every one of its rows is among this solve's.
            cutoff: stop with CUTOFF once the dual objective (without P's constant) reaches it
                (the Python method; DAQP's optimum is returned whatever its value).
            max_steps: the most active-set changes before giving up with FAILED.
            tol: the largest violation of a row, relative to 1 + |L| + |U|.
            certify: whether an infeasible report needs the Python method's Farkas ray.
        """
        if self.engine == "daqp":
            bu, bl = self._daqp_bounds(l, u, lb, ub, rows)
            warm = self._warm_marks(bu, bl, warm_z, warm_basis)
            out = self._daqp_solve(bu, bl, warm, max_steps, tol)
            if out is not None and (out.status is ActiveSetStatus.SOLVED or not certify):
                return out
            if out is not None:  # infeasible by DAQP: the certificate from the elastic QP
                ray = self._daqp_ray(l, u, lb, ub, rows, bu, bl, warm)
                if ray is not None:
                    return ActiveSetResult(
                        ActiveSetStatus.INFEASIBLE, out.x, ray, np.inf, out.steps, ray_checked=True
                    )
        return self._python_solve(l, u, lb, ub, rows, warm_z, warm_basis, cutoff, max_steps, tol)

    def _daqp_solve(self, bu, bl, warm, max_steps, tol) -> ActiveSetResult | None:
        """The node QP by DAQP (`solve`) with bounds ``bu``, ``bl`` (`_daqp_bounds`) from the
        active set ``warm`` (`_warm_marks`): SOLVED (checked here: finite, every kept row and the
        box within ``tol``), INFEASIBLE as DAQP reports it (no ray), or None (anything else)."""
        n, m = self.n, self.m
        if bl.max() == np.inf or bu.min() == -np.inf:  # a kept row or the box holds nowhere
            return None
        model = self._workspace()
        if self._iter_limit != max_steps:  # (reading model.settings builds a dict)
            model.settings = {"iter_limit": int(max_steps)}
            self._iter_limit = max_steps
        sense = np.zeros(n + m, np.intc)
        if warm is not None:
            sense[warm[0]] = warm[1]
        model.update(bupper=bu, blower=bl, sense=sense)
        x, fval, flag, info = model.solve()
        steps = int(info["iterations"])
        if flag == _DAQP_INFEASIBLE:
            return ActiveSetResult(ActiveSetStatus.INFEASIBLE, x, np.zeros(m + n), np.inf, steps)
        if flag != _DAQP_OPTIMAL or not np.isfinite(fval) or not np.isfinite(x).all():
            return None
        # every kept row and the box within tol (DAQP's order: the box, then the rows of A)
        v = np.empty(n + m)
        v[:n] = x
        np.matmul(self.A, x, out=v[n:])
        viol = np.maximum(v - bu, bl - v)
        # every limit is at least tol: within tol everywhere passes without building them
        if viol.max() > tol and (viol > self._daqp_limits(bu, bl, tol)).any():
            return None
        lam = info["lam"]
        z = np.empty(m + n)  # ProxQP's order and sign: the rows of A, then the box; + on upper
        z[:m] = lam[n:]
        z[m:] = lam[:n]
        return ActiveSetResult(ActiveSetStatus.SOLVED, x, z, float(fval), steps)

    def _warm_marks(self, bu, bl, warm_z, warm_basis):
        """The warm start's active set in DAQP's terms: (indices into DAQP's n + m constraints,
        their ``sense`` bits), or None without a warm start. The rows of ``warm_basis``, else
        the entries of ``warm_z`` (m + n, ProxQP's order) that are nonzero relative to its
        largest, each on the side of its sign; only rows whose side is finite in ``bu``/``bl``
        (`_daqp_bounds`: the kept rows and the box)."""
        n, m = self.n, self.m
        if warm_basis is not None:
            start, up = warm_basis.rows, warm_basis.sgn > 0
        elif warm_z is not None:
            a = np.abs(warm_z)
            zmax = float(np.maximum.reduce(a)) if a.size else 0.0
            if not zmax > 0.0:
                return None
            start = (a > 1e-9 * zmax).nonzero()[0]
            up = warm_z[start] > 0.0
        else:
            return None
        if not start.size:
            return None
        j = start + n
        j[start >= m] -= n + m  # [A; I] indices → DAQP's (the box first)
        side = np.where(up, bu[j], -bl[j])  # the bound the row is active on, as an upper one
        ok = side < _DAQP_INF  # a kept row, that side finite
        if not ok.all():
            j, up = j[ok], up[ok]
        return j, _WARM_BITS[up.view(np.uint8)]

    def _daqp_limits(self, bu, bl, tol) -> np.ndarray:
        """`_limits` of the bounds in DAQP's form (n + m,): absent sides (±`_DAQP_INF`) count 0."""
        a, b = np.abs(bu), np.abs(bl)
        a[a >= _DAQP_INF] = 0.0
        b[b >= _DAQP_INF] = 0.0
        a += b
        a += 1.0
        a *= tol
        return a

    def _daqp_ray(self, l, u, lb, ub, rows, bu, bl, warm) -> np.ndarray | None:
        """A Farkas ray (m + n,) for the rows `rows` and the box, from the elastic QP, or None.
        ``bu``, ``bl``: the node's bounds in DAQP's form (`_daqp_bounds`); ``warm``: its start
        (`_warm_marks`).

        With every kept row soft, DAQP solves min f(x) + ‖s‖²/(2ρ) s.t. l ≤ A x + s ≤ u and the
        box (ρ = `_DAQP_RHO_SOFT`). Its row multipliers are −s/ρ: on an infeasible relaxation they
        grow as 1/ρ along the minimum-violation direction, and Σ zᵢaᵢ = −(Px + q + box terms)
        is negligible next to them, so z is a Farkas ray up to O(ρ). It is returned only when
        `bnb.bounds.proves_infeasible` accepts it for the node's own bounds ``l``, ``u`` and box
        (`ActiveSetResult.ray_checked`), with the box's multipliers −Aᵀz that make it an exact
        ray of [A; I].

        The elastic QP starts from the same active set as the node's solve (the parent's,
        `_warm_marks`): its optimum is unique (strictly convex in x and s), so the start changes
        only the path to it: on the recorded dense-scene problems it halved the iterations
        per ray (40 to 19), on the 20-agent circle's hardest ones it cut them from 73 to 14."""
        n, m = self.n, self.m
        model = self._workspace()
        sense = np.zeros(n + m, np.intc)
        sense[n + rows] = _SOFT
        if warm is not None:
            sense[warm[0]] |= warm[1]
        model.update(bupper=bu, blower=bl, sense=sense)
        _, _, flag, info = model.solve()
        if flag != _DAQP_SOFT_OPTIMAL:
            return None
        lam = info["lam"]
        z = np.zeros(m + n)
        z[rows] = lam[n + rows]
        if not proves_infeasible(self.A, l, u, lb, ub, z[:m]):  # z is 0 off `rows`
            return None
        z[m:] = -(self.A[rows].T @ z[rows])  # the box's part: [A; I]ᵀz = 0, as the Python ray
        return z

    def _daqp_bounds(self, l, u, lb, ub, rows):
        """(bupper, blower) (n + m,) in DAQP's order: the box first, then the rows of A (those not
        in ``rows`` unbounded), infinities as DAQP's."""
        n = self.n
        k = rows + n
        if self._free_bounds is None:
            self._free_bounds = np.full(n + self.m, _DAQP_INF)
        bu = self._free_bounds.copy()
        bl = -self._free_bounds
        bu[:n] = ub
        bl[:n] = lb
        bu[k] = u[rows]
        bl[k] = l[rows]
        np.minimum(bu, _DAQP_INF, out=bu)
        np.maximum(bl, -_DAQP_INF, out=bl)
        return bu, bl

    def _workspace(self):
        """The DAQP workspace over every row of A and the box (set up once, bounds set per solve)."""
        if self._model is None:
            n, m = self.n, self.m
            model = _daqp.Model()
            # writable copies (DAQP's memoryviews refuse read-only buffers), kept alive here:
            # DAQP reads them through pointers
            self._setup_arrays = tuple(
                np.array(a, dtype=np.float64, order="C") for a in (self.P, self.q, self.A)
            )
            P, q, A = self._setup_arrays
            soft = np.zeros(n + m, np.intc)
            soft[n:] = _SOFT  # rows that may be soft: DAQP sizes its workspace for them here
            flag, _ = model.setup(P, q, A, np.full(n + m, _DAQP_INF), np.full(n + m, -_DAQP_INF), soft)
            if flag < 0:
                raise np.linalg.LinAlgError(f"DAQP could not set up the QP (exit flag {flag})")
            model.settings = {"primal_tol": _DAQP_PRIMAL_TOL, "eps_prox": 0.0, "rho_soft": _DAQP_RHO_SOFT}
            self._model = model
        return self._model

    def _python_solve(self, l, u, lb, ub, rows, warm_z, warm_basis, cutoff, max_steps, tol):
        """The Python method (`solve`; module docstring), the only one that returns Farkas rays,
        cut-offs and a `Basis`."""
        n = self.n
        idx = np.concatenate([rows, self.box])
        K = idx.size
        Y2 = self.Y2[np.concatenate([idx, idx + (self.m + n)])]  # shape: (2K, n), signed rows
        Y = Y2[:K]
        lo = np.concatenate([l[rows], lb])
        hi = np.concatenate([u[rows], ub])
        if (lo == np.inf).any() or (hi == -np.inf).any():
            return self._result(ActiveSetStatus.FAILED, self.w0, None, idx, -np.inf, 0)
        limit = _limits(lo, hi, tol)
        nrm = self.norms[idx]
        d2 = np.concatenate([hi, -lo])  # right-hand sides of the signed rows
        c2 = d2 + np.concatenate([limit, limit])
        inv2 = self.inv_norms2[np.concatenate([idx, idx + (self.m + n)])]
        st = _State(n, self.w0)
        if not (warm_basis is not None and st.resume(warm_basis, idx, lo, hi)) and warm_z is not None:
            st.start(Y, lo, hi, warm_z[idx])
        steps = 0
        while True:
            # the signed row whose violation beyond the tolerance is largest per unit of ‖Yᵢ‖
            score = (Y2 @ st.w - c2) * inv2
            p2 = int(np.argmax(score))
            if not score[p2] > 0.0:
                return self._finish(st, Y, lo, hi, limit, idx, steps)
            p, s_p = (p2, 1.0) if p2 < K else (p2 - K, -1.0)
            d_p = float(d2[p2])
            n_p = Y2[p2]
            u_p = 0.0
            while True:
                steps += 1
                if steps > max_steps:
                    return self._result(ActiveSetStatus.FAILED, st.w, None, idx, -np.inf, steps)
                h, z, zn = st.project(n_p, nrm[p])
                r = st.solve_r(h)
                slack = float(n_p @ st.w) - d_p
                t1 = slack / (zn * zn) if zn > _DEPENDENT * nrm[p] else np.inf
                k = st.k
                t2, drop = np.inf, -1
                if k:
                    pos = r > 1e-12 * max(1.0, float(np.abs(r).max()))
                    ratio = np.divide(st.u[:k], r, out=np.full(k, np.inf), where=pos)
                    drop = int(np.argmin(ratio))
                    t2 = float(ratio[drop])
                    if t2 == np.inf:
                        drop = -1
                if t1 == np.inf and t2 == np.inf:
                    ray = np.zeros(idx.size)
                    ray[st.act[:k]] = st.sgn[:k] * np.maximum(-r, 0.0)
                    ray[p] += s_p
                    return self._result(ActiveSetStatus.INFEASIBLE, st.w, ray, idx, np.inf, steps)
                t = min(t1, t2)
                if t1 < np.inf:
                    st.w -= t * z
                st.u[:k] -= t * r
                u_p += t
                if t2 < t1:
                    st.drop(drop)
                    if cutoff < np.inf and st.dual_value(u_p, float(n_p @ st.w) - d_p) >= cutoff:
                        return self._cutoff(st, idx, (p, s_p, u_p), d_p, n_p, steps)
                    continue
                st.add(p, s_p, d_p, u_p, h, z, zn)
                break
            if cutoff < np.inf and st.dual_value(0.0, 0.0) >= cutoff:
                return self._cutoff(st, idx, None, 0.0, None, steps)

    # -- results -----------------------------------------------------------------------------------
    def _finish(self, st, Y, lo, hi, limit, idx, steps) -> ActiveSetResult:
        """Recompute w and u from the final active set (removing the drift of the updates) and
        check them: feasible rows, multipliers of the right sign."""
        k = st.k
        if k:
            N = st.sgn[:k, None] * Y[st.act[:k]]
            d = st.d[:k]
            R = st.R[:k, :k]
            rhs = st.Q[:, :k].T @ self.w0 - blas.dtrsv(R, d, trans=1)
            u = blas.dtrsv(R, rhs)
            w = self.w0 - N.T @ u
            if (u < -1e-9 * max(1.0, float(np.abs(u).max()))).any():
                return self._result(ActiveSetStatus.FAILED, st.w, None, idx, -np.inf, steps)
            v = Y @ w
            if (np.maximum(v - hi, lo - v) > limit).any():
                return self._result(ActiveSetStatus.FAILED, st.w, None, idx, -np.inf, steps)
            st.w, st.u[:k] = w, u
        z = np.zeros(idx.size)
        z[st.act[:k]] = st.sgn[:k] * st.u[:k]
        basis = Basis(
            idx[st.act[:k]],
            st.sgn[:k].copy(),
            st.u[:k].copy(),
            st.d[:k].copy(),
            st.Q[:, :k].copy(),
            st.R[:k, :k].copy(),
            st.w,
        )
        out = self._result(ActiveSetStatus.SOLVED, st.w, z, idx, st.dual_value(0.0, 0.0), steps)
        return ActiveSetResult(out.status, out.x, out.z, out.bound, steps, basis)

    def _cutoff(self, st, idx, pending, d_p, n_p, steps) -> ActiveSetResult:
        k = st.k
        z = np.zeros(idx.size)
        z[st.act[:k]] = st.sgn[:k] * st.u[:k]
        bound = st.dual_value(0.0, 0.0)
        if pending is not None:
            p, s_p, u_p = pending
            z[p] += s_p * u_p
            bound = st.dual_value(u_p, float(n_p @ st.w) - d_p)
        return self._result(ActiveSetStatus.CUTOFF, st.w, z, idx, bound, steps)

    def _result(self, status, w, z_local, idx, bound, steps) -> ActiveSetResult:
        z = np.zeros(self.m + self.n)
        if z_local is not None:
            z[idx] = z_local
        return ActiveSetResult(status, self.Ct_inv @ w, z, float(bound), steps)


class _State:
    """The active set (local row indices `act`, signs `sgn`, multipliers `u`, first k entries),
    the thin QR factors of its rows Nᵀ = Q R, and the point w."""

    def __init__(self, n: int, w0: np.ndarray):
        self.n, self.k = n, 0
        self.w0, self.w = w0, w0.copy()
        self.act = np.zeros(n, np.int64)
        self.sgn = np.zeros(n)
        self.u = np.zeros(n)
        self.d = np.zeros(n)
        self.Q = np.zeros((n, n))
        self.R = np.zeros((n, n))

    def start(self, Y, lo, hi, z) -> None:
        """Warm start from multipliers z (K,): the rows with z ≠ 0, independent and with u ≥ 0."""
        zmax = float(np.abs(z).max(initial=0.0))
        if zmax == 0.0:
            return
        cand = np.flatnonzero(np.abs(z) > 1e-9 * zmax)
        sgn = np.where(z[cand] > 0, 1.0, -1.0)
        d = np.where(sgn > 0, hi[cand], -lo[cand])
        ok = np.isfinite(d)
        cand, sgn, d = cand[ok], sgn[ok], d[ok]
        for _ in range(4):
            if cand.size == 0:
                return
            N = sgn[:, None] * Y[cand]  # shape: (c, n)
            qr, piv, tau, _, info = lapack.dgeqp3(np.asfortranarray(N.T))
            if info != 0:
                return
            diag = np.abs(np.diag(qr))
            rank = int(np.count_nonzero(diag > _DEPENDENT * diag[0])) if diag.size else 0
            keep = piv[:rank] - 1  # dgeqp3's pivots are 1-based
            Q, _, info = lapack.dorgqr(qr[:, :rank], tau[:rank])
            if info != 0 or rank == 0:
                return
            R = np.triu(qr[:rank, :rank])
            dk = d[keep]
            u = blas.dtrsv(R, Q.T @ self.w0 - blas.dtrsv(R, dk, trans=1))
            if (u > 0).all():
                k = rank
                self.k = k
                self.act[:k], self.sgn[:k], self.u[:k], self.d[:k] = cand[keep], sgn[keep], u, dk
                self.Q[:, :k], self.R[:k, :k] = Q, R
                self.w = self.w0 - (sgn[keep, None] * Y[cand[keep]]).T @ u
                return
            cand, sgn, d = cand[keep][u > 0], sgn[keep][u > 0], dk[u > 0]

    def resume(self, basis: Basis, idx, lo, hi) -> bool:
        """Start from `basis` if its rows are among idx (K,) with the same bounds; else False."""
        k = basis.rows.size
        local = np.searchsorted(idx, basis.rows)
        if k == 0:
            return True
        if local[-1] >= idx.size or not np.array_equal(idx[local], basis.rows):
            return False
        if not np.array_equal(np.where(basis.sgn > 0, hi[local], -lo[local]), basis.d):
            return False
        self.k = k
        self.act[:k], self.sgn[:k], self.u[:k], self.d[:k] = local, basis.sgn, basis.u, basis.d
        self.Q[:, :k], self.R[:k, :k] = basis.Q, basis.R
        self.w = basis.w.copy()
        return True

    def project(self, n_p, norm: float):
        """(h = Qᵀn_p, z = n_p − Q h, ‖z‖), reorthogonalised once when the first pass cancels
        more than half of ‖n_p‖² (``norm`` = ‖n_p‖)."""
        k = self.k
        if k == 0:
            return np.zeros(0), n_p.copy(), float(norm)
        Q = self.Q[:, :k]
        h = Q.T @ n_p
        z = n_p - Q @ h
        zz = float(z @ z)
        if zz < 0.5 * norm * norm:  # cancellation: orthogonalise again ("twice is enough")
            h2 = Q.T @ z
            z -= Q @ h2
            h += h2
            zz = float(z @ z)
        return h, z, zz**0.5

    def solve_r(self, h):
        return blas.dtrsv(self.R[: self.k, : self.k], h) if self.k else h

    def add(self, p, s_p, d_p, u_p, h, z, zn) -> None:
        k = self.k
        self.Q[:, k] = z / zn
        self.R[:k, k] = h
        self.R[k, k] = zn
        self.R[k, :k] = 0.0
        self.act[k], self.sgn[k], self.u[k], self.d[k] = p, s_p, u_p, d_p
        self.k = k + 1

    def drop(self, j: int) -> None:
        k = self.k
        Q, R = _qr_delete(self.Q[:, :k], self.R[:k, :k], j, which="col", check_finite=False)
        k -= 1
        self.Q[:, :k], self.R[:k, :k] = Q[:, :k], R[:k, :k]
        for arr in (self.act, self.sgn, self.u, self.d):
            arr[j:k] = arr[j + 1 : k + 1]
        self.k = k

    def dual_value(self, u_p: float, slack_p: float) -> float:
        """The Lagrangian at w: f(w) + u_p (n_pᵀw − d_p), f(w) = ½‖w − w₀‖² − ½‖w₀‖² (active rows tight)."""
        dw = self.w - self.w0
        return 0.5 * float(dw @ dw) - 0.5 * float(self.w0 @ self.w0) + u_p * slack_p
