"""`simulate_batch` (lockstep runs) gives exactly the Runs of separate `simulate` calls."""

import dataclasses

import numpy as np
import pytest

import jvo
from jvo.simulate import lockstep_teams, simulate_batch

WALL_CLOCK = {"solve_time", "info"}


def assert_same_run(a: jvo.Run, b: jvo.Run):
    for f in dataclasses.fields(a):
        if f.name in WALL_CLOCK:
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "obstacles":
            assert len(x) == len(y) and all(np.array_equal(p, q) for p, q in zip(x, y, strict=True))
        elif x is None or y is None:
            assert x is None and y is None, f.name
        else:
            np.testing.assert_array_equal(x, y, err_msg=f.name)  # bitwise, not allclose
    for key in ("planner", "scenario", "seed", "steps", "params"):
        assert a.info[key] == b.info[key], key


def test_lockstep_teams_are_bitwise_the_separate_team_calls():
    scen = jvo.scenarios.antipodal_circle(4, 4.0, 0.2)
    params = jvo.Params(horizon=10)
    planners = [jvo.Planner(params, scen) for _ in range(5)]
    rng = np.random.default_rng(0)
    states = 0.5 * scen.initial_states + rng.normal(0, 0.3, (5, 4, 4))
    for b, team in enumerate(lockstep_teams(planners, states)):
        ref = planners[b].team(states[b])
        for name, x, y in zip(team._fields, team, ref, strict=True):
            np.testing.assert_array_equal(x, y, err_msg=name)
    # different noise covariances (mats mapped per run) are still bitwise equal
    noisy = [jvo.Planner(params.replace(W=params.W * s), scen) for s in (0.25, 1.0, 4.0)]
    for b, team in enumerate(lockstep_teams(noisy, states[:3])):
        np.testing.assert_array_equal(team.vo_lower, noisy[b].team(states[b]).vo_lower)
    with pytest.raises(ValueError, match="one formulation"):
        lockstep_teams([planners[0], jvo.Planner(jvo.Params(horizon=5), scen)], states[:2])


def test_simulate_batch_equals_separate_simulate_calls():
    scen = jvo.scenarios.antipodal_circle(3, 1.2, 0.2)
    params = jvo.Params(
        horizon=8, solver=jvo.SolverOptions(time_budget=60.0, time_limit=30.0)
    )  # no wall-clock stops
    seeds = [0, 5, 11]
    runs = simulate_batch(scen, [jvo.Planner(params, scen) for _ in seeds], 30, seeds)
    assert all(r.info["lockstep"] and r.info["batch_size"] == 3 for r in runs)
    assert any(r.nodes.max() > 1 for r in runs)  # the runs do interact: B&B branched
    for run, seed in zip(runs, seeds, strict=True):
        assert_same_run(run, jvo.simulate(scen, jvo.Planner(params, scen), 30, seed))


def test_simulate_batch_falls_back_to_plan_all_for_baselines():
    scen = jvo.scenarios.antipodal_circle(2, 1.0, 0.2)
    params = jvo.Params(horizon=6)
    seeds = [1, 2]
    planners = [jvo.registry.make_planner("pbmpc", params, scen) for _ in seeds]
    runs = simulate_batch(scen, planners, 10, seeds)
    assert not runs[0].info["lockstep"]
    for run, seed in zip(runs, seeds, strict=True):
        assert_same_run(run, jvo.simulate(scen, jvo.registry.make_planner("pbmpc", params, scen), 10, seed))


def test_simulate_batch_rejects_shared_planners_and_bad_lengths():
    scen = jvo.scenarios.antipodal_circle(2, 1.0, 0.2)
    p = jvo.Planner(jvo.Params(horizon=4), scen)
    with pytest.raises(ValueError, match="distinct planner"):
        simulate_batch(scen, [p, p], 3, [0, 1])
    with pytest.raises(ValueError, match="one seed per planner"):
        simulate_batch(scen, [p], 3, [0, 1])


def test_bad_batch_arguments_are_jvo_errors_the_cli_reports():
    """Not bare ValueErrors: `jvo.ParamsError` and `jvo.StateError` (both `bnb.InputError`, which
    the command line turns into a message)."""
    scen = jvo.scenarios.antipodal_circle(2, 1.0, 0.2)
    p, q = jvo.Planner(jvo.Params(horizon=4), scen), jvo.Planner(jvo.Params(horizon=4), scen)
    with pytest.raises(jvo.ParamsError, match="distinct planner"):
        simulate_batch(scen, [p, p], 3, [0, 1])
    with pytest.raises(jvo.ParamsError, match="one seed per planner"):
        simulate_batch(scen, [p], 3, [0, 1])
    with pytest.raises(jvo.StateError, match="states must have shape"):
        lockstep_teams([p, q], np.zeros((3, 2, 4)))
    with pytest.raises(jvo.ParamsError, match="one formulation"):
        other = jvo.Planner(jvo.Params(horizon=5), scen)
        lockstep_teams([p, other], np.zeros((2, 2, 4)))
