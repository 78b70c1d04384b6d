"""What `jvo.simulate`, `jvo.study` and `jvo.rollouts` need of a planner, as `typing.Protocol` s.

`PlannerProtocol` is the closed-loop contract that `jvo.Planner` and every baseline
(`jvo.baselines`) implement. `TeamPlanner` adds the split of a control step into one batched
JAX team step and per-agent solves, which `jvo.simulate.simulate_batch` uses to run B runs in
lockstep (`jvo.simulate.lockstep_teams`: the team arrays of all runs in one jitted call, then each
run's solves); `jvo.Planner` implements it. A new planner implements `PlannerProtocol` and
works everywhere; implementing `TeamPlanner` as well makes its studies batch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:
    import numpy as np

    from .params import Params
    from .plans import Plan
    from .problem import QPMatrices, TeamProblems

__all__ = ["PlannerProtocol", "TeamPlanner"]


@runtime_checkable
class PlannerProtocol(Protocol):
    """A planner that `jvo.simulate` runs in closed loop.

    Attributes:
        params: the `jvo.Params` it plans with (the plant's default noise is ``params.W``, ``P``).
        name: a label for tables and figures (``"ours"``, ``"orca"``, ...).
    """

    params: Params
    name: str

    def reset(self) -> None:
        """Forget the warm-start state of a previous run (called before each run)."""

    def plan_all(self, states) -> list[Plan]:
        """One `jvo.Plan` per agent from the observed team ``states`` (n, 4) float64
        [m, m, m/s, m/s]; the plant applies each plan's first input ``u[0]`` [m/s²]."""


@runtime_checkable
class TeamPlanner(PlannerProtocol, Protocol):
    """A `PlannerProtocol` whose control step is a batched team step plus per-agent solves.

    ``plan_all(states)`` equals ``plan_team(team(states), states)``, and ``team(states)`` equals
    `jvo.problem.team_problems` ``(check_states(states), mats=mats, params=params,
    **team_inputs(states))`` handed to numpy (`jvo.planner.to_numpy`).

    Attributes:
        mats: the shared `jvo.problem.QPMatrices` of its formulation.
    """

    mats: QPMatrices

    def check_states(self, states) -> np.ndarray:
        """``states`` (n, 4) as float64, checked (shape, finite); raises `jvo.StateError`."""

    def team_inputs(self, states) -> dict:
        """The per-run keyword arguments of `jvo.problem.team_problems` besides the states."""

    def team(self, states) -> TeamProblems:
        """Every agent's QP data for team ``states`` (n, 4), as numpy arrays (one JAX call)."""

    def plan_team(self, team: TeamProblems, states, assembly_time: float = 0.0) -> list[Plan]:
        """The agents' plans from the team arrays of ``states``; ``assembly_time`` [s] is the
        team step's time, shared among the agents' `PlanStats.time`."""
