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


def _joint_closed_form(params, N):
    """(N·nx, N·nx) joint covariance of x_1..x_N: Cov(x_k, x_j) = A^{k-j} Σ_j for k ≥ j (numpy)."""
    A, nx = params.model.A, params.model.nx
    S, covs = params.P.copy(), []
    for _ in range(N):
        S = A @ S @ A.T + params.W
        covs.append(S)
    C = np.zeros((N, nx, N, nx))
    for k in range(N):
        for j in range(k + 1):
            C[k, :, j] = np.linalg.matrix_power(A, k - j) @ covs[j]
            C[j, :, k] = C[k, :, j].T
    return C.reshape(N * nx, N * nx)


def _spd(rng, scale):
    M = rng.normal(size=(4, 4))
    return scale * (M @ M.T / 4 + 0.1 * np.eye(4))


def test_noise_map_equals_the_step_by_step_recursion():
    """mean + G z (the rollout's one matrix product) against x_1 = x̄_1 + C1 z_0,
    x_{k+1} = A x_k + B u_k + W^½ z_k; and G Gᵀ is the closed-form joint covariance of x_1..x_N."""
    rng = np.random.default_rng(3)
    params = jvo.Params(horizon=7, P=_spd(rng, 1e-2), W=_spd(rng, 1e-3))
    A, B, C1, Wh = (np.asarray(a) for a in rollouts.sampling._model_arrays(params))
    np.testing.assert_allclose(C1 @ C1.T, A @ params.P @ A.T + params.W, atol=1e-15)
    np.testing.assert_allclose(Wh @ Wh.T, params.W, atol=1e-15)
    x0, us, z = rng.normal(size=4), rng.normal(size=(7, 2)), rng.normal(size=(7, 4))
    x, ref = A @ x0 + B @ us[0] + C1 @ z[0], []
    ref.append(x)
    for k in range(1, 7):
        x = A @ x + B @ us[k] + Wh @ z[k]
        ref.append(x)
    G = np.asarray(rollouts.sampling._noise_map(*(jax.numpy.asarray(a) for a in (A, C1, Wh)), 7))
    mean = np.asarray(rollouts.sampling._mean_paths(x0[None], us[None], A, B))[0]
    np.testing.assert_allclose(mean + np.einsum("kxjy,jy->kx", G, z), np.array(ref), atol=1e-12)
    G = G.reshape(28, 28)
    np.testing.assert_allclose(G @ G.T, _joint_closed_form(params, 7), atol=1e-14)
    assert np.all(np.triu(G.reshape(7, 4, 7, 4).transpose(0, 2, 1, 3).any(axis=(2, 3)), 1) == 0)


def test_unit_normals_are_jax_normals_two_per_64_bit_word():
    """Each 32-bit half of a word goes through jax.random.normal's transform, bit for bit; the
    halves are uncorrelated standard normals with the right tails (tolerances from the size)."""
    key = jax.random.key(5)
    words = jax.random.bits(key, (4096,), jax.numpy.uint32)
    np.testing.assert_array_equal(
        np.asarray(rollouts.sampling._standard_normals(words)),
        np.asarray(jax.random.normal(key, (4096,), jax.numpy.float32)),
    )
    n = 500_000
    z = np.asarray(rollouts.sampling._unit_normals(key, (n, 2)), dtype=np.float64)
    assert z.dtype == np.float64 and z.shape == (n, 2)
    hi, lo = z[:, 0], z[:, 1]  # the two halves of the same words
    tol = 5 / np.sqrt(n)
    assert abs(hi.mean()) < tol and abs(lo.mean()) < tol and abs(np.mean(hi * lo)) < tol
    assert abs(hi.var() - 1) < 5 * np.sqrt(2 / n) and abs(lo.var() - 1) < 5 * np.sqrt(2 / n)
    for t in (1.0, 2.0, 3.0):
        k = np.count_nonzero(np.abs(z) > t)
        lo_, hi_ = rollouts.wilson_interval(np.array([k]), 2 * n, 0.999)
        assert lo_[0] <= 2 * norm.sf(t) <= hi_[0], (t, k / (2 * n))
    odd = np.asarray(rollouts.sampling._unit_normals(key, (3, 5)))
    assert odd.shape == (3, 5) and np.all(np.isfinite(odd))


def test_rollout_joint_distribution_matches_the_closed_form():
    """Two agents over several chunks (the last one overlapping): the sample mean and the whole
    joint covariance of x_1..x_N (across steps and across agents, which must be independent) are
    within a Bonferroni-corrected normal tolerance, from the sample size, of the closed form."""
    rng = np.random.default_rng(4)
    params = jvo.Params(horizon=6, P=_spd(rng, 1e-2), W=_spd(rng, 1e-2))
    x0s, us = rng.normal(size=(2, 4)), rng.normal(size=(2, 6, 2))
    S = 50_000
    chunk = rollouts.sampling._chunk_samples(S, 2 * 6 * 4)
    assert chunk < S and S % chunk != 0  # more than one chunk, the last clamped
    xs = np.asarray(rollouts.rollout(x0s, us, params, jax.random.key(11), S))
    assert xs.shape == (S, 2, 6, 4) and xs.dtype == np.float64
    assert np.unique(xs[:, 0, 0, 0]).size == S  # no sample drawn twice
    C = _joint_closed_form(params, 6)
    means = np.stack([_closed_form(params, x0, u)[0] for x0, u in zip(x0s, us, strict=True)]).reshape(2, 24)
    d = xs.reshape(S, 2, 24) - means  # deviations from the exact means
    Call = np.kron(np.eye(2), C)  # agents independent: block diagonal
    v = np.diag(Call)
    emp = np.einsum("sa,sb->ab", d.reshape(S, 48), d.reshape(S, 48)) / S
    z = norm.ppf(1 - 0.001 / (2 * (48 + 48 * 48)))  # Bonferroni over every mean and entry
    assert np.all(np.abs(d.reshape(S, 48).mean(0)) < z * np.sqrt(v / S))
    sd = np.sqrt((np.outer(v, v) + Call**2) / S)  # sd of the mean of d_a d_b (exact mean)
    assert np.all(np.abs(emp - Call) < z * sd), np.max(np.abs(emp - Call) / sd)


