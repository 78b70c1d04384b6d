"""Reference optimum of a `bnb.BigM` MIQP with SCIP (PySCIPOpt), independent of bnb's search."""

import numpy as np


def scip_objective(big, *, gap=1e-9, time_limit=120.0) -> float:
    """Optimal objective (constant included) of ``big`` by SCIP; raises if SCIP is not optimal."""
    import pyscipopt

    m = pyscipopt.Model()
    m.hideOutput()
    m.setParam("limits/gap", gap)
    m.setParam("limits/absgap", 1e-10)
    m.setParam("limits/time", time_limit)
    m.setParam("numerics/feastol", 1e-9)
    nvar = big.q.size
    y = []
    for i in range(nvar):
        lb = None if not np.isfinite(big.lb[i]) else float(big.lb[i])
        ub = None if not np.isfinite(big.ub[i]) else float(big.ub[i])
        y.append(m.addVar(lb=lb, ub=ub, vtype="B" if big.integer[i] and lb == 0 and ub == 1
                          else ("I" if big.integer[i] else "C")))
    for r in range(big.A.shape[0]):
        nz = np.flatnonzero(big.A[r])
        expr = pyscipopt.quicksum(float(big.A[r, c]) * y[c] for c in nz)
        if np.isfinite(big.l[r]) and np.isfinite(big.u[r]) and big.l[r] == big.u[r]:
            m.addCons(expr == float(big.l[r]))
            continue
        if np.isfinite(big.l[r]):
            m.addCons(expr >= float(big.l[r]))
        if np.isfinite(big.u[r]):
            m.addCons(expr <= float(big.u[r]))
    t = m.addVar(lb=None, ub=None)
    rows, cols = np.nonzero(big.P)
    quad = pyscipopt.quicksum(0.5 * float(big.P[i, j]) * y[i] * y[j] for i, j in zip(rows, cols,
                                                                                       strict=True))
    lin = pyscipopt.quicksum(float(big.q[i]) * y[i] for i in np.flatnonzero(big.q))
    m.addCons(quad + lin <= t)
    m.setObjective(t, "minimize")
    m.optimize()
    if m.getStatus() != "optimal":
        raise RuntimeError(f"SCIP status {m.getStatus()}")
    return float(m.getObjVal()) + float(big.const)
