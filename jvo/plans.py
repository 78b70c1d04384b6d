"""What a planner returns: `Plan`, its `PlanStats`, and why it ended (`PlanStatus`, `Ending`).

Every planner of the library (`jvo.Planner` and the baselines) returns one `Plan` per agent and
control step. ``Plan.status`` is a `PlanStatus`: a `str` enum, so a run stores it as text
(``"fallback:limit"``) and ``PlanStatus(text)`` reads it back, and its `description
<PlanStatus.description>` says what the plan is.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np

from .fallback import FallbackReport

__all__ = ["Ending", "Plan", "PlanStats", "PlanStatus"]


class PlanStatus(enum.StrEnum):
    """How one agent's plan at one control step was obtained.

    - `jvo.Planner`: ``optimal``, ``budget``, ``shifted`` (a hard plan), or ``fallback:<cause>``
      with the cause of `Ending` (``step_one``, ``infeasible``, ``limit``), suffixed
      ``:penetration`` when the applied step's geometry could not hold and the least penetration
      was applied (`jvo.fallback.Level` ≤ 1).
    - Baselines: ``node_limit`` / ``time_limit`` (a hard incumbent at a limit), ``soft:<bnb
      status>`` (the pure-VO soft problem), ``soft:optimal`` (PB-MPC's slack QP) and
      ``soft:brake`` (no soft plan: braking).
    """

    OPTIMAL = "optimal"
    BUDGET = "budget"
    SHIFTED = "shifted"
    NODE_LIMIT = "node_limit"
    TIME_LIMIT = "time_limit"
    FALLBACK_STEP_ONE = "fallback:step_one"
    FALLBACK_INFEASIBLE = "fallback:infeasible"
    FALLBACK_LIMIT = "fallback:limit"
    FALLBACK_STEP_ONE_PENETRATION = "fallback:step_one:penetration"
    FALLBACK_INFEASIBLE_PENETRATION = "fallback:infeasible:penetration"
    FALLBACK_LIMIT_PENETRATION = "fallback:limit:penetration"
    SOFT_OPTIMAL = "soft:optimal"
    SOFT_NODE_LIMIT = "soft:node_limit"
    SOFT_TIME_LIMIT = "soft:time_limit"
    SOFT_INFEASIBLE = "soft:infeasible"
    SOFT_BRAKE = "soft:brake"

    @classmethod
    def fallback(cls, ending: Ending, penetration: bool) -> PlanStatus:
        """The status of a `jvo.Planner` fallback plan.

        Args:
            ending: why the hard problem gave no plan.
            penetration: the applied step gave up its geometry (least penetration).
        """
        return cls(f"fallback:{ending.name.lower()}" + (":penetration" if penetration else ""))

    @classmethod
    def soft(cls, solver_status: str) -> PlanStatus:
        """The status of a baseline's soft plan, from its solver status (``"optimal"``, …)."""
        return cls(f"soft:{solver_status}")

    @property
    def is_soft(self) -> bool:
        """The hard problem had no (known) solution: a fallback or soft plan."""
        return self.value.startswith(("fallback:", "soft:"))

    @property
    def is_last_resort(self) -> bool:
        """The applied step gave up its geometry (least penetration) or the plan brakes."""
        return self in (
            PlanStatus.FALLBACK_STEP_ONE_PENETRATION,
            PlanStatus.FALLBACK_INFEASIBLE_PENETRATION,
            PlanStatus.FALLBACK_LIMIT_PENETRATION,
            PlanStatus.SOFT_BRAKE,
        )

    @property
    def is_limited(self) -> bool:
        """A limit (the time budget or a node limit) ended the search early: a hard plan not
        proven optimal, the previous plan shifted, or a fallback without an infeasibility proof."""
        return self in _LIMITED

    @property
    def description(self) -> str:
        """What the plan is, in words."""
        return _DESCRIPTIONS[self]


class Ending(enum.Enum):
    """Why a plan ended (`PlanStats.ending`); the value says what the plan is."""

    OPTIMAL = "optimal: the hard problem's optimum"
    BUDGET = (
        "budget: the hard B&B stopped at the time budget or node limit with a plan; the "
        "best hard plan found (every row holds, optimality unproven)"
    )
    SHIFTED = (
        "shifted: no hard plan within the budget; the previous plan shifted by one step, "
        "which still satisfies the applied step's rows"
    )
    STEP_ONE = (
        "step_one: the exact first-step check proved the hard problem infeasible; the "
        "prioritised fallback (`jvo.fallback`)"
    )
    INFEASIBLE = "infeasible: the B&B proved the hard problem infeasible; the prioritised fallback"
    LIMIT = "limit: no hard plan within the budget and no usable previous plan; the prioritised fallback"


@dataclasses.dataclass(frozen=True)
class PlanStats:
    """Solver statistics of one agent's plan at one control step.

    Attributes:
        time: wall time [s] of the solve (its share of the batched assembly included).
        nodes: B&B nodes (all solves).
        qp_solves: QP relaxations (all solves).
        soft: the fallback was used.
        max_slack: the largest shortfall of a group from its hard (tightened) rows over all
            horizon steps [m/s for VO rows, m for edges], 0 when every row holds.
        gap: relative optimality gap.
        n_neighbours: |B_i|.
        n_groups: disjunctions after filtering.
        overlaps: predicted overlaps handled by the SPEC §3 fallback.
        warm_optimal: the warm-start sides were optimal.
        first_slack: the same as ``max_slack`` over the first predicted step, the one that is
            applied (None: planners that report only ``max_slack``).
        level: the SPEC §6 priority levels the plan meets (`jvo.fallback.Level`: 5 optimal, 4
            every row holds, 3 all geometry, 2 the first step's geometry, 1 the first step's
            polygons only, 0 least polygon penetration; None for planners without levels).
        ending: why the plan ended (`Ending`).
        fallback: what each fallback level reached (`jvo.fallback.FallbackReport`), None when no
            fallback ran.
    """

    time: float
    nodes: int
    qp_solves: int
    soft: bool
    max_slack: float
    gap: float
    n_neighbours: int
    n_groups: int
    overlaps: int
    warm_optimal: bool | None = None
    first_slack: float | None = None
    level: int | None = None
    ending: Ending | None = None
    fallback: FallbackReport | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class Plan:
    """One agent's plan at one control step.

    Attributes:
        u: (N, 2) float64 [m/s²] planned inputs u_0..u_{N-1}.
        x: (N, 4) float64 [m, m, m/s, m/s] predicted means of x_1..x_N.
        objective: the true cost of SPEC §2 (constant included, slack penalties excluded).
        status: how it was obtained (`PlanStatus`; its text is accepted too).
        stats: the solver's `PlanStats`.
        sides: (G,) int64 the chosen row of each disjunction (None without B&B).
        command: (2,) float64 [m/s] the velocity command of velocity-command planners
            (baselines), None for acceleration planners.

    Raises:
        ValueError: ``status`` is not a `PlanStatus` value.
    """

    u: np.ndarray
    x: np.ndarray
    objective: float
    status: PlanStatus
    stats: PlanStats
    sides: np.ndarray | None = None
    command: np.ndarray | None = None

    def __post_init__(self):
        try:
            status = PlanStatus(self.status)
        except ValueError:
            known = ", ".join(s.value for s in PlanStatus)
            raise ValueError(f"Plan.status must be one of {known}; got {self.status!r}.") from None
        object.__setattr__(self, "status", status)


_LIMITED = frozenset(
    {
        PlanStatus.BUDGET,
        PlanStatus.SHIFTED,
        PlanStatus.NODE_LIMIT,
        PlanStatus.TIME_LIMIT,
        PlanStatus.FALLBACK_LIMIT,
        PlanStatus.FALLBACK_LIMIT_PENETRATION,
        PlanStatus.SOFT_NODE_LIMIT,
        PlanStatus.SOFT_TIME_LIMIT,
    }
)
_DESCRIPTIONS = {
    PlanStatus.OPTIMAL: "the hard problem's optimum",
    PlanStatus.BUDGET: "the best hard plan when the B&B stopped at the time budget (every row holds)",
    PlanStatus.SHIFTED: "no hard plan within the budget: the previous plan shifted by one step",
    PlanStatus.NODE_LIMIT: "a hard incumbent when the B&B stopped at its node limit (baselines)",
    PlanStatus.TIME_LIMIT: "a hard incumbent when the B&B stopped at its time limit (baselines)",
}
for _e in ("STEP_ONE", "INFEASIBLE", "LIMIT"):
    _why = Ending[_e].value.split(": ", 1)[1].split("; the prioritised fallback")[0]
    _DESCRIPTIONS[PlanStatus[f"FALLBACK_{_e}"]] = f"the prioritised fallback ({_why})"
    _DESCRIPTIONS[PlanStatus[f"FALLBACK_{_e}_PENETRATION"]] = (
        f"the prioritised fallback ({_why}), with the least penetration at the applied step"
    )
for _s in ("OPTIMAL", "NODE_LIMIT", "TIME_LIMIT", "INFEASIBLE"):
    _DESCRIPTIONS[PlanStatus[f"SOFT_{_s}"]] = f"a baseline's soft plan (its solver: {_s.lower()})"
_DESCRIPTIONS[PlanStatus.SOFT_BRAKE] = "a baseline with no soft plan: braking"
