"""Presolve on the variable box: drop what the box already decides.

With [amin_r, amax_r] the range of A_r x over lb ≤ x ≤ ub (interval arithmetic):

* a row *holds everywhere* when l_r ≤ amin_r and amax_r ≤ u_r: its group is always satisfied and is
  dropped;
* a row *holds nowhere* when amax_r < l_r or amin_r > u_r, or when l_r = +inf or u_r = -inf (no
  finite point satisfies it, box or not): it is removed from its group;
* a group left with one row makes that row always on; a group left with none (or an always-on row
  that holds nowhere) proves the problem infeasible.

Every point of the box satisfies the reduced problem exactly when it satisfies the original one, so
presolve never changes the optimum. Comparisons are exact (no tolerance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import DisjunctiveQP


@dataclass(frozen=True)
class PresolveReport:
    """What presolve removed. Group and row ids refer to the original problem."""

    groups_always_hold: tuple[int, ...] = ()
    rows_never_hold: tuple[int, ...] = ()
    groups_made_always_on: tuple[int, ...] = ()
    infeasible: str | None = None
    n_groups_before: int = 0
    n_groups_after: int = 0

    def summary(self) -> str:
        """One line for logs."""
        text = (
            f"presolve: {self.n_groups_before} → {self.n_groups_after} groups "
            f"({len(self.groups_always_hold)} always hold, {len(self.groups_made_always_on)} made "
            f"always-on, {len(self.rows_never_hold)} rows that hold nowhere removed)"
        )
        return text + (f"; infeasible: {self.infeasible}" if self.infeasible else "")


@dataclass(frozen=True, eq=False)
class Reduced:
    """The problem's structure after presolve (rows still index the original A).

    Attributes:
        always_rows: (k,) rows enforced at every node (original always-on rows + promoted ones).
        group_rows: (R',) the rows of the remaining groups (CSR with ``group_ptr``).
        group_ptr: (n_kept + 1,) their offsets.
        group_ids: (n_kept,) the remaining groups' original ids.
        group_pos: (R',) each row's position in its original group.
        fixed_pos: (n_groups,) position of the promoted row for groups made always-on, else -1.
        report: the `PresolveReport`.
    """

    always_rows: np.ndarray
    group_rows: np.ndarray
    group_ptr: np.ndarray
    group_ids: np.ndarray
    group_pos: np.ndarray
    fixed_pos: np.ndarray
    report: PresolveReport


ROUNDOFF = 1e-9  # relative tolerance of "holds nowhere" (see `presolve`)


def holds_nowhere(prob: DisjunctiveQP) -> np.ndarray:
    """(m,) bool: rows no finite point satisfies, ``l = +inf`` or ``u = -inf`` (box or not)."""
    return (prob.l == np.inf) | (prob.u == -np.inf)


def identity(prob: DisjunctiveQP) -> Reduced:
    """The unreduced structure (presolve switched off); an always-on row that holds nowhere
    (`holds_nowhere`) still proves the problem infeasible."""
    sizes = np.diff(prob.group_ptr)
    bad = prob.always_on[holds_nowhere(prob)[prob.always_on]]
    infeasible = f"always-on row {int(bad[0])} holds nowhere (l = +inf or u = -inf)" if bad.size else None
    return Reduced(
        always_rows=prob.always_on,
        group_rows=prob.group_rows,
        group_ptr=prob.group_ptr,
        group_ids=np.arange(prob.n_groups),
        group_pos=np.arange(prob.group_rows.size) - np.repeat(prob.group_ptr[:-1], sizes),
        fixed_pos=np.full(prob.n_groups, -1),
        report=PresolveReport(
            n_groups_before=prob.n_groups, n_groups_after=prob.n_groups, infeasible=infeasible
        ),
    )


def presolve(prob: DisjunctiveQP) -> Reduced:
    """Reduce `prob` on its box (see module docstring)."""
    amin, amax = prob.box_ranges
    l, u = prob.l, prob.u
    # A row within round-off of its box's extreme is kept: the QP solver decides it with its own
    # tolerance (a row tight at the box corner must not be "proved" impossible by 1e-16).
    with np.errstate(invalid="ignore"):
        nowhere = (amax < l - ROUNDOFF * (1.0 + np.abs(l))) | (amin > u + ROUNDOFF * (1.0 + np.abs(u)))
    nowhere |= holds_nowhere(prob)
    bad = prob.always_on[nowhere[prob.always_on]]
    if bad.size:
        report = PresolveReport(
            infeasible=f"always-on row {int(bad[0])} can hold nowhere in the box "
            f"(A·x ∈ [{amin[bad[0]]:.6g}, {amax[bad[0]]:.6g}] vs [{l[bad[0]]:.6g}, "
            f"{u[bad[0]]:.6g}])",
            n_groups_before=prob.n_groups,
        )
        return Reduced(**{**identity(prob).__dict__, "report": report})
    rows, ptr, G = prob.group_rows, prob.group_ptr, prob.n_groups
    sizes = np.diff(ptr)
    gid = np.repeat(np.arange(G), sizes)
    group_pos = np.arange(rows.size) - np.repeat(ptr[:-1], sizes)
    everywhere = (l[rows] <= amin[rows]) & (amax[rows] <= u[rows])
    hold_any = np.bincount(gid, weights=everywhere, minlength=G) > 0
    never = nowhere[rows]
    keep_row = ~never & ~hold_any[gid]
    n_left = np.bincount(gid[keep_row], minlength=G)
    empty = np.flatnonzero((n_left == 0) & ~hold_any)
    infeasible = None
    if empty.size:
        infeasible = f"every row of group {int(empty[0])} can hold nowhere in the box"
    promoted = np.flatnonzero(n_left == 1)
    fixed_pos = np.full(G, -1)
    left = n_left[gid]
    single = keep_row & (left == 1)
    fixed_pos[gid[single]] = group_pos[single]
    branch_row = keep_row & (left >= 2)
    kept = np.flatnonzero(n_left >= 2)
    report = PresolveReport(
        groups_always_hold=tuple(np.flatnonzero(hold_any).tolist()),
        rows_never_hold=tuple(rows[never & ~hold_any[gid]].tolist()),
        groups_made_always_on=tuple(promoted.tolist()),
        infeasible=infeasible,
        n_groups_before=G,
        n_groups_after=int(kept.size),
    )
    ptr_kept = np.zeros(kept.size + 1, np.int64)
    np.cumsum(n_left[kept], out=ptr_kept[1:])
    always = prob.always_on if not promoted.size else np.sort(np.concatenate([prob.always_on, rows[single]]))
    return Reduced(
        always_rows=always,
        group_rows=rows[branch_row],
        group_ptr=ptr_kept,
        group_ids=kept,
        group_pos=group_pos[branch_row],
        fixed_pos=fixed_pos,
        report=report,
    )
