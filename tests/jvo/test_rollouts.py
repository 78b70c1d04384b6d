"""Open-loop Monte-Carlo rollouts against closed-form Gaussian probabilities and the risk bounds."""

import jax
import numpy as np
import pytest
from scipy.stats import norm

import jvo
from jvo import rollouts
from jvo.prediction import covariances, prediction_matrices


def _closed_form(params, x0, us):
    """Mean and covariance of x_1..x_N by independent numpy recursion."""
    A, B = params.model.A, params.model.B
    x, S = x0.copy(), params.P.copy()
    means, covs = [], []
    for u in us:
        x = A @ x + B @ u
        S = A @ S @ A.T + params.W
        means.append(x)
        covs.append(S)
    return np.array(means), np.array(covs)


def test_wilson_interval_endpoints_solve_the_score_equation():
    k, n, c = np.array([0, 3, 50, 100]), 100, 0.95
    lo, hi = rollouts.wilson_interval(k, n, c)
    z = norm.ppf(0.975)
    p_hat = k / n
    for p in (lo, hi):
        inside = p[(p > 0) & (p < 1)]
        ph = p_hat[(p > 0) & (p < 1)]
        np.testing.assert_allclose((ph - inside) ** 2, z * z * inside * (1 - inside) / n, rtol=1e-9)
    assert lo[0] == 0.0 and hi[-1] == 1.0 and np.all(lo <= p_hat) and np.all(p_hat <= hi)


def test_rollout_mean_and_covariance_match_the_prediction():
    params = jvo.Params(horizon=6, P=(1e-2, 1e-2, 1e-2, 1e-2))
    rng = np.random.default_rng(1)
    x0, us = rng.normal(size=4), rng.normal(size=(6, 2))
    xs = np.asarray(rollouts.rollout_plan(x0, us, params, jax.random.key(0), 40_000))
    mean, cov = _closed_form(params, x0, us)
    Sx, Su = (np.asarray(a) for a in prediction_matrices(params.model.A, params.model.B, 6))
    np.testing.assert_allclose(mean, Sx @ x0 + Su @ us.ravel(), atol=1e-12)
    np.testing.assert_allclose(
        cov, np.asarray(covariances(params.model.A, params.W, params.P, 6)), atol=1e-12
    )
    se = np.sqrt(np.diagonal(cov, axis1=1, axis2=2) / xs.shape[0])
    assert np.all(np.abs(xs.mean(0) - mean) < 5 * se)
    emp = np.einsum("ski,skj->kij", xs - mean, xs - mean) / xs.shape[0]
    d = np.diagonal(cov, axis1=1, axis2=2)
    sd_emp = np.sqrt((d[:, :, None] * d[:, None, :] + cov**2) / xs.shape[0])
    assert np.all(np.abs(emp - cov) < 5 * sd_emp)
    team = np.asarray(
        rollouts.rollout(np.stack([x0, x0]), np.stack([us, -us]), params, jax.random.key(0), 100)
    )
    assert team.shape == (100, 2, 6, 4)


def test_noise_map_equals_the_step_by_step_recursion():
    """mean + G z (the rollout's one matrix product) against x_{k+1} = A x_k + B u_k + W^½ z_{k+1}."""
    params = jvo.Params(horizon=7, P=(1e-2, 2e-2, 3e-2, 4e-2))
    A, B, Ph, Wh = (np.asarray(a) for a in rollouts.sampling._model_arrays(params))
    rng = np.random.default_rng(3)
    x0, us, z = rng.normal(size=4), rng.normal(size=(7, 2)), rng.normal(size=(8, 4))
    x, ref = x0 + Ph @ z[0], []
    for k in range(7):
        x = A @ x + B @ us[k] + Wh @ z[k + 1]
        ref.append(x)
    G = np.asarray(rollouts.sampling._noise_map(*(jax.numpy.asarray(a) for a in (A, Ph, Wh)), 7))
    mean = np.asarray(rollouts.sampling._mean_paths(x0[None], us[None], A, B))[0]
    np.testing.assert_allclose(mean + np.einsum("kxjy,jy->kx", G, z), np.array(ref), atol=1e-12)


