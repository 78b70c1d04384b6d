"""Condensed prediction matrices and covariance propagation (SPEC §1).

``X = Sx x0 + Su U`` with ``X = [x_1; …; x_N]``, ``U = [u_0; …; u_{N-1}]``, and
``Sigma_k = sum_{l<k} A^l W (A^l)ᵀ + A^k P (A^k)ᵀ`` for ``k = 1..N`` (independent of ``U``).

With a pre-stabilising feedback (``Params.feedback``) the plan ``U = [v_0; …; v_{N-1}]`` holds
the *nominal* inputs of the policy ``u_0 = v_0``, ``u_k = v_k + K (x_k − x̄_k)`` (k ≥ 1), where
``x̄_k = Sx_k x̂_0 + Su_k U`` is the nominal (mean) path. The means are unchanged; the deviation
``e_k = x_k − x̄_k`` obeys ``e_1 = A e_0 + w_0``, ``e_{k+1} = (A + BK) e_k + w_k``, so its
covariance is bounded when ``A + BK`` is stable instead of growing like ``k³``
(`covariances` with ``A_cl``). The first input carries no feedback: the deviation of the true
state from the observation ``x̂_0`` is not observable when ``u_0`` is applied.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["prediction_matrices", "covariances", "lqr_gain"]


@functools.partial(jax.jit, static_argnames="horizon")
def prediction_matrices(A, B, horizon: int):
    """Condensed prediction matrices.

    Args:
        A: (nx, nx) float64 state matrix.
        B: (nx, nu) float64 input matrix.
        horizon: N >= 1 (static).

    Returns:
        Sx: (N, nx, nx) float64, ``Sx[k-1] = A^k``.
        Su: (N, nx, N*nu) float64, ``Su[k-1] = [A^{k-1}B, A^{k-2}B, …, B, 0, …, 0]``.
    """
    with jax.named_scope("prediction_matrices"):
        nx, nu = B.shape

        def step(Ak, _):
            return A @ Ak, Ak

        _, powers = jax.lax.scan(step, jnp.eye(nx, dtype=A.dtype), None, length=horizon + 1)
        # powers[l] = A^l, l = 0..N
        Sx = powers[1:]
        AlB = powers[:horizon] @ B  # shape: (N, nx, nu), A^l B
        k = jnp.arange(1, horizon + 1)[:, None]
        l = jnp.arange(horizon)[None, :]
        exponent = k - 1 - l  # block (k, l) is A^{k-1-l} B when l < k
        blocks = jnp.where(
            (exponent >= 0)[:, :, None, None], AlB[jnp.clip(exponent, 0, horizon - 1)], 0.0
        )  # shape: (N, N, nx, nu)
        Su = blocks.transpose(0, 2, 1, 3).reshape(horizon, nx, horizon * nu)
        return Sx, Su


@functools.partial(jax.jit, static_argnames="horizon")
def covariances(A, W, P, horizon: int, A_cl=None):
    """State covariances of the prediction, by the recursion ``Σ_{k+1} = A Σ_k Aᵀ + W``, ``Σ_0 = P``.

    Args:
        A: (nx, nx) float64 state matrix.
        W: (nx, nx) float64 process-noise covariance [m², m², m²/s², m²/s² on the diagonal].
        P: (nx, nx) float64 initial-belief covariance, in the same units.
        horizon: N >= 1 (static).
        A_cl: optional (nx, nx) float64 closed-loop matrix ``A + BK`` of a feedback on the deviation from
            the nominal path: then ``Σ_1 = A P Aᵀ + W`` and ``Σ_{k+1} = A_cl Σ_k A_clᵀ + W``
            (k ≥ 1; the first input has no feedback, see the module docstring).

    Returns:
        Sigma: (N, nx, nx) float64, ``Sigma[k-1] = Σ_k`` for ``k = 1..N``.
    """
    with jax.named_scope("covariances"):
        if A_cl is None:

            def step(S, _):
                S_next = A @ S @ A.T + W
                return S_next, S_next

            _, Sigma = jax.lax.scan(step, P, None, length=horizon)
        else:

            def step(S, k):
                Ak = jnp.where(k == 0, A, A_cl)
                S_next = Ak @ S @ Ak.T + W
                return S_next, S_next

            _, Sigma = jax.lax.scan(step, P, jnp.arange(horizon))
        return 0.5 * (Sigma + jnp.swapaxes(Sigma, -1, -2))


def lqr_gain(A, B, Q, R) -> np.ndarray:
    """(nu, nx) gain ``K = −(R + BᵀXB)⁻¹ BᵀXA`` of the infinite-horizon discrete LQR of
    ``(A, B, Q, R)``, X the stabilising solution of the discrete algebraic Riccati equation
    (numpy / scipy; computed once per `jvo.Params`). ``A + BK`` is then Schur stable.

    Args:
        A: (nx, nx) float64 state matrix.
        B: (nx, nu) float64 input matrix.
        Q: (nx, nx) float64 state weight (positive semidefinite).
        R: (nu, nu) float64 input weight (positive definite).

    Raises:
        ValueError: the Riccati equation has no stabilising solution (``(A, B)`` not
            stabilisable, or ``(A, Q)`` with an unstable mode that Q does not see).
    """
    import scipy.linalg

    A, B, Q, R = (np.asarray(m, dtype=np.float64) for m in (A, B, Q, R))
    try:
        X = scipy.linalg.solve_discrete_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as err:
        raise ValueError(f"the discrete Riccati equation of (A, B, Q, R) has no solution: {err}") from None
    K = -np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)
    rho = np.max(np.abs(np.linalg.eigvals(A + B @ K)))
    if not np.all(np.isfinite(K)) or rho >= 1.0:
        raise ValueError(f"the LQR gain does not stabilise A + BK (spectral radius {rho:.4g}).")
    return K
