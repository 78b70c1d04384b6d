"""The planner: optimal against SCIP on the big-M export, robust to hostile team states."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bnb
import jvo

pyscipopt = pytest.importorskip("pyscipopt")


def scip_optimum(qp, M) -> float:
    """SCIP's optimum of the big-M export of ``qp`` (tests/bnb's independent reference)."""
    from tests.bnb.bnb_references import scip_big_m

    ref = scip_big_m(qp, M=M, time_limit=120.0)
    assert ref.status == "optimal", ref.status
    return ref.objective


def _crossing_states(rng, n, speed=(0.5, 3.0), radius=(0.8, 2.0)):
    angles = 2 * np.pi * np.arange(n) / n + rng.uniform(-0.1, 0.1, n)
    r = rng.uniform(*radius)
    pos = r * np.stack([np.cos(angles), np.sin(angles)], 1)
    vel = -pos / np.linalg.norm(pos, axis=1, keepdims=True) * rng.uniform(*speed, (n, 1))
    return np.concatenate([pos, vel], 1)


@pytest.mark.parametrize(
    "params",
    [
        jvo.Params(horizon=6, solver=jvo.SolverOptions(time_budget=60.0, time_limit=30.0)),
        jvo.Params.paper(horizon=6, solver=jvo.SolverOptions(time_budget=60.0, time_limit=30.0)),
        jvo.Params(horizon=6, vo_horizon=0.5, solver=jvo.SolverOptions(time_budget=60.0, time_limit=30.0)),
    ],
    ids=["default", "paper", "truncated"],
)
def test_plan_is_optimal_against_scip(params):
    """Feasible agent problems of random teams: bnb's optimum equals SCIP's big-M optimum."""
    rng = np.random.default_rng(0)
    n = 4
    scen = jvo.scenarios.antipodal_circle(n, 2.0, 0.2)
    planner = jvo.Planner(params, scen)
    checked = 0
    for _ in range(40):
        pos = rng.uniform(-2.0, 2.0, size=(n, 2))
        states = np.concatenate([pos, rng.normal(scale=1.0, size=(n, 2))], 1)
        team = planner.team(states)
        for agent in range(n):
            prob = planner.agent_problem(team, agent)
            if prob.qp.n_groups == 0:
                continue
            sol = bnb.solve(prob.qp)
            if sol.status == bnb.Status.INFEASIBLE:
                continue
            assert sol.status == bnb.Status.OPTIMAL
            assert sol.objective == pytest.approx(scip_optimum(prob.qp, 1e4), rel=1e-6)
            # The planner's own plan (no warm start) reaches the same optimum.
            planner.reset()
            assert planner.plan(states, agent).objective == pytest.approx(sol.objective, rel=1e-6)
            checked += 1
        if checked >= 8:
            break
    assert checked >= 8, f"only {checked} non-trivial feasible problems were compared"


def test_plan_reports_true_cost_and_consistent_prediction():
    scen = jvo.scenarios.antipodal_circle(2, 2.0, 0.2)
    params = jvo.Params(horizon=10)
    planner = jvo.Planner(params, scen)
    states = scen.initial_states
    plan = planner.plan(states, agent=0)
    x = states[0]
    J = 0.0
    for k in range(params.horizon):
        x = params.model.A @ x + params.model.B @ plan.u[k]
        np.testing.assert_allclose(plan.x[k], x, atol=1e-9)
        e = x - scen.references[0]
        J += e @ (params.Q if k < params.horizon - 1 else params.QN) @ e
        J += plan.u[k] @ params.R @ plan.u[k]
    assert plan.objective == pytest.approx(J, rel=1e-9)
    assert np.all(np.abs(plan.u) <= params.u_max + 1e-6)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_states_raise_value_error(bad):
    scen = jvo.scenarios.antipodal_circle(3, 2.0, 0.2)
    planner = jvo.Planner(jvo.Params(horizon=5), scen)
    states = scen.initial_states.copy()
    states[1, 2] = bad
    with pytest.raises(ValueError, match="NaN or inf"):
        planner.plan_all(states)
    with pytest.raises(ValueError, match="shape"):
        planner.plan_all(states[:2])


_FUZZ_N = 3
_FUZZ_PLANNERS = {}


def _fuzz_planner(kind):
    if kind not in _FUZZ_PLANNERS:
        scen = jvo.scenarios.antipodal_circle(_FUZZ_N, 1.5, 0.2)
        params = {
            "default": jvo.Params(horizon=5, solver=jvo.SolverOptions(time_limit=0.5)),
            "paper": jvo.Params.paper(horizon=5, solver=jvo.SolverOptions(time_limit=0.5)),
            "truncated": jvo.Params(horizon=5, vo_horizon=1.0, solver=jvo.SolverOptions(time_limit=0.5)),
        }[kind]
        _FUZZ_PLANNERS[kind] = jvo.Planner(params, scen)
    return _FUZZ_PLANNERS[kind]


hostile = st.lists(
    st.one_of(
        st.floats(-3, 3),
        st.sampled_from([0.0, 10.0, -10.0, 1e-12, 0.2, 0.4]),
        st.floats(-14, 14),
    ),
    min_size=4 * _FUZZ_N,
    max_size=4 * _FUZZ_N,
)


@settings(deadline=None, max_examples=1000, suppress_health_check=[HealthCheck.too_slow])
@given(
    values=hostile,
    kind=st.sampled_from(["default", "paper", "truncated"]),
    copy_from=st.integers(-1, _FUZZ_N - 1),
    at_goal=st.booleans(),
)
def test_fuzz_plan_all_never_crashes_or_returns_nan(values, kind, copy_from, at_goal):
    planner = _fuzz_planner(kind)
    states = np.array(values, dtype=float).reshape(_FUZZ_N, 4)
    if copy_from >= 0:  # coincident agents
        states[(copy_from + 1) % _FUZZ_N, :2] = states[copy_from, :2]
    if at_goal:
        states[0, :2] = planner.scenario.goals[0]
        states[0, 2:] = 0.0
    plans = planner.plan_all(states)
    assert len(plans) == _FUZZ_N
    for plan in plans:
        assert np.all(np.isfinite(plan.u)) and np.all(np.isfinite(plan.x))
        assert np.isfinite(plan.objective)
        assert np.all(np.abs(plan.u) <= planner.params.u_max + 1e-6)
        assert plan.stats.max_slack >= 0


def test_two_agent_head_on_swap_is_safe_and_reaches():
    from jvo import metrics

    scen = jvo.scenarios.antipodal_circle(2, 2.0, 0.2)
    planner = jvo.Planner(jvo.Params(horizon=15), scen)
    run = jvo.simulate(scen, planner, steps=80, seed=0)
    m = metrics.summarize(run, scen)
    assert m["safe"] and m["reached"]
    assert m["min_distance"] >= 0.4


def test_without_any_b_and_b_answer_the_plan_is_the_exact_first_step_then_braking(monkeypatch):
    """Last resort: when no B&B solve returns a point (limits), the applied input is still the
    exact planar answer of the first step and the rest of the plan brakes."""
    import types

    from jvo.fallback import first_step_rows
    from jvo.step_one import least_penetration

    scen = jvo.scenarios.antipodal_circle(3, 1.5, 0.2)
    params = jvo.Params(horizon=6)
    planner = jvo.Planner(params, scen)
    nothing = types.SimpleNamespace(
        x=None, status=bnb.Status.TIME_LIMIT, nodes=1, qp_solves=1, sides=None, gap=np.inf, stats=None
    )
    monkeypatch.setattr(bnb, "solve", lambda *a, **k: nothing)  # the planner's and the fallback's
    states = scen.initial_states.copy()
    states[:, 2:] = [[3.0, -4.0], [0.2, 0.0], [-12.0, 1.0]]
    team = planner.team(states)
    for i, plan in enumerate(planner.plan_all(states)):
        assert plan.status.startswith("fallback:limit") and plan.stats.soft
        assert plan.stats.ending is jvo.planner.Ending.LIMIT
        prob = planner.agent_problem(team, i)
        geom = prob.qp.l[prob.n_always :] - prob.backoff
        t, _ = least_penetration(first_step_rows(prob, 2, lower=geom))
        assert plan.stats.fallback.vo_penetration == pytest.approx(t, abs=1e-5)
        rows = first_step_rows(prob, 2, lower=geom)
        margin = rows.group_margin(plan.u[:1], t + 1e-6).min(initial=np.inf)
        assert margin >= -1e-9  # the applied input meets the first step at the least penetration
        speeds = np.linalg.norm(plan.x[1:, 2:], axis=1)
        assert np.all(np.diff(speeds) <= 1e-12)  # the later inputs brake
        assert np.all(np.abs(plan.u) <= params.u_max + 1e-9)


def test_branch_by_step_is_validated_and_never_changes_an_optimum():
    with pytest.raises(jvo.ParamsError, match="branch_by_step"):
        jvo.Params(solver=jvo.SolverOptions(branch_by_step="yes"))
    scen = jvo.scenarios.antipodal_circle(6, 4.0, 0.2)
    rng = np.random.default_rng(5)
    states = scen.initial_states.copy()
    states[:, :2] *= 0.35  # a crowded ring: several neighbours in every agent's B_i
    states[:, 2:] = rng.normal(scale=2.0, size=(6, 2))
    plans = {
        flag: jvo.Planner(
            jvo.Params(solver=jvo.SolverOptions(branch_by_step=flag, time_budget=60.0, time_limit=30.0)), scen
        ).plan_all(states)
        for flag in (True, False)
    }
    for a, b in zip(plans[True], plans[False], strict=True):
        assert a.stats.soft == b.stats.soft
        assert a.objective == pytest.approx(b.objective, rel=1e-6, abs=1e-9)


def test_warm_sides_go_by_row_id_when_a_group_holds_a_subset_of_its_rows():
    """Regression: the first step's polygon group keeps only the rows the current position
    satisfies, so the previous step's side (a position in a larger group) overran it
    (BnBError: warm_sides[g] = 1 but group g has 1 rows). Warm sides now map by row id."""
    block = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    scen = jvo.Scenario(starts=[[-3.0, 1.4]], goals=[[3.0, 1.4]], radii=[0.2], obstacles=(block,))
    planner = jvo.Planner(jvo.Params(horizon=10), scen)
    states = np.array([[-1.5, 1.22, 4.0, -0.3]])  # along the top face, the corner ahead
    subsets = 0
    for _ in range(6):
        team = planner.team(states)
        prob = planner.agent_problem(team, 0)
        warm = planner._warm_sides(0, prob)
        held = warm >= 0
        ids = np.where(
            prob.group_stop,
            planner._prev_stop_sides[0, prob.group_obstacle],
            planner._prev_obs_sides[0, prob.group_obstacle, np.minimum(prob.group_step + 1, 9)],
        )
        assert np.array_equal(prob.row_side[prob.group_ptr[:-1][held] + warm[held]], ids[held])
        sizes = np.diff(prob.group_ptr)
        assert np.all(warm < sizes)
        first = (prob.group_step == 0) & ~prob.group_stop
        subsets += bool(first.any() and sizes[first].max() < sizes[~first].max())
        plan = planner.plan_all(states)[0]
        states = np.concatenate([plan.x[0, :2], plan.x[0, 2:]])[None]
    assert subsets >= 1  # the first step's group was a strict subset of its rows


@pytest.mark.parametrize("agent", [1.5, "0", True, -1, 2])
def test_plan_refuses_an_agent_that_is_not_an_index(agent):
    scen = jvo.scenarios.antipodal_circle(2, 1.0, 0.2)
    planner = jvo.Planner(jvo.Params(horizon=4), scen)
    with pytest.raises(jvo.StateError, match="agent must be an integer"):
        planner.plan(scen.initial_states, agent)


def test_planner_refuses_a_horizon_that_cannot_fit_in_memory(monkeypatch):
    monkeypatch.setenv("JVO_MEMORY_LIMIT_GB", "0.001")
    scen = jvo.scenarios.antipodal_circle(4, 2.0, 0.2)
    with pytest.raises(jvo.JvoError, match="memory|GiB|GB"):
        jvo.Planner(jvo.Params(horizon=400), scen)
