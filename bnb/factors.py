"""Factorisations of the Hessian P, cached by its exact bytes.

A planner poses many problems with one P (its cost does not change between control steps or
agents). Its eigenvalues (the PSD check of `bnb.DisjunctiveQP`) and its Cholesky factor (the dual
active-set method, the closed-form child bounds) are computed once per distinct matrix: the cache
is keyed by the bytes of P, so equal values hit it whatever array holds them.
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.linalg

__all__ = ["cholesky_factors", "extreme_eigenvalues"]

_CACHE_MAX_N = 256  # larger P are decomposed every time (their bytes would make large keys)


@functools.lru_cache(maxsize=16)
def _extreme_eigenvalues(data: bytes, n: int) -> tuple[float, float]:
    """Smallest and largest eigenvalue of the symmetric (n, n) float64 matrix with bytes ``data``.

    Cached by the exact bytes: callers such as a planner build many problems with the same P, so
    the eigen-decomposition runs once per distinct matrix."""
    eig = np.linalg.eigvalsh(np.frombuffer(data, dtype=np.float64).reshape(n, n))
    return float(eig[0]), float(eig[-1])


@functools.lru_cache(maxsize=16)
def _factors(data: bytes, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    P = np.frombuffer(data, dtype=np.float64).reshape(n, n)
    C = np.linalg.cholesky(P)
    Ci = scipy.linalg.solve_triangular(C, np.eye(n), lower=True)
    out = (C, Ci, Ci.T @ Ci)
    for a in out:
        a.flags.writeable = False
    return out


def extreme_eigenvalues(P: np.ndarray) -> tuple[float, float]:
    """(smallest, largest) eigenvalue of the symmetric (n, n) float64 matrix P, cached by its
    bytes for n ≤ 256."""
    P = np.ascontiguousarray(P, dtype=np.float64)
    n = P.shape[0]
    if n <= _CACHE_MAX_N:
        return _extreme_eigenvalues(P.tobytes(), n)
    return _extreme_eigenvalues.__wrapped__(P.tobytes(), n)


def cholesky_factors(P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(C, C⁻¹, P⁻¹), each (n, n) and read-only, of the positive definite (n, n) float64 P = C Cᵀ.

    Cached by P's exact bytes (for n ≤ 256), like its eigenvalues: a planner's problems share
    one P, so the factorisation runs once per distinct matrix. Raises
    `numpy.linalg.LinAlgError` when P is not positive definite.
    """
    P = np.ascontiguousarray(P, dtype=np.float64)
    n = P.shape[0]
    if n <= _CACHE_MAX_N:
        return _factors(P.tobytes(), n)
    return _factors.__wrapped__(P.tobytes(), n)
