"""The pre-stabilising feedback of `jvo.Params.feedback`: its covariance against an explicit
Monte-Carlo of the policy and the stationary Lyapunov solution, its input box against a
Monte-Carlo of the policy's inputs, and the planner's plans against `jvo.rollouts`."""

from pathlib import Path

import jax
import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import norm

import jvo
from jvo import rollouts
from jvo.prediction import covariances, lqr_gain, prediction_matrices
from jvo.problem import qp_matrices

ROOT = Path(__file__).resolve().parents[2]


def _policy_rollout(params, x0, vs, n_samples, rng):
    """Explicit numpy Monte-Carlo of the policy u_0 = v_0, u_k = v_k + K (x_k − x̄_k):
    states (S, N, nx) and applied inputs (S, N, nu). Independent of `jvo.prediction`."""
    A, B, K = params.model.A, params.model.B, params.feedback_gain
    S, N, nx = n_samples, vs.shape[0], A.shape[0]
    x = x0 + rng.multivariate_normal(np.zeros(nx), params.P, size=S)
    xbar = np.array(x0, dtype=float)
    xs, us = np.empty((S, N, nx)), np.empty((S, N, B.shape[1]))
    for k in range(N):
        u = vs[k] + (0.0 if k == 0 else (x - xbar) @ K.T)
        w = rng.multivariate_normal(np.zeros(nx), params.W, size=S)
        x = x @ A.T + u @ B.T + w
        xbar = A @ xbar + B @ vs[k]
        xs[:, k], us[:, k] = x, u
    return xs, us


def _cov_close(samples, mean, cov, n_sigma=5.0):
    """Sample mean and covariance within n_sigma standard errors of (mean, cov), per entry."""
    S = samples.shape[0]
    d = np.diagonal(cov, axis1=-2, axis2=-1)
    assert np.all(np.abs(samples.mean(0) - mean) < n_sigma * np.sqrt(d / S) + 1e-12)
    dev = samples - mean
    emp = np.einsum("ski,skj->kij", dev, dev) / S
    se = np.sqrt((d[..., :, None] * d[..., None, :] + cov**2) / S)
    assert np.all(np.abs(emp - cov) < n_sigma * se), np.max(np.abs(emp - cov) / se)


def test_lqr_gain_solves_the_riccati_equation_and_stabilises():
    p = jvo.Params()
    A, B, Q, R = p.model.A, p.model.B, p.Q, p.R
    K = lqr_gain(A, B, Q, R)
    X = scipy.linalg.solve_discrete_are(A, B, Q, R)
    # K is the minimiser of the one-step Bellman equation: its derivative in u vanishes
    np.testing.assert_allclose((R + B.T @ X @ B) @ K + B.T @ X @ A, 0.0, atol=1e-9)
    assert np.max(np.abs(np.linalg.eigvals(A + B @ K))) < 1.0
    with pytest.raises(ValueError):
        lqr_gain(np.eye(2) * 2.0, np.zeros((2, 1)), np.eye(2), np.eye(1))  # not stabilisable


@settings(deadline=None, max_examples=8)
@given(
    scale=st.floats(0.25, 4.0),
    tau=st.sampled_from([0.05, 0.1]),
    seed=st.integers(0, 2**31 - 1),
)
def test_feedback_covariance_equals_a_monte_carlo_of_the_policy(scale, tau, seed):
    params = jvo.Params(
        horizon=12,
        tau=tau,
        feedback="lqr",
        W=tuple(scale * np.array([1e-4, 1e-4, 1e-2, 1e-2])),
        P=(1e-3,) * 4,
    )
    rng = np.random.default_rng(seed)
    x0, vs = rng.normal(size=4), rng.normal(size=(12, 2))
    xs, _ = _policy_rollout(params, x0, vs, 20_000, rng)
    A, B = params.model.A, params.model.B
    Sx, Su = (np.asarray(m) for m in prediction_matrices(A, B, 12))
    mean = Sx @ x0 + Su @ vs.ravel()  # the means are those of the nominal inputs
    cov = np.asarray(covariances(A, params.W, params.P, 12, params.closed_loop))
    _cov_close(xs, mean, cov)
    # the jvo.rollouts sampler rolls out the same policy
    ys = np.asarray(rollouts.rollout_plan(x0, vs, params, jax.random.key(seed % 1000), 20_000))
    _cov_close(ys, mean, cov)


def test_open_loop_rollout_does_not_match_the_feedback_covariance():
    """The check above has teeth: the open-loop covariance is far outside its tolerance."""
    params = jvo.Params(horizon=12, feedback="lqr")
    A = params.model.A
    closed = np.asarray(covariances(A, params.W, params.P, 12, params.closed_loop))
    opened = np.asarray(covariances(A, params.W, params.P, 12))
    np.testing.assert_array_equal(closed[0], opened[0])  # no feedback on the first input
    assert opened[-1, 0, 0] > 5 * closed[-1, 0, 0]


