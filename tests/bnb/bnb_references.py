"""Independent references for the bnb tests and `bench/bnb.py`.

* `fixed_sides_qp`: the QP with one chosen row per group enforced, by a QP solver other than bnb's
  ProxQP loop (DAQP through qpsolvers when installed, else ProxQP cold with tight tolerances);
* `brute_force`: the disjunctive optimum by enumerating every side combination;
* `scip_big_m`: SCIP (PySCIPOpt) on `bnb.to_big_m(prob)`; `gurobi_big_m` and `daqp_big_m` likewise.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass

import numpy as np

import bnb

try:  # DAQP is an exact active-set solver: the most independent reference available
    import daqp  # noqa: F401

    QP_SOLVER = "daqp"
except ImportError:  # pragma: no cover - depends on the environment
    QP_SOLVER = "proxqp"


@dataclass(frozen=True)
class Reference:
    """objective (inf if infeasible), x (None if infeasible), sides, seconds, nodes, status."""

    objective: float
    x: np.ndarray | None
    sides: np.ndarray | None
    seconds: float = 0.0
    nodes: int | None = None
    status: str = ""


def _qp_bounds(prob: bnb.DisjunctiveQP, rows: np.ndarray):
    enforce = np.zeros(prob.m, bool)
    enforce[prob.always_on] = True
    enforce[rows] = True
    return enforce


def fixed_sides_qp(prob: bnb.DisjunctiveQP, rows: np.ndarray) -> Reference:
    """min of the QP with the always-on rows and the given rows (int array) enforced."""
    import qpsolvers

    enforce = _qp_bounds(prob, rows)
    A, l, u = prob.A[enforce], prob.l[enforce], prob.u[enforce]
    hi, lo = np.isfinite(u), np.isfinite(l)
    G = np.vstack([A[hi], -A[lo]])
    h = np.concatenate([u[hi], -l[lo]])
    kwargs = {"eps_abs": 1e-11, "eps_rel": 0.0} if QP_SOLVER == "proxqp" else {}
    lb = np.where(np.isfinite(prob.lb), prob.lb, -1e20)
    ub = np.where(np.isfinite(prob.ub), prob.ub, 1e20)
    x = qpsolvers.solve_qp(
        prob.P.copy(),
        prob.q.copy(),
        G if G.size else None,
        h if G.size else None,
        lb=lb,
        ub=ub,
        solver=QP_SOLVER,
        **kwargs,
    )
    if x is None or prob.violation(x) > 1e-6:
        return Reference(math.inf, None, None)
    return Reference(prob.objective(x), x, None)


def brute_force(prob: bnb.DisjunctiveQP) -> Reference:
    """Enumerate every combination of sides (product of the group sizes: keep it small)."""
    best = Reference(math.inf, None, None)
    for combo in itertools.product(*[range(len(g)) for g in prob.groups]):
        rows = np.array([g[s] for g, s in zip(prob.groups, combo, strict=True)], dtype=np.int64)
        ref = fixed_sides_qp(prob, rows)
        if ref.objective < best.objective:
            best = Reference(ref.objective, ref.x, np.array(combo))
    return best


def _sides_from_binaries(big: bnb.BigM, y: np.ndarray) -> np.ndarray:
    return big.sides(y)


def _polished(prob, big, y, seconds, nodes, status):
    """Re-solve the QP at the sides the MIQP solver chose (removes its tolerances from the value)."""
    sides = _sides_from_binaries(big, y)
    rows = np.array([g[s] for g, s in zip(prob.groups, sides, strict=True)], dtype=np.int64)
    ref = fixed_sides_qp(prob, rows)
    return Reference(ref.objective, ref.x, sides, seconds, nodes, status)


def scip_big_m(
    prob: bnb.DisjunctiveQP, M: float = 1e4, time_limit: float = 600.0, threads: int = 1
) -> Reference:
    """SCIP on the big-M MIQP (quadratic objective through an epigraph variable)."""
    from pyscipopt import Model, quicksum

    big = bnb.to_big_m(prob, M)
    model = Model()
    model.hideOutput()
    model.setParam("limits/time", time_limit)
    model.setParam("limits/gap", 1e-9)
    model.setParam("parallel/maxnthreads", threads)
    nv = big.q.size
    inf = model.infinity()
    ys = [
        model.addVar(
            lb=big.lb[i] if np.isfinite(big.lb[i]) else -inf,
            ub=big.ub[i] if np.isfinite(big.ub[i]) else inf,
            vtype="B" if big.integer[i] else "C",
        )
        for i in range(nv)
    ]
    for r in range(big.A.shape[0]):
        nz = np.flatnonzero(big.A[r])
        expr = quicksum(float(big.A[r, j]) * ys[j] for j in nz)
        lo, hi = big.l[r], big.u[r]
        if np.isfinite(lo):
            model.addCons(expr >= float(lo))
        if np.isfinite(hi):
            model.addCons(expr <= float(hi))
    # objective through an epigraph on a separable form: P = F Fᵀ, w = Fᵀx, t ≥ ½‖w‖² + qᵀy
    # (SCIP's convexity checks and cuts are much cheaper on a diagonal quadratic than on dense P)
    n = big.n
    eig, vec = np.linalg.eigh(big.P[:n, :n])
    keep = eig > 1e-12 * max(1.0, float(eig.max(initial=0.0)))
    F = vec[:, keep] * np.sqrt(eig[keep])
    ws = [model.addVar(lb=-inf, ub=inf) for _ in range(F.shape[1])]
    for k, w in enumerate(ws):
        model.addCons(quicksum(float(F[j, k]) * ys[j] for j in range(n) if F[j, k] != 0.0) == w)
    t = model.addVar(lb=-inf, ub=inf)
    quad = quicksum(0.5 * w * w for w in ws)
    lin = quicksum(float(big.q[j]) * ys[j] for j in range(nv) if big.q[j] != 0.0)
    model.addCons(quad + lin <= t)
    model.setObjective(t + big.const, "minimize")
    t0 = time.perf_counter()
    model.optimize()
    seconds = time.perf_counter() - t0
    status = model.getStatus()
    if status == "infeasible":
        return Reference(math.inf, None, None, seconds, int(model.getNNodes()), status)
    if model.getNSols() == 0:
        return Reference(math.nan, None, None, seconds, int(model.getNNodes()), status)
    y = np.array([model.getVal(v) for v in ys])
    return _polished(prob, big, y, seconds, int(model.getNNodes()), status)


def gurobi_big_m(prob: bnb.DisjunctiveQP, M: float = 1e4, time_limit: float = 600.0) -> Reference:
    """Gurobi on the big-M MIQP; raises gurobipy.GurobiError when its size-limited licence refuses."""
    import gurobipy as gp

    big = bnb.to_big_m(prob, M)
    env = gp.Env(params={"OutputFlag": 0, "Threads": 1, "TimeLimit": time_limit, "MIPGap": 1e-9})
    model = gp.Model(env=env)
    nv = big.q.size
    y = model.addMVar(nv, lb=big.lb, ub=big.ub, vtype=np.where(big.integer, gp.GRB.BINARY, gp.GRB.CONTINUOUS))
    lo, hi = np.isfinite(big.l), np.isfinite(big.u)
    if lo.any():
        model.addMConstr(big.A[lo], y, ">=", big.l[lo])
    if hi.any():
        model.addMConstr(big.A[hi], y, "<=", big.u[hi])
    model.setMObjective(0.5 * big.P, big.q, big.const, sense=gp.GRB.MINIMIZE)
    t0 = time.perf_counter()
    model.optimize()
    seconds = time.perf_counter() - t0
    nodes = int(model.NodeCount)
    if model.Status == gp.GRB.INFEASIBLE:
        out = Reference(math.inf, None, None, seconds, nodes, "infeasible")
    elif model.SolCount == 0:
        out = Reference(math.nan, None, None, seconds, nodes, str(model.Status))
    else:
        out = _polished(prob, big, np.array(y.X), seconds, nodes, str(model.Status))
    model.dispose()
    env.dispose()
    return out


def daqp_big_m(prob: bnb.DisjunctiveQP, M: float = 1e4, ridge: float = 1e-9) -> Reference:
    """DAQP's mixed-integer mode (binary "sense" on the z bounds) on the big-M MIQP.

    DAQP wants a positive definite Hessian: the binaries get a `ridge` (it shifts the objective by
    at most ridge·n_bin/2; the reported objective is re-solved at DAQP's sides anyway).
    """
    import daqp

    big = bnb.to_big_m(prob, M)
    nv = big.q.size
    H = big.P.copy()
    H[np.diag_indices(nv)] += np.where(big.integer, ridge, 0.0)
    big_num = 1e30  # DAQP_INF
    bu = np.concatenate([big.ub, big.u])
    bl = np.concatenate([big.lb, big.l])
    bu = np.where(np.isfinite(bu), bu, big_num)
    bl = np.where(np.isfinite(bl), bl, -big_num)
    sense = np.zeros(bu.size, dtype=np.int32)
    sense[:nv][big.integer] = 16
    t0 = time.perf_counter()
    x, _, exitflag, info = daqp.solve(
        np.ascontiguousarray(H), big.q.copy(), np.ascontiguousarray(big.A), bu, bl, sense
    )
    seconds = time.perf_counter() - t0
    nodes = int(info.get("nodes", 0)) if isinstance(info, dict) else None
    if exitflag == -1:
        return Reference(math.inf, None, None, seconds, nodes, "infeasible")
    if exitflag < 1:
        return Reference(math.nan, None, None, seconds, nodes, f"exitflag {exitflag}")
    return _polished(prob, big, np.asarray(x), seconds, nodes, "optimal")
