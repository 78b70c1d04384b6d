"""Polygon obstacles: edge rows against an independent distance computation, the tightening, the
group filter, the planner's optimum against SCIP, and a Monte-Carlo check of the chance constraint."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull
from scipy.stats import norm

import bnb
import jvo
from jvo import obstacles as obs

SQUARE = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


def _polygon(seed: int, n_points: int = 7) -> np.ndarray:
    pts = np.random.default_rng(seed).uniform(-1.5, 1.5, size=(n_points, 2))
    return pts[ConvexHull(pts).vertices]  # scipy returns 2-D hulls counter-clockwise


def _still_team(points, poly, radius, epsilon=0.01, W=1e-16):
    """Team arrays for agents at rest at ``points`` with (almost) no noise: rows hold at U = 0
    exactly when the position clears an inflated edge."""
    n = len(points)
    params = jvo.Params(horizon=3, W=np.full(4, W), P=np.full(4, W), epsilon=epsilon)
    starts = np.array(points)
    scen = jvo.Scenario.__new__(jvo.Scenario)  # positions may lie inside: bypass start validation
    object.__setattr__(scen, "starts", starts)
    for name, value in dict(goals=starts + 50.0, radii=np.full(n, radius), obstacles=(poly,),
                            deltas=None, epsilons=None, planner={}, noise=1.0, name="t",
                            duration=1.0, description="").items():
        object.__setattr__(scen, name, value)
    planner = jvo.Planner(params, scen)
    states = np.concatenate([starts, np.zeros_like(starts)], axis=1)
    return planner, planner.team(states)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), radius=st.floats(0.0, 0.5))
def test_edge_rows_agree_with_an_independent_distance(seed, radius):
    poly = obs.check_polygon(_polygon(seed))
    pts = np.random.default_rng(seed + 1).uniform(-3.0, 3.0, size=(40, 2))
    _, team = _still_team(pts, poly, max(radius, 1e-6))
    valid = team.obs_valid[0]
    clear_rows = np.any(valid & (team.obs_lower[:, 0, 0] <= 1e-12), axis=1)  # (n,) U = 0 feasible
    sd = obs.signed_distance(pts, poly)
    r = max(radius, 1e-6)
    # Rows hold ⇒ the disc is clear (a supporting line separates them) ...
    assert np.all(sd[clear_rows] >= r - 1e-9)
    # ... and far enough out they must hold: the edge-inflated polygon lies within r / cos(φ/2)
    # of the polygon, φ the exterior angle at a vertex.
    a, _ = obs.halfplanes(poly)
    cos_half = np.sqrt((1.0 + np.sum(a * np.roll(a, 1, axis=0), axis=1)) / 2.0)
    far = sd >= r / cos_half.min() + 1e-9
    assert np.all(clear_rows[far])
    # Inside the polygon no row can hold.
    assert not np.any(clear_rows[sd < 0])


def test_tightening_is_zero_without_noise_and_grows_as_epsilon_falls():
    pts = np.array([[3.0, 0.2]])
    _, quiet = _still_team(pts, SQUARE, 0.2, W=0.0)
    assert np.all(quiet.obs_backoff == 0.0)
    backoffs = []
    for eps in (0.1, 0.01, 0.001):
        planner, team = _still_team(pts, SQUARE, 0.2, epsilon=eps, W=1e-3)
        Sp = np.asarray(planner.mats.SigmaP)  # (N, 2, 2)
        a, _ = obs.halfplanes(SQUARE)
        z = norm.ppf(1.0 - eps / (4 * 1))  # ε_on = ε / (m_o · |obstacles|)
        expected = z * np.sqrt(np.einsum("ed,kdf,ef->ke", a, Sp, a))
        np.testing.assert_allclose(team.obs_backoff[0, :, 0], expected, rtol=1e-10)
        np.testing.assert_allclose(team.obs_risk[0], eps / 4)
        backoffs.append(team.obs_backoff[0])
    assert np.all(backoffs[0] < backoffs[1]) and np.all(backoffs[1] < backoffs[2])
    assert np.all(np.diff(backoffs[2], axis=0) > 0)  # and with the step, as Σp_k grows


def test_inactive_groups_hold_for_every_input_in_the_box():
    rng = np.random.default_rng(3)
    params = jvo.Params(horizon=8)
    scen = jvo.Scenario(starts=[[-6.0, 0.0], [0.0, -1.6], [3.0, 3.0]], goals=[[6, 0], [0, 5], [-3, -3]],
                        radii=0.2, obstacles=(SQUARE,))
    planner = jvo.Planner(params, scen)
    states = np.concatenate([scen.starts, rng.normal(0, 2.0, (3, 2))], axis=1)
    team = planner.team(states)
    assert team.obs_active.any() and (~team.obs_active).any()
    LpSu = np.asarray(planner.mats.LpSu)
    for _ in range(200):
        U = rng.choice([-params.u_max, params.u_max], size=LpSu.shape[-1]) * rng.uniform(0, 1)
        for i in range(3):
            for k in np.flatnonzero(~team.obs_active[i, :, 0]):
                rows = team.obs_normals[0] @ (LpSu[k] @ U)
                assert np.any(rows >= team.obs_lower[i, k, 0] - 1e-9)


pyscipopt = pytest.importorskip("pyscipopt")


def test_plan_with_obstacles_is_optimal_against_scip():
    from tests.bnb.bnb_references import scip_big_m

    params = jvo.Params(horizon=6)
    wall = np.array([[0.5, -0.3], [1.5, -0.3], [1.5, 0.3], [0.5, 0.3]])
    tri = np.array([[-1.0, 0.8], [0.0, 0.8], [-0.5, 1.6]])
    scen = jvo.Scenario(starts=[[-0.5, 0.0], [2.5, 0.5], [0.0, -1.5]],
                        goals=[[2.5, 0.0], [-1.0, 0.0], [0.0, 2.5]], radii=0.2, obstacles=(wall, tri))
    planner = jvo.Planner(params, scen)
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(15):
        states = np.concatenate([scen.starts + rng.normal(0, 0.1, (3, 2)), rng.normal(0, 2.0, (3, 2))], 1)
        team = planner.team(states)
        for agent in range(3):
            prob = planner.agent_problem(team, agent)
            if not np.any(prob.group_obstacle >= 0):
                continue
            sol = bnb.solve(prob.qp)
            if sol.status == bnb.Status.INFEASIBLE:
                continue
            assert sol.status == bnb.Status.OPTIMAL
            ref = scip_big_m(prob.qp, M=params.big_m, time_limit=120.0)
            assert ref.status == "optimal"
            assert sol.objective == pytest.approx(ref.objective, rel=1e-6, abs=1e-6)
            checked += 1
        if checked >= 8:
            break
    assert checked >= 8


def test_corridor_plan_meets_each_allocated_edge_risk_by_monte_carlo():
    """Sample the open-loop noise of one corridor plan: every chosen (tightened) edge is violated
    with frequency ≤ its ε_on, up to a 99.9 % binomial upper confidence bound."""
    scen = jvo.scenarios.load("scenarios/corridor.toml")
    params = scen.params(jvo.Params(horizon=20))
    planner = jvo.Planner(params, scen)
    # Mid-way to the corridor, moving towards it: many active polygon groups.
    x0 = np.array([[scen.starts[0, 0], 2.0, 0.0, 3.0]])
    plan = planner.plan(x0, 0)
    assert not plan.stats.soft
    team = planner.team(x0)
    prob = planner.agent_problem(team, 0)
    poly_groups = np.flatnonzero(prob.group_obstacle >= 0)
    assert poly_groups.size >= 10
    m = params.model
    rng = np.random.default_rng(0)
    S = 200_000
    x = x0[0] + rng.multivariate_normal(np.zeros(4), params.P, size=S)
    U = plan.u
    pos = np.empty((params.horizon, S, 2))
    for k in range(params.horizon):
        x = x @ m.A.T + U[k] @ m.B.T + rng.multivariate_normal(np.zeros(4), params.W, size=S)
        pos[k] = x[:, :2]
    U_flat = U.ravel()
    binding = 0
    for g in poly_groups:
        o, k = prob.group_obstacle[g], prob.group_step[g]
        edge = plan.sides[g]
        a, c = obs.halfplanes(scen.obstacles[o])
        violated = pos[k] @ a[edge] < c[edge] + scen.radii[0]  # the untightened chance event
        eps_on = team.obs_risk[0, o]
        freq = violated.mean()
        half = 3.5 * np.sqrt(eps_on * (1 - eps_on) / S)  # ≈ 99.98 % one-sided normal bound
        assert freq <= eps_on + half, (o, k, edge, freq, eps_on)
        row = prob.n_always + prob.group_ptr[g] + edge
        if abs(prob.qp.A[row] @ U_flat - prob.qp.l[row]) < 1e-6:
            # A binding row is tightened exactly, not just conservatively: frequency ≈ ε_on.
            binding += 1
            assert abs(freq - eps_on) <= half, (o, k, edge, freq, eps_on)
    assert binding >= 1


def test_soft_plans_keep_polygon_geometry_and_only_drop_its_tightening():
    """Regression: with a geometry slack on polygon groups, a soft plan at speed cut a wall corner
    (0.16 m into the inflated wall) rather than brake. Polygon groups may only lose the tightening."""
    from jvo.soft import soften

    wall = np.array([[-30.0, 4.0], [30.0, 4.0], [30.0, 6.0], [-30.0, 6.0]])
    scen = jvo.Scenario(starts=[[0.0, 0.0]], goals=[[0.0, 3.0]], radii=[0.2], obstacles=(wall,))
    params = jvo.Params(horizon=20, epsilon=0.01)
    planner = jvo.Planner(params, scen)
    x0 = np.array([[0.0, 2.23, 0.0, 5.5]])  # 5.5 m/s, 1.6 m below a wall: it must brake, margins too late
    prob = planner.agent_problem(planner.team(x0), 0)
    assert bnb.solve(prob.qp).status == bnb.Status.INFEASIBLE
    soft = soften(prob, params)
    G = prob.group_step.size
    geom_ub = soft.qp.ub[soft.n_u + G:]
    assert np.all(geom_ub[prob.group_obstacle >= 0] == 0.0)
    sol = bnb.solve(soft.qp, node_limit=2000, time_limit=30.0)
    assert sol.x is not None
    U = sol.x[:soft.n_u]
    # The untightened (mean) geometry holds at every step: some inflated edge is satisfied.
    rows = prob.qp.A[prob.n_always:] @ U
    lower = prob.qp.l[prob.n_always:] - prob.backoff
    for g in range(G):
        sl = slice(prob.group_ptr[g], prob.group_ptr[g + 1])
        assert np.any(rows[sl] >= lower[sl] - 1e-6), g


def test_soft_steps_report_the_applied_steps_slack_apart_from_the_horizon_max():
    wall = np.array([[-30.0, 4.0], [30.0, 4.0], [30.0, 6.0], [-30.0, 6.0]])
    scen = jvo.Scenario(starts=[[0.0, 0.0]], goals=[[0.0, 3.0]], radii=[0.2], obstacles=(wall,))
    planner = jvo.Planner(jvo.Params(horizon=20, epsilon=0.01), scen)
    plan = planner.plan(np.array([[0.0, 2.23, 0.0, 5.5]]), 0)
    s = plan.stats
    assert s.soft and np.isfinite(s.max_slack) and s.max_slack > 0
    assert 0.0 <= s.first_slack <= s.max_slack
    assert s.first_slack < 0.5 * s.max_slack  # the far steps give up the most
    hard = planner.plan(np.array([[0.0, 0.0, 0.0, 0.0]]), 0)
    assert not hard.stats.soft and hard.stats.first_slack == 0.0 == hard.stats.max_slack