def test_rollout_is_reproducible_from_its_key():
    params = jvo.Params(horizon=5)
    rng = np.random.default_rng(6)
    x0s, us = rng.normal(size=(3, 4)), rng.normal(size=(3, 5, 2))
    a = np.asarray(rollouts.rollout(x0s, us, params, jax.random.key(1), 30_000))
    b = np.asarray(rollouts.rollout(x0s, us, params, jax.random.key(1), 30_000))
    c = np.asarray(rollouts.rollout(x0s, us, params, jax.random.key(2), 30_000))
    np.testing.assert_array_equal(a, b)
    assert not np.any(a == c)
    one = np.asarray(rollouts.rollout_plan(x0s[0], us[0], params, jax.random.key(1), 100))
    assert one.shape == (100, 5, 4)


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


def test_violation_counts_equal_numpy_counting_of_the_rollout_samples():
    """Same key and chunk: the counting kernel (rows as affine maps of the normals) counts exactly
    what numpy counts on `rollout`'s sample paths, for several agents, groups, sides and steps."""
    rng = np.random.default_rng(8)
    params = jvo.Params(horizon=6, P=_spd(rng, 1e-2), W=_spd(rng, 1e-2))
    n, N, G, M = 2, 6, 5, 3
    x0s, us = rng.normal(size=(n, 4)), rng.normal(size=(n, N, 2))
    chunk = rollouts.sampling._chunk_samples(10**6, n * N * 4)
    S = 2 * chunk  # whole chunks: rollout and counts draw the same normals
    xs = np.asarray(rollouts.rollout(x0s, us, params, jax.random.key(9), S))
    L = params.model.Lv
    steps = rng.integers(0, N, size=(n, G))
    normals = rng.normal(size=(n, G, M, 2))
    ys = np.einsum("ax,sikx->sika", L, xs)[:, np.arange(n)[:, None], steps]  # shape: (S, n, G, 2)
    value = np.einsum("sigd,igmd->sigm", ys, normals)
    bounds = value.mean(0) + value.std(0) * rng.uniform(-1, 1, size=(n, G, M))
    valid = rng.random((n, G, M)) < 0.8
    active = np.zeros((n, G, M), bool)
    active[np.arange(n)[:, None], np.arange(G), rng.integers(0, M, size=(n, G))] = True
    active &= valid
    block = rollouts.RowBlock(
        kind="test",
        output=rollouts.VELOCITY,
        normals=normals,
        bounds=bounds,
        steps=steps,
        others=np.zeros((n, G), int),
        sides=np.broadcast_to(np.arange(M), (n, G, M)).copy(),
        risk=np.full((n, G, M), 0.01),
        active=active,
        valid=valid,
        budget=np.full(n, 0.1),
    )
    counts = rollouts.violation_counts(block, x0s, us, params, jax.random.key(9), S, chunk)
    assert counts["n_samples"] == S
    bad = (value < bounds) & valid
    inside = np.all(bad | ~valid, axis=-1) & np.any(valid, axis=-1)
    at_step = steps[None, :, :, None] == np.arange(N)  # shape: (1, n, G, N)
    joint = np.any(np.any(bad & active, axis=-1)[..., None] & at_step, axis=2)
    joint_groups = np.any(inside[..., None] & at_step, axis=2)
    np.testing.assert_array_equal(counts["rows"], bad.sum(0))
    np.testing.assert_array_equal(counts["groups"], inside.sum(0))
    np.testing.assert_array_equal(counts["joint"], joint.sum(0))
    np.testing.assert_array_equal(counts["joint_groups"], joint_groups.sum(0))
    np.testing.assert_array_equal(counts["horizon"], np.any(joint, axis=-1).sum(0))
    assert 0 < counts["rows"].sum() < bad.size and 0 < counts["groups"].sum()


def _team_at(n, t, seed=0):
    scen = jvo.scenarios.antipodal_circle(n, 4.0, 0.2)
    # no wall-clock budget: the same hard plans however loaded the machine (at 20 ms and a load
    # of 6-7 on 2 cores the 6-agent step 9 had no hard plan left to check)
    params = jvo.Params(horizon=20, solver=jvo.SolverOptions(time_budget=60.0))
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
    params = scen.params(
        solver=jvo.SolverOptions(time_budget=60.0)
    )  # the hard optimum, however loaded the machine
    planner = jvo.Planner(params, scen)
    states = scen.initial_states.copy()
    states[:, 3] = 1.0  # moving into the corridor
    report = rollouts.empirical_risk(planner, states, n_samples=20_000, seed=3)
    r = report.rows
    obs = (r["kind"] == "obstacle") & r["active"] & ~r["soft"]
    assert obs.sum() >= 10, "the corridor plan should have active polygon rows"
    lo, _ = rollouts.wilson_interval(r["violations"][obs], report.n_samples, 1 - 0.01 / obs.sum())
    assert np.all(lo <= r["allocated"][obs])