def test_feedback_covariance_is_bounded_where_the_open_loop_one_grows():
    params = jvo.Params(feedback="lqr")
    A, W, P = params.model.A, params.W, params.P
    A_cl = params.closed_loop
    N = 400
    opened = np.asarray(covariances(A, W, P, N))
    closed = np.asarray(covariances(A, W, P, N, A_cl))
    # open loop: position variance ~ k³ (doubling k multiplies it by about 8)
    ratio = opened[N - 1, 0, 0] / opened[N // 2 - 1, 0, 0]
    assert 7.0 < ratio < 8.5
    # feedback: converges to the stationary Lyapunov solution Σ = A_cl Σ A_clᵀ + W
    stationary = scipy.linalg.solve_discrete_lyapunov(A_cl, W)
    np.testing.assert_allclose(closed[-1], stationary, rtol=1e-6, atol=1e-12)
    assert np.all(np.diagonal(closed, axis1=1, axis2=2) <= np.diag(stationary) * (1 + 1e-6) + np.diag(P))


@pytest.mark.parametrize("risk", [0.01, 0.2])
def test_the_tightened_input_box_holds_with_the_allocated_probability(risk):
    """Nominal inputs at the corners of the tightened box (the worst case): the policy's input
    leaves |u| ≤ u_max with the closed-form probability, which is at most η, per step."""
    params = jvo.Params(horizon=10, feedback="lqr", input_risk=risk)
    b = params.feedback_input_backoff  # shape: (N, nu)
    assert np.all(b[0] == 0.0) and np.all(b[1:] > 0.0)
    vs = params.u_max - b  # the upper corner of every step's box
    rng = np.random.default_rng(0)
    S = 200_000
    _, us = _policy_rollout(params, np.zeros(4), vs, S, rng)
    out = np.any(np.abs(us) > params.u_max, axis=-1)  # shape: (S, N)
    assert not out[:, 0].any()
    freq = out[:, 1:].mean(0)
    # exact: each axis crosses its upper bound with η/(2 nu); the axes of K Σ Kᵀ are independent here
    nu = 2
    q = risk / (2 * nu)
    exact = 1 - (1 - q) ** nu
    lo, hi = rollouts.wilson_interval(out[:, 1:].sum(0), S, 1 - 0.001 / freq.size)
    assert np.all((lo <= exact) & (exact <= hi)), (freq, exact)
    assert exact <= risk
    # the back-off is the normal quantile of the input spread, recomputed from the Monte-Carlo
    sd = us[:, 1:].std(0)
    np.testing.assert_allclose(b[1:], norm.ppf(1 - q) * sd, rtol=0.02)


def test_params_refuse_a_feedback_box_that_would_be_empty():
    with pytest.raises(jvo.ParamsError, match="empties the box"):
        jvo.Params(feedback="lqr", u_max=1.0)
    with pytest.raises(jvo.ParamsError, match="feedback must be None or 'lqr'"):
        jvo.Params(feedback="pid")
    assert jvo.Params.parse_field("feedback", "lqr") == "lqr"
    assert jvo.Params.parse_field("feedback", "none") is None
    scen = jvo.scenarios.antipodal_circle(2, 2.0, 0.2)
    scen = jvo.Scenario(starts=scen.starts, goals=scen.goals, radii=scen.radii, u_max=[10.0, 2.0])
    with pytest.raises(jvo.ParamsError, match="agents \\[1\\]"):
        jvo.Planner(jvo.Params(feedback="lqr"), scen)


def test_default_has_no_feedback_terms():
    """feedback=None: no gain, zero input back-off and reach loss, the paper's covariances."""
    p = jvo.Params()
    assert p.feedback is None and p.feedback_gain is None and p.closed_loop is None
    mats = qp_matrices(p)
    assert not np.any(np.asarray(mats.input_backoff)) and not np.any(np.asarray(mats.reach_loss))
    A, S, ref = p.model.A, p.P.copy(), []
    for _ in range(p.horizon):
        S = A @ S @ A.T + p.W
        ref.append(S[2:, 2:])
    np.testing.assert_allclose(np.asarray(mats.SigmaV), np.array(ref), rtol=1e-12)


def test_feedback_plans_keep_their_rows_and_box_under_the_policy_rollout():
    """A corridor plan with feedback: its box is the tightened one, and 10^5 rollouts of the
    policy keep every active row of the hard plan within its allocated risk."""
    scen = jvo.scenarios.load(ROOT / "scenarios" / "corridor.toml")
    params = scen.params(solver=jvo.SolverOptions(time_budget=60.0), feedback="lqr")
    planner = jvo.Planner(params, scen)
    states = scen.initial_states.copy()
    states[:, 1] = 2.0
    states[:, 3] = 2.0  # heading for the funnel
    team = planner.team(states)
    plans = planner.plan_team(team, states)
    assert not plans[0].stats.soft
    b = params.feedback_input_backoff
    assert np.all(np.abs(plans[0].u) <= params.u_max - b + 1e-7)
    report = rollouts.empirical_risk(planner, states, plans, team, n_samples=100_000, seed=5)
    r = report.rows
    act = r["active"] & ~r["soft"]
    assert act.sum() >= 10
    conf = 1 - 0.01 / act.sum()
    lo, _ = rollouts.wilson_interval(r["violations"][act], report.n_samples, conf)
    assert np.all(lo <= r["allocated"][act]), np.max(r["frequency"][act] / r["allocated"][act])
    assert report.within_bounds
