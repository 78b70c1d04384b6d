"""The accepted values of the `jvo.Params` fields, its option groups (`Neighbours`,
`SolverOptions`) and the fields of earlier versions.

Re-exported by `jvo.params`, where they are documented; `jvo.params` checks the field names
(`jvo.params.check_field_name`) and builds the groups from the values it is given.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._fields import positive, scalar, scalar_fields

__all__ = [
    "CLOCKS",
    "FEEDBACKS",
    "GROUPS",
    "NEIGHBOUR_RULES",
    "REMOVED_FIELDS",
    "RULES",
    "Neighbours",
    "SolverOptions",
]

NEIGHBOUR_RULES = ("all", "radius", "knn", "ttc")
FEEDBACKS = ("lqr",)
CLOCKS = ("wall", "cpu")


RULES = {
    "horizon": ("an integer >= 1", lambda v: v >= 1),
    "tau": ("a positive finite number of seconds", positive),
    "v_max": ("a positive finite number [m/s]", positive),
    "u_max": ("a positive finite number [m/s²]", positive),
    "delta": ("a number in (0, 0.5)", lambda v: 0.0 < v < 0.5),
    "epsilon": ("a number in (0, 0.5)", lambda v: 0.0 < v < 0.5),
    "risk_allocation": ("'paper' or 'neighbour'", lambda v: v in ("paper", "neighbour")),
    "vo_inflation": ("a finite number >= 0 m", lambda v: bool(np.isfinite(v) and v >= 0)),
    "vo_horizon": ("a positive finite number of seconds", positive),
    "responsibility": ("a number in (0, 1]", lambda v: bool(0.0 < v <= 1.0)),
    "feedback": (" or ".join(map(repr, FEEDBACKS)), lambda v: v in FEEDBACKS),
    "input_risk": ("a number in (0, 0.5)", lambda v: 0.0 < v < 0.5),
    "guide_lookahead": ("a positive finite number of metres", positive),
    # The groups' fields, by their dotted names (`Neighbours`, `SolverOptions`).
    "neighbours.rule": (f"one of {', '.join(map(repr, NEIGHBOUR_RULES))}", lambda v: v in NEIGHBOUR_RULES),
    "neighbours.radius": ("a finite number >= 0 m", lambda v: bool(np.isfinite(v) and v >= 0)),
    "neighbours.k": ("an integer >= 1", lambda v: v >= 1),
    "neighbours.margin": ("a finite number >= 0 m", lambda v: bool(np.isfinite(v) and v >= 0)),
    "neighbours.window": ("a positive finite number of seconds", positive),
    "solver.node_limit": ("an integer >= 1", lambda v: v >= 1),
    "solver.time_limit": ("a positive finite number of seconds", positive),
    "solver.time_budget": ("a positive finite number of seconds", positive),
    "solver.settle_share": ("a number in (0, 1]", lambda v: 0 < v <= 1),
    "solver.fallback_node_limit": ("an integer >= 1", lambda v: v >= 1),
    "solver.soft_node_limit": ("an integer >= 1", lambda v: v >= 1),
    "solver.linked_dive": ("an integer >= 0", lambda v: v >= 0),
    "solver.clock": (" or ".join(map(repr, CLOCKS)), lambda v: v in CLOCKS),
    "solver.soft_weight": ("a positive finite number", positive),
}
"""The accepted range of every scalar field of `jvo.Params` and of its groups (by dotted name):
(words for messages, test of a value of the field's type)."""
_GROUP_CLASS_NAMES = {"neighbours": "Neighbours", "solver": "SolverOptions"}
_MOVED_FIELDS = {
    "sensing_radius": "neighbours.radius",
    "near_radius": "neighbours.radius",
    "k_nearest": "neighbours.k",
    "ttc_margin": "neighbours.margin",
    "ttc_window": "neighbours.window",
    "node_limit": "solver.node_limit",
    "time_limit": "solver.time_limit",
    "time_budget": "solver.time_budget",
    "branch_by_step": "solver.branch_by_step",
    "fallback_node_limit": "solver.fallback_node_limit",
    "soft_node_limit": "solver.soft_node_limit",
    "soft_weight": "solver.soft_weight",
}
REMOVED_FIELDS = {
    "big_m": "removed: the big-M export takes its M as an argument (`bnb.to_big_m(prob, M)`)",
    "feasibility_node_limit": (
        "removed: the real-time budget `solver.time_budget` now ends the hard search, and "
        "`solver.node_limit` bounds it"
    ),
    "tightening_steps": (
        "removed: capping the covariance of the back-off held no risk guarantee beyond the cap; "
        "the tightening follows the propagated covariance at every step"
    ),
    **{
        old: f"moved: use `{new}` (`jvo.{_GROUP_CLASS_NAMES[new.split('.')[0]]}`; "
        f"`[planner.{new.split('.')[0]}]` in scenario files, `--set {new}=...` on the command line)"
        for old, new in _MOVED_FIELDS.items()
    },
}
"""Fields of earlier versions, with what replaced them (scenario files and ``--set`` name them)."""


def _check_scalars(obj, prefix: str) -> None:
    """Validate and normalise (`jvo._fields.scalar`) the scalar fields of group ``obj`` in place."""
    for name, (kind, optional) in scalar_fields(type(obj)).items():
        value = scalar(f"{prefix}.{name}", getattr(obj, name), kind, optional, RULES)
        object.__setattr__(obj, name, value)


@dataclasses.dataclass(frozen=True)
class Neighbours:
    """The neighbour filter: which other agents j enter agent i's set B_i (SPEC §3).

    Computed from the observed positions ``p`` and velocities ``v`` at the start of the step;
    ``d_ij = |p_j − p_i|``, ``r = r_i + r_j``.

    Attributes:
        rule: which agents count:

            - ``"all"``: every other agent (the paper);
            - ``"radius"``: ``d_ij <= radius``;
            - ``"knn"``: the ``k`` nearest by ``d_ij`` (ties by index);
            - ``"ttc"`` (default): j counts when, at constant velocity, the two discs come within
              ``r + margin`` during ``[0, window]`` (``min_t |p_ij + t v_ij| < r + margin``), or
              ``d_ij < radius`` already.
        radius: [m] the sensing radius of ``"radius"``; for ``"ttc"``, agents this close always count.
        k: neighbours kept by ``"knn"`` (>= 1).
        margin: [m] added to ``r`` by ``"ttc"``.
        window: look-ahead [s] of ``"ttc"``; None means ``N·tau``, plus ``vo_horizon`` when the VO is
            truncated (a neighbour then enters B_i while its third row, "close the gap slower than
            in T", is still satisfiable at every horizon step); see `Params.filter_window`.
    """

    rule: str = "ttc"
    radius: float = 1.0
    k: int = 6
    margin: float = 0.3
    window: float | None = 2.0

    def __post_init__(self):
        _check_scalars(self, "neighbours")


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Limits of the branch-and-bound solves and of the real-time contract (SPEC §6).

    Attributes:
        node_limit: B&B node limit per solve.
        time_limit: B&B time limit [s] per solve.
        time_budget: time [s] per agent-step of the real-time contract (on ``clock``), counted from the
            start of the agent's step (its share of the batched team step and the assembly of its
            QP included, as `PlanStats.time` reports it): the hard B&B may use half of what is
            left (at most ``time_limit``); when it ends without a plan the previous plan
            shifted by one step is used if it still satisfies the applied step's rows, else the
            prioritised fallback (`jvo.fallback`) runs until the budget is spent and returns the
            best plan it has. The searches stop a reserve short of the budget (a tenth of it, at
            most 2 ms: `jvo.planner.FINISH_RESERVE`), for the node that overruns a limit and for
            the plan's assessment; `bench/suite.py` reports the steps that still overrun.
        settle_share: once the hard B&B has a plan, it returns it (status budget) when this share
            of ``time_budget`` has passed since it started, instead of going on to prove it
            optimal. Any plan it returns meets every hard row; only its cost may be above the
            optimum. Default 1.0: off (the hard search keeps its whole half of the budget; any
            value ≥ 0.5 is the same). Measured at 0.15 (3 ms of 20 ms): on the 132 recorded
            budget-ended searches of the 6-agent circle (CPU clock) the same 102 with a plan,
            70 against 78 at the optimum, cost 2.9 against 1.8 % above it on average, 4.7
            against 8.2 ms; Table II in 14.3 against 17.7 min with no collision; but in the
            suite one colliding pair in the door (0.031 m) and 39 against 47 of 48 agents
            reached in the tight block field (`docs/hard-path.md`), so it is not the default.
        clock: what the budget and the B&B time limits count: ``"wall"`` (default) the
            elapsed time, the real-time contract; ``"cpu"`` the CPU time of the solving
            thread (`time.thread_time`), so that a solve does the same work whatever else
            runs on the machine: for comparing formulations on a shared machine and for
            Monte-Carlo studies whose workers share cores. The agent's share of the batched
            step is counted in wall time either way, and `PlanStats.time` is wall time.
        branch_by_step: until the hard B&B has a plan, branch on the earliest prediction step's
            violated groups first (`bnb.solve` ``priorities``). An infeasible problem is then
            usually proved so within the first few steps' groups (5–11 nodes on circle6 problems
            that took 1 s, the time limit, without it) and the first plan is found in time
            order. Never changes an optimum. False keeps the search order of `bnb.solve` alone.
        fallback_node_limit: B&B node limit of each feasibility check of the fallback.
        linked_dive: most relaxations of the linked dive (`bnb.dive`: a first plan found one
            neighbour or polygon at a time, all its steps on one side) before the hard B&B
            searches; 0 turns it off. A heuristic: it changes which plan a limited search
            returns, never an optimum.
        soft_node_limit: node limit of the pure-VO baseline's soft problem
            (`jvo.baselines.VOPlanner`); not used by `jvo.Planner`.
        soft_weight: slack weight [cost per m/s] of that soft problem; not used by `jvo.Planner`.
    """

    node_limit: int = 5000
    time_limit: float = 1.0
    time_budget: float = 0.02
    settle_share: float = 1.0
    clock: str = "wall"
    branch_by_step: bool = True
    fallback_node_limit: int = 200
    linked_dive: int = 8
    soft_node_limit: int = 50
    soft_weight: float = 1e3

    def __post_init__(self):
        _check_scalars(self, "solver")


GROUPS = {"neighbours": Neighbours, "solver": SolverOptions}
"""The `Params` fields that group options, with their classes."""
