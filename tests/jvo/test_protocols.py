"""The planner protocols (`jvo.protocols`): every registered planner is a `PlannerProtocol` that
closes the loop; `jvo.Planner` is also a `TeamPlanner`, whose team step splits as documented."""

import numpy as np
import pytest

import jvo
from jvo.protocols import PlannerProtocol, TeamPlanner
from jvo.simulate import can_lockstep

SCENE = jvo.scenarios.antipodal_circle(3, 2.0, 0.2, duration=0.2)


@pytest.mark.parametrize("name", jvo.registry.PLANNER_NAMES)
def test_every_registered_planner_implements_the_closed_loop_protocol(name):
    planner = jvo.registry.make_planner(name, jvo.Params(horizon=5), SCENE)
    assert isinstance(planner, PlannerProtocol)
    run = jvo.simulate(SCENE, planner, steps=2, seed=0)
    assert run.inputs.shape == (2, 3, 2) and np.all(np.isfinite(run.inputs))
    # Only the team planners batch in lockstep; the others run one by one.
    assert isinstance(planner, TeamPlanner) == (name in ("ours", "paper"))
    assert can_lockstep([planner]) == isinstance(planner, TeamPlanner)


def test_the_team_step_splits_as_the_protocol_says():
    import jax

    from jvo.planner import to_numpy
    from jvo.problem import team_problems

    planner = jvo.Planner(jvo.Params(horizon=5, solver=jvo.SolverOptions(time_budget=60.0)), SCENE)
    states = planner.check_states(SCENE.initial_states)
    direct = to_numpy(
        team_problems(states, mats=planner.mats, params=planner.params, **planner.team_inputs(states))
    )
    team = planner.team(states)
    for a, b in zip(jax.tree_util.tree_leaves(team), jax.tree_util.tree_leaves(direct), strict=True):
        np.testing.assert_array_equal(a, b)
    planner.reset()
    via_team = planner.plan_team(team, states)
    planner.reset()
    via_all = planner.plan_all(states)
    for p, q in zip(via_team, via_all, strict=True):
        np.testing.assert_allclose(p.u, q.u, rtol=0, atol=1e-12)
    with pytest.raises(jvo.StateError):
        planner.check_states(np.full((3, 4), np.nan))
