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
    """Search statistics. Times in seconds; `python_time` is `time - qp_time`.

    dive_qps: relaxations solved by the linked dive (`bnb.dive`); dive_found: it gave the first
    incumbent.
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
    """Result of `bnb.solve`.

    x: (n,) best point found, None when there is none. objective: its objective, const included (inf
    when x is None). sides: (n_groups,) for each group the position within the group of a row that
    holds at x (None when x is None). bound: the best proven lower bound;
    gap = (objective − bound) / max(1, |objective|) (0 when optimal, inf without incumbent).
    nodes: relaxations solved in the tree; qp_solves: all ProxQP solves (nodes, warm start,
    retries). time: wall seconds.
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
