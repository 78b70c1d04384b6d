"""Prediction matrices and covariances against step-by-step rollouts and the closed form."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from jvo import Params
from jvo.models import double_integrator
from jvo.prediction import covariances, prediction_matrices


@settings(deadline=None, max_examples=25)
@given(
    N=st.integers(1, 12),
    tau=st.floats(0.01, 0.5),
    seed=st.integers(0, 2**31 - 1),
)
def test_prediction_matrices_equal_rollout(N, tau, seed):
    rng = np.random.default_rng(seed)
    model = double_integrator(tau)
    x0 = rng.normal(size=4)
    U = rng.normal(size=(N, 2))
    Sx, Su = (np.asarray(m) for m in prediction_matrices(model.A, model.B, N))
    x = x0.copy()
    for k in range(N):
        x = model.A @ x + model.B @ U[k]
        np.testing.assert_allclose(Sx[k] @ x0 + Su[k] @ U.ravel(), x, rtol=1e-12, atol=1e-12)


@settings(deadline=None, max_examples=15)
@given(seed=st.integers(0, 2**31 - 1), N=st.integers(1, 10))
def test_general_linear_model_prediction(seed, N):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(3, 3)) * 0.5
    B = rng.normal(size=(3, 2))
    x0, U = rng.normal(size=3), rng.normal(size=(N, 2))
    Sx, Su = (np.asarray(m) for m in prediction_matrices(A, B, N))
    x = x0
    for k in range(N):
        x = A @ x + B @ U[k]
        np.testing.assert_allclose(Sx[k] @ x0 + Su[k] @ U.ravel(), x, rtol=1e-10, atol=1e-10)


def test_covariance_recursion_equals_closed_form():
    p = Params()
    A, W, P = p.model.A, p.W, p.P
    N = 30
    Sigma = np.asarray(covariances(A, W, P, N))
    for k in range(1, N + 1):
        closed = (
            sum(np.linalg.matrix_power(A, l) @ W @ np.linalg.matrix_power(A, l).T for l in range(k))
            + np.linalg.matrix_power(A, k) @ P @ np.linalg.matrix_power(A, k).T
        )
        np.testing.assert_allclose(Sigma[k - 1], closed, rtol=1e-12, atol=1e-15)
    # SPEC §3: the velocity standard deviation grows as 0.1·sqrt(k) (plus the tiny P term).
    sv = np.sqrt(Sigma[:, 2, 2])
    np.testing.assert_allclose(sv, np.sqrt(1e-2 * np.arange(1, N + 1) + 1e-6), rtol=1e-12)


def test_covariance_matches_monte_carlo():
    p = Params()
    rng = np.random.default_rng(0)
    N, S = 8, 200_000
    Lw, Lp = np.linalg.cholesky(p.W), np.linalg.cholesky(p.P)
    x = rng.normal(size=(S, 4)) @ Lp.T
    for _ in range(N):
        x = x @ p.model.A.T + rng.normal(size=(S, 4)) @ Lw.T
    Sigma = np.asarray(covariances(p.model.A, p.W, p.P, N))[-1]
    emp = np.cov(x.T)
    d = np.diag(Sigma)
    stderr = np.sqrt((np.outer(d, d) + Sigma**2) / S)  # standard error of a sample covariance
    assert np.all(np.abs(emp - Sigma) <= 5 * stderr)
