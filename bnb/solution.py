"""What `bnb.solve` returns: the status enum, the statistics record and the solution."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from .presolve import PresolveReport


class Status(Enum):
    """How the search ended. The value says what it means and what to do."""

    OPTIMAL = "optimal: x is optimal within gap_tol (relative), feasible at feas_tol"
    INFEASIBLE = (
        "infeasible: no point of the box satisfies the always-on rows and one row of every group; "
        "x is None (use a soft variant with slacks to always get a plan)"
    )
    UNBOUNDED = (
        "unbounded: a feasible side combination has an objective unbounded below; give finite "
        "lb/ub or make P definite on the free directions"
    )
    NODE_LIMIT = (
        "node_limit: node_limit relaxations were solved; x is the best incumbent (None if none was "
        "found) and gap how far it may be from optimal. Increase node_limit"
    )
    TIME_LIMIT = (
        "time_limit: time_limit seconds passed; x is the best incumbent (None if none was found) "
        "and gap how far it may be from optimal. Increase time_limit"
    )
    FEASIBLE = (
        "feasible: stopped at the first feasible point (first_feasible=True); x satisfies every "
        "row and group but is not proven optimal (gap says how far it may be)"
    )
    NUMERICAL = (
        "numerical: some relaxations could neither be solved nor proven infeasible by ProxQP (and "
        "the LP check); x is the best incumbent found but optimality (or infeasibility) is "
        "unproven. Rescale the problem or raise qp_max_iter"
    )

    @property
    def has_solution(self) -> bool:
        """Whether the status can come with a feasible x (it still may be None on limits)."""
        return self not in (Status.INFEASIBLE, Status.UNBOUNDED)


@dataclass(frozen=True)
class Stats:
    """Search statistics. Times in wall-clock seconds (`time.perf_counter`).

    Attributes:
        qp_iterations: ProxQP iterations over all solves.
        qp_time: [s] time inside ProxQP solves.
        python_time: [s] the rest of the search, ``Solution.time - qp_time``.
        root_bound: the root relaxation's lower bound, const included (−inf if it was not solved).
        time_to_first_incumbent: [s] from the start to the first feasible point; None without one.
        nodes_to_first_incumbent: nodes solved by then; None without an incumbent.
        warm_sides_given: whether `warm_sides` was passed to `bnb.solve`.
        warm_sides_feasible: whether the warm sides gave a feasible point; None when not given.
        warm_sides_optimal: whether that point is optimal within `gap_tol`; None when not given.
        presolve: what the presolve removed (`bnb.PresolveReport`).
        max_depth: the most groups with a fixed side at any node solved.
        pruned_by_bound: nodes closed because their bound could not improve the incumbent.
        pruned_infeasible: nodes closed as infeasible (a Farkas certificate or the LP check).
        feasible_leaves: relaxed points (nodes and heuristic points) that satisfied every group.
        unresolved_nodes: nodes that could neither be solved, proven infeasible nor branched.
        lp_checks: feasibility LPs solved for relaxations ProxQP did not settle.
        polish_failures: leaves whose all-sides-fixed polish failed (the QP point was kept).
        dive_qps: relaxations solved by the linked dive (`bnb.dive`).
        dive_found: whether the linked dive gave the first incumbent.
    """

    qp_iterations: int
    qp_time: float
    python_time: float
    root_bound: float
    time_to_first_incumbent: float | None
    nodes_to_first_incumbent: int | None
    warm_sides_given: bool
    warm_sides_feasible: bool | None
    warm_sides_optimal: bool | None
    presolve: PresolveReport
    max_depth: int
    pruned_by_bound: int
    pruned_infeasible: int
    feasible_leaves: int
    unresolved_nodes: int
    lp_checks: int
    polish_failures: int
    dive_qps: int = 0
    dive_found: bool = False


@dataclass(frozen=True, eq=False)
class Solution:
    """Result of `bnb.solve`. Units are those of the problem's variables and objective.

    Attributes:
        x: (n,) float64 best point found; None when there is none.
        objective: ``½ xᵀPx + qᵀx + const`` at `x` (const included); inf when `x` is None.
        status: how the search ended (`bnb.Status`, whose value explains it).
        sides: (n_groups,) int64 for each group the position within the group of a row that
            holds at `x`; None when `x` is None.
        nodes: relaxations solved in the tree.
        qp_solves: all ProxQP solves (nodes, warm start, retries).
        gap: ``(objective − bound) / max(1, |objective|)``; 0 when optimal, inf without `x`.
        bound: the best proven lower bound on the objective.
        time: [s] wall-clock time of the solve.
        stats: the search statistics (`bnb.Stats`).
    """

    x: np.ndarray | None
    objective: float
    status: Status
    sides: np.ndarray | None
    nodes: int
    qp_solves: int
    gap: float
    bound: float
    time: float
    stats: Stats

    def __repr__(self) -> str:
        return (
            f"Solution(status={self.status.name}, objective={self.objective:.10g}, "
            f"gap={self.gap:.2e}, nodes={self.nodes}, qp_solves={self.qp_solves}, "
            f"time={self.time * 1e3:.3f} ms)"
        )
