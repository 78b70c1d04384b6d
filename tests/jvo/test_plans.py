"""`jvo.plans`: the status enum that every planner's `Plan` carries."""

import numpy as np
import pytest

import jvo
from jvo.plans import Ending, Plan, PlanStats, PlanStatus


def _stats():
    return PlanStats(
        time=0.0,
        nodes=0,
        qp_solves=0,
        soft=False,
        max_slack=0.0,
        gap=0.0,
        n_neighbours=0,
        n_groups=0,
        overlaps=0,
    )


def test_every_status_reads_back_from_its_text_and_explains_itself():
    for status in PlanStatus:
        assert PlanStatus(str(status)) is status
        assert status.description and status.description != status.value
    assert len({s.description for s in PlanStatus}) == len(PlanStatus)


def test_fallback_statuses_cover_every_ending_that_falls_back():
    for ending in (Ending.STEP_ONE, Ending.INFEASIBLE, Ending.LIMIT):
        plain, last = PlanStatus.fallback(ending, False), PlanStatus.fallback(ending, True)
        assert plain.is_soft and last.is_soft
        assert not plain.is_last_resort and last.is_last_resort
        assert last.value == plain.value + ":penetration"
    for ending in (Ending.OPTIMAL, Ending.BUDGET, Ending.SHIFTED):
        assert not PlanStatus(ending.name.lower()).is_soft


def test_limited_statuses_are_the_ones_a_limit_ended():
    limited = {s for s in PlanStatus if s.is_limited}
    assert PlanStatus.OPTIMAL not in limited and PlanStatus.FALLBACK_INFEASIBLE not in limited
    assert {PlanStatus.BUDGET, PlanStatus.SHIFTED, PlanStatus.FALLBACK_LIMIT_PENETRATION} <= limited
    assert all("limit" in s.value or s in (PlanStatus.BUDGET, PlanStatus.SHIFTED) for s in limited)


def test_plan_takes_the_text_of_a_status_and_refuses_others():
    plan = Plan(u=np.zeros((2, 2)), x=np.zeros((2, 4)), objective=0.0, status="soft:brake", stats=_stats())
    assert plan.status is PlanStatus.SOFT_BRAKE
    with pytest.raises(ValueError, match="Plan.status must be one of"):
        Plan(u=np.zeros((2, 2)), x=np.zeros((2, 4)), objective=0.0, status="soft", stats=_stats())


def test_planners_return_status_members_and_runs_store_their_text():
    scen = jvo.Scenario(starts=[[-2.0, 0.0], [2.0, 0.0]], goals=[[2.0, 0.0], [-2.0, 0.0]], radii=[0.2, 0.2])
    params = jvo.Params(horizon=6)
    planner = jvo.Planner(params, scen)
    plans = planner.plan_all(scen.initial_states)
    assert all(isinstance(p.status, PlanStatus) for p in plans)
    run = jvo.simulate(scen, planner, 3, seed=0)
    assert run.status.dtype.kind == "U"
    assert all(isinstance(PlanStatus(s), PlanStatus) for s in run.status.ravel())
