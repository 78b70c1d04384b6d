"""Condensed prediction matrices and covariance propagation (SPEC §1).

``X = Sx x0 + Su U`` with ``X = [x_1; …; x_N]``, ``U = [u_0; …; u_{N-1}]``, and
``Sigma_k = sum_{l<k} A^l W (A^l)ᵀ + A^k P (A^k)ᵀ`` for ``k = 1..N`` (independent of ``U``).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

__all__ = ["prediction_matrices", "covariances"]


@functools.partial(jax.jit, static_argnames="horizon")
def prediction_matrices(A, B, horizon: int):
    """Condensed prediction matrices.

    Args:
        A: (nx, nx) state matrix; B: (nx, nu) input matrix; horizon: N >= 1 (static).

    Returns:
        Sx: (N, nx, nx), ``Sx[k-1] = A^k``.
        Su: (N, nx, N*nu), ``Su[k-1] = [A^{k-1}B, A^{k-2}B, …, B, 0, …, 0]``.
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
def covariances(A, W, P, horizon: int):
    """State covariances of the prediction, by the recursion ``Σ_{k+1} = A Σ_k Aᵀ + W``, ``Σ_0 = P``.

    Args:
        A: (nx, nx); W: (nx, nx) process-noise covariance; P: (nx, nx) initial-belief covariance.

    Returns:
        Sigma: (N, nx, nx), ``Sigma[k-1] = Σ_k`` for ``k = 1..N``.
    """
    with jax.named_scope("covariances"):

        def step(S, _):
            S_next = A @ S @ A.T + W
            return S_next, S_next

        _, Sigma = jax.lax.scan(step, P, None, length=horizon)
        return 0.5 * (Sigma + jnp.swapaxes(Sigma, -1, -2))