@pytest.mark.parametrize("output", [rollouts.VELOCITY, rollouts.POSITION])
def test_empirical_violation_of_tightened_rows_matches_the_closed_form(output):
    """Rows n·(L x_{k+1}) ≥ b at a known mean and covariance: tightened to δ exactly, and two
    arbitrary offsets; the closed-form Gaussian probability lies in the 99.9% Wilson interval."""
    params = jvo.Params(horizon=10, P=(1e-3, 1e-3, 1e-2, 1e-2))
    rng = np.random.default_rng(2)
    x0, us = np.array([0.0, 0.0, 1.0, -0.5]), rng.normal(0, 2, size=(10, 2))
    mean, cov = _closed_form(params, x0, us)
    L = params.model.Lv if output == rollouts.VELOCITY else params.model.Lp
    steps = np.array([0, 4, 9])
    normals = rng.normal(size=(3, 2))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    y = np.einsum("ax,kx->ka", L, mean[steps])
    sd = np.sqrt(np.einsum("ga,gab,gb->g", normals, L @ cov[steps] @ L.T, normals))
    delta = 0.02
    g = float(jvo.risk.quantile(delta)) * sd  # the tightening of jvo.risk
    # row 0: the mean sits exactly on the tightened bound (probability δ); rows 1, 2: arbitrary
    bounds = np.einsum("ga,ga->g", normals, y) - np.array([g[0], 0.3 * sd[1], -0.5 * sd[2]])
    block = rollouts.RowBlock(
        kind="test",
        output=output,
        normals=normals[None, :, None],
        bounds=bounds[None, :, None],
        steps=steps[None],
        others=np.zeros((1, 3), int),
        sides=np.zeros((1, 3, 1), int),
        risk=np.full((1, 3, 1), delta),
        active=np.ones((1, 3, 1), bool),
        valid=np.ones((1, 3, 1), bool),
        budget=np.array([0.1]),
    )
    counts = rollouts.violation_counts(block, x0[None], us[None], params, jax.random.key(7), 100_000)
    S = counts["n_samples"]
    exact = norm.cdf((bounds - np.einsum("ga,ga->g", normals, y)) / sd)
    np.testing.assert_allclose(exact[0], delta, rtol=1e-9)
    lo, hi = rollouts.wilson_interval(counts["rows"][0, :, 0], S, 0.999)
    assert np.all((lo <= exact) & (exact <= hi)), (counts["rows"][0, :, 0] / S, exact)
    # one side per group: the group event equals the row event; joint at step k = that row
    np.testing.assert_array_equal(counts["groups"][0], counts["rows"][0, :, 0])
    np.testing.assert_array_equal(counts["joint"][0, steps], counts["rows"][0, :, 0])


def _team_at(n, t, seed=0):
    scen = jvo.scenarios.antipodal_circle(n, 4.0, 0.2)
    params = jvo.Params(horizon=20)
    run = jvo.simulate(scen, jvo.Planner(params, scen), steps=t + 1, seed=seed)
    planner = jvo.Planner(params, scen)
    return planner, run.observed[t]


@pytest.mark.parametrize(
    ("n", "t"),
    [
        (6, 9),
        pytest.param(4, 12, marks=pytest.mark.slow),
        pytest.param(6, 15, marks=pytest.mark.slow),
    ],
)
def test_circle_plans_keep_every_row_within_its_allocated_risk(n, t):
    """10^5 rollouts of every agent's plan: each active row of a hard plan, and each agent's
    per-step joint risk, is not significantly above its bound (Bonferroni over the rows)."""
    planner, states = _team_at(n, t)
    report = rollouts.empirical_risk(planner, states, n_samples=100_000, seed=t)
    r = report.rows
    hard = r["active"] & ~r["soft"]
    assert hard.sum() >= 20
    ratio = r["frequency"][hard] / r["allocated"][hard]
    assert ratio.max() > 0.8  # some rows are tight: the check has teeth
    conf = 1 - 0.01 / hard.sum()
    lo, _ = rollouts.wilson_interval(r["violations"][hard], report.n_samples, conf)
    assert np.all(lo <= r["allocated"][hard]), np.sort(ratio)[-5:]
    j = report.joint
    hard_agents = ~j["soft"]
    lo_j, _ = rollouts.wilson_interval(
        j["frequency"][hard_agents] * report.n_samples, report.n_samples, 1 - 0.01 / j["frequency"].size
    )
    assert np.all(lo_j <= j["budget"][hard_agents])
    assert np.all(j["inside"] <= j["frequency"] + 1e-12)  # inside VO ⊂ an active row violated
    assert report.to_markdown(3).count("\n") == 4


def test_rows_of_an_obstacle_map_are_within_their_bounds():
    from pathlib import Path

    scen = jvo.scenarios.load(Path(__file__).resolve().parents[2] / "scenarios" / "corridor.toml")
    params = scen.params(time_budget=60.0)  # the hard optimum, however loaded the machine
    planner = jvo.Planner(params, scen)
    states = scen.initial_states.copy()
    states[:, 3] = 1.0  # moving into the corridor
    report = rollouts.empirical_risk(planner, states, n_samples=20_000, seed=3)
    r = report.rows
    obs = (r["kind"] == "obstacle") & r["active"] & ~r["soft"]
    assert obs.sum() >= 10, "the corridor plan should have active polygon rows"
    lo, _ = rollouts.wilson_interval(r["violations"][obs], report.n_samples, 1 - 0.01 / obs.sum())
    assert np.all(lo <= r["allocated"][obs])
