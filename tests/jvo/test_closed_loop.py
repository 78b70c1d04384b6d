"""The paper's circles in closed loop with the default formulation (slow: `pytest -m slow`)."""

import pytest

import jvo
from jvo import metrics


@pytest.mark.slow
@pytest.mark.parametrize("n", [4, 6])
def test_small_circles_are_safe_with_margin_and_reach(n):
    scen = jvo.scenarios.antipodal_circle(n, radius=4.0, agent_radius=0.2)
    planner = jvo.Planner(jvo.Params(horizon=20), scen)
    run = jvo.simulate(scen, planner, steps=100, seed=0)
    m = metrics.summarize(run, scen)
    assert m["safe"] and m["reached"], metrics.format_summary(m)
    assert m["min_distance"] >= 0.4


@pytest.mark.slow
def test_twenty_agent_circle_is_safe_and_reaches():
    scen = jvo.scenarios.antipodal_circle(20, radius=10.0, agent_radius=0.1)
    planner = jvo.Planner(jvo.Params(horizon=25), scen)
    run = jvo.simulate(scen, planner, steps=250, seed=0)
    m = metrics.summarize(run, scen)
    assert m["safe"] and m["reached"], metrics.format_summary(m)


def test_four_agent_circle_first_second_is_safe():
    """A fast smoke version for the default run: the approach phase of the 4-agent task."""
    scen = jvo.scenarios.antipodal_circle(4, radius=4.0, agent_radius=0.2)
    run = jvo.simulate(scen, jvo.Planner(jvo.Params(horizon=10), scen), steps=30, seed=1)
    m = metrics.summarize(run, scen)
    assert m["safe"] and m["min_distance"] >= 0.4
