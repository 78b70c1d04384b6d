"""A primal heuristic for groups that move together: the linked dive.

In an MPC the groups come in families: the velocity-obstacle disjunction against one neighbour
at every prediction step, the outside of one polygon at every step. A family's groups have the
same rows up to their data (side m of the cone, edge e of the polygon), and a plan usually keeps
one side for the whole family: at the optimum of recorded dense-scene problems, 74 % of the
neighbours and 96 % of the polygons had one side that held at every step. The plain
branch-and-bound learns this one group per node; a first plan then takes tens to hundreds of
nodes in a jam.

`Links` names the families: ``group_class[g]`` is group g's family and ``row_label[r]`` the
label of grouped row r (the side m, the edge e), comparable across a family's groups. The dive
is a depth-first search in which fixing a row of a group also fixes, in every free group of
the same family, the row with the same label. It is a heuristic: it only looks for a feasible
point (which becomes the incumbent, then polished like every leaf) and it never prunes or
bounds anything, so the branch-and-bound that follows stays exact whatever it found. It stops
at its first feasible point, after ``qp_limit`` relaxations, or at the time limit, and it tries
at most two rows per family (least violated first) before it backtracks: on recorded door and
block-field problems whose plain search found no plan within 10 ms, it found one for 81 % (door)
and 69 % (block field) of them within 8 relaxations (a mean of 4), where wider backtracking
found no more and spent more.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._errors import BnBError
from .dual_active_set import ActiveSetStatus
from .node_stages import Warm
from .relaxation import QPResult, QPStatus

__all__ = ["LinkedDive", "Links", "check_links"]


class Links(NamedTuple):
    """Families of groups that tend to choose the same row (see the module docstring).

    group_class: (n_groups,) int, the family of each group (any integers; −1: no family);
    row_label: (R,) int, the label of each grouped row, in group order (the rows of group g are
        ``row_label[group_ptr[g]:group_ptr[g + 1]]``); rows of one family with equal labels are
        "the same side".
    """

    group_class: np.ndarray
    row_label: np.ndarray


def check_links(prob, links: Links | None) -> Links | None:
    """``links`` validated against ``prob`` (a `bnb.DisjunctiveQP`), as int64 arrays."""
    if links is None:
        return None
    if not isinstance(links, Links):
        raise BnBError(f"links must be a bnb.Links, got {type(links).__name__}")
    cls, lab = np.asarray(links.group_class), np.asarray(links.row_label)
    R = prob.group_rows.size
    for name, arr, size in (("group_class", cls, prob.n_groups), ("row_label", lab, R)):
        if arr.shape != (size,) or not (np.issubdtype(arr.dtype, np.integer) or arr.size == 0):
            raise BnBError(
                f"links.{name} must be an int array of shape ({size},), got shape {arr.shape} "
                f"dtype {arr.dtype}"
            )
    return Links(cls.astype(np.int64), lab.astype(np.int64))


class LinkedDive:
    """The dive as a method of `bnb.tree.Tree` (which provides the node machinery)."""

    dive_width = 2  # rows tried per family (least violated first) before backtracking
    dive_qps = 0  # relaxations the dive solved
    dive_found = False  # the dive gave the first incumbent

    def linked_dive(self, links: Links, t0: float, qp_limit: int) -> bool:
        """Search for a feasible point by family-wise fixing; True when it found an incumbent.

        Args:
            links: the families (`bnb.Links`) of the original problem; presolve's kept groups and
                rows are mapped to it.
            t0: `time.perf_counter` at the start of the solve.
            qp_limit: the most relaxations the dive may solve.
        """
        red = self.red
        if self.gr.size == 0:
            return False
        cls = links.group_class[red.group_ids]  # (kept groups,)
        orig_ptr = self.prob.group_ptr
        labels = links.row_label[orig_ptr[red.group_ids[self.row_group]] + red.group_pos]  # (kept rows,)
        count = [0]

        def spent() -> bool:
            return count[0] >= qp_limit or self.clock() > self.deadline

        def settle(fixed, warm):
            """The relaxation with `fixed` and its basis (None unless the active-set method
            solved it). A Farkas ray ends a branch of the dive (it proves nothing here: the
            dive only looks for a point); ProxQP runs only where the active-set method fails."""
            count[0] += 1
            l, u = self._bounds(fixed)
            rows = self._active(fixed)
            if self.das is not None:
                basis = warm.basis if isinstance(warm, Warm) else None
                z0 = None if warm is None else warm.z
                out = self.das.solve(l, u, self.prob.lb, self.prob.ub, rows, z0, basis, certify=False)
                if out.status is ActiveSetStatus.SOLVED:
                    return QPResult(QPStatus.SOLVED, out.x, out.z, 0, 0.0, exact=True), out.basis
                if out.status is ActiveSetStatus.INFEASIBLE:
                    return QPResult(QPStatus.INFEASIBLE, out.x, out.z, 0, 0.0), None
            res = self._polish_node(l, u, rows, warm) if warm is not None and self.das is None else None
            if res is None:
                res = self._qp(l, u, warm, max_iter=self.second_stage, rows=rows)
            return res, None

        def descend(fixed, warm) -> bool:
            if spent():
                return False
            res, basis = settle(fixed, warm)
            if res.status is not QPStatus.SOLVED:
                return False
            gv = self._group_violation(res.x, fixed)
            if not gv.size or gv.max() <= self.feas_tol:
                self._leaf_or_branch(fixed, fixed[:0], res, t0, branch=False)
                return self.has_incumbent
            gv = self._candidates(gv)
            g = int(np.argmax(gv))
            free = np.ones(self.gp.size - 1, bool)
            free[self.row_group[fixed]] = False
            family = np.flatnonzero(free & (cls == cls[g]) & (cls >= 0))
            for r in self.br.order(g, res.x)[: self.dive_width]:
                add = [r]
                for h in family:
                    if h == g:
                        continue
                    idx = np.arange(self.gp[h], self.gp[h + 1])
                    hit = idx[(labels[idx] == labels[r]) & self.can_hold[idx]]
                    if hit.size:
                        add.append(int(hit[0]))
                child = np.concatenate([fixed, np.asarray(add, dtype=np.int64)])
                if descend(child, Warm(res.x, res.z, basis)):
                    return True
                if spent():
                    return False
            return False

        found = descend(np.zeros(0, np.int64), None)
        self.dive_qps = count[0]
        self.dive_found = found
        return found
