"""The paper's circles in closed loop with the default formulation (slow: `pytest -m slow`)."""

import numpy as np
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


@pytest.mark.slow
def test_corridor_reaches_without_touching_and_clearance_grows_as_epsilon_falls():
    scen = jvo.scenarios.load("scenarios/corridor.toml")
    clearances = []
    for eps in (0.1, 0.01, 0.001):
        params = scen.params(jvo.Params(epsilon=eps))
        run = jvo.simulate(scen, jvo.Planner(params, scen), steps=round(scen.duration / 0.05), seed=0)
        m = metrics.summarize(run, scen)
        assert m["safe"] and m["reached"], (eps, m)
        clearances.append(m["min_obstacle_clearance"])
    assert clearances[0] > 0 and clearances[0] <= clearances[1] <= clearances[2], clearances


@pytest.mark.slow
def test_circle_around_a_central_block_is_safe_and_reached():
    base = jvo.scenarios.antipodal_circle(4, radius=4.0, agent_radius=0.2)
    block = np.array([[-0.6, -0.6], [0.6, -0.6], [0.6, 0.6], [-0.6, 0.6]])
    scen = base.replace(obstacles=(block,), duration=8.0)
    run = jvo.simulate(scen, jvo.Planner(jvo.Params(horizon=20), scen), steps=160, seed=0)
    m = metrics.summarize(run, scen)
    assert m["safe"] and m["reached"], m
    assert m["min_obstacle_clearance"] > 0
