"""The paper's big-M MIQP of a disjunctive QP, in a solver-neutral form.

Variables y = (x, z): x (n,) continuous in the box, z (n_bin,) binary, one per grouped row r:

    l_r − A_r x ≤ M (1 − z_r)   ⇔   A_r x − M z_r ≥ l_r − M       (when l_r is finite)
    A_r x − u_r ≤ M (1 − z_r)   ⇔   A_r x + M z_r ≤ u_r + M       (when u_r is finite)
    Σ_{r ∈ G} z_r ≥ 1                                               (per group G)

plus the always-on rows unchanged. z_r = 1 forces row r to hold; the formulation is exact when M is
at least `M_required` (the largest violation any grouped row can reach on the box).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ._errors import BnBError
from .problem import DisjunctiveQP, row_ranges

logger = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class BigM:
    """min ½ yᵀPy + qᵀy + const  s.t.  l ≤ A y ≤ u,  lb ≤ y ≤ ub,  y_i integer where `integer[i]`.

    Shapes: P (n + n_bin, n + n_bin), q, lb, ub, integer (n + n_bin,), A (m_big, n + n_bin),
    l, u (m_big,). `n` is the number of original variables; `binary_rows` (n_bin,) is the row of
    the original A that each binary switches on and `binary_group` (n_bin,) its group; `M` the
    constant used and `M_required` the smallest M that keeps the formulation exact on the box
    (inf if the box does not bound some grouped row).
    """

    P: np.ndarray
    q: np.ndarray
    const: float
    A: np.ndarray
    l: np.ndarray
    u: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    integer: np.ndarray
    n: int
    binary_rows: np.ndarray
    binary_group: np.ndarray
    M: float
    M_required: float

    def sides(self, y: np.ndarray) -> np.ndarray:
        """(n_groups,) side per group (position in the group) of the largest binary in y."""
        z = y[self.n :]
        n_groups = int(self.binary_group.max()) + 1 if self.binary_group.size else 0
        out = np.zeros(n_groups, np.int64)
        starts = np.searchsorted(self.binary_group, np.arange(n_groups))
        for g in range(n_groups):
            stop = starts[g + 1] if g + 1 < n_groups else z.size
            out[g] = int(np.argmax(z[starts[g] : stop]))
        return out


def to_big_m(prob: DisjunctiveQP, M: float = 1e4) -> BigM:
    """Build the big-M MIQP of `prob` (see module docstring)."""
    if not (np.isfinite(M) and M > 0):
        raise BnBError(f"M must be a positive finite number, got {M}")
    n, rows = prob.n, prob.group_rows
    nb = rows.size
    binary_group = np.repeat(np.arange(prob.n_groups), np.diff(prob.group_ptr))
    Ar, lr, ur = prob.A[rows], prob.l[rows], prob.u[rows]
    amin, amax = row_ranges(Ar, prob.lb, prob.ub)
    need = np.concatenate([(lr - amin)[np.isfinite(lr)], (amax - ur)[np.isfinite(ur)], [0.0]])
    M_required = float(need.max())
    if M < M_required:
        logger.warning(
            "big-M %.3g is smaller than %.3g, the largest violation a grouped row reaches on the "
            "box: the MIQP cuts off points of the disjunctive QP",
            M,
            M_required,
        )
    eye = np.eye(nb)
    blocks_A, blocks_l, blocks_u = [], [], []
    ao = prob.always_on
    blocks_A.append(np.hstack([prob.A[ao], np.zeros((ao.size, nb))]))
    blocks_l.append(prob.l[ao])
    blocks_u.append(prob.u[ao])
    lo = np.flatnonzero(np.isfinite(lr))
    blocks_A.append(np.hstack([Ar[lo], -M * eye[lo]]))
    blocks_l.append(lr[lo] - M)
    blocks_u.append(np.full(lo.size, np.inf))
    hi = np.flatnonzero(np.isfinite(ur))
    blocks_A.append(np.hstack([Ar[hi], M * eye[hi]]))
    blocks_l.append(np.full(hi.size, -np.inf))
    blocks_u.append(ur[hi] + M)
    S = np.zeros((prob.n_groups, nb))
    S[binary_group, np.arange(nb)] = 1.0
    blocks_A.append(np.hstack([np.zeros((prob.n_groups, n)), S]))
    blocks_l.append(np.ones(prob.n_groups))
    blocks_u.append(np.full(prob.n_groups, np.inf))
    P = np.zeros((n + nb, n + nb))
    P[:n, :n] = prob.P
    return BigM(
        P=P,
        q=np.concatenate([prob.q, np.zeros(nb)]),
        const=prob.const,
        A=np.vstack(blocks_A),
        l=np.concatenate(blocks_l),
        u=np.concatenate(blocks_u),
        lb=np.concatenate([prob.lb, np.zeros(nb)]),
        ub=np.concatenate([prob.ub, np.ones(nb)]),
        integer=np.concatenate([np.zeros(n, bool), np.ones(nb, bool)]),
        n=n,
        binary_rows=rows.copy(),
        binary_group=binary_group,
        M=float(M),
        M_required=M_required,
    )
