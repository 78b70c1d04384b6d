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

from ._errors import BnBError

__all__ = ["PSD_RTOL", "checked_hessian", "cholesky_factors", "extreme_eigenvalues"]

#: Relative tolerance on the asymmetry and on the most negative eigenvalue of P.
PSD_RTOL = 1e-9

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


@functools.lru_cache(maxsize=16)
def _checked_hessian(data: bytes, n: int) -> tuple[np.ndarray, tuple[float, float]]:
    """The (n, n) float64 Hessian with bytes ``data`` checked (finite, symmetric, PSD within
    `PSD_RTOL`) and symmetrised, read-only, with its extreme eigenvalues.

    Cached by the exact bytes, so a planner's many problems with one P check it once; a P that
    fails raises `BnBError` (exceptions are not cached)."""
    P = np.frombuffer(data, dtype=np.float64).reshape(n, n)
    bad = ~np.isfinite(P)
    if bad.any():
        i, j = np.unravel_index(int(np.flatnonzero(bad)[0]), P.shape)
        raise BnBError(f"P must be finite, got {P[i, j]} at index ({int(i)}, {int(j)})")
    scale = max(1.0, float(np.abs(P).max()))
    asym = float(np.abs(P - P.T).max())
    if asym > PSD_RTOL * scale:
        raise BnBError(f"P must be symmetric: max |P - Pᵀ| = {asym:.3g} > {PSD_RTOL * scale:.3g}")
    P = 0.5 * (P + P.T)
    eig = extreme_eigenvalues(P)
    if eig[0] < -PSD_RTOL * max(1.0, abs(eig[1])):
        raise BnBError(
            f"P must be positive semidefinite: its smallest eigenvalue is {eig[0]:.3g} "
            "(a nonconvex QP is not supported)"
        )
    P.flags.writeable = False
    return P, eig


def checked_hessian(P: np.ndarray) -> tuple[np.ndarray, tuple[float, float]]:
    """The (n, n) float64 P of a `bnb.DisjunctiveQP` checked and symmetrised (read-only), with
    its (smallest, largest) eigenvalue; cached by its bytes for n ≤ 256 (`_checked_hessian`).

    Raises:
        BnBError: P has a non-finite entry, is not symmetric, or is not positive semidefinite
            (each within `PSD_RTOL`).
    """
    P = np.ascontiguousarray(P, dtype=np.float64)
    n = P.shape[0]
    if n <= _CACHE_MAX_N:
        return _checked_hessian(P.tobytes(), n)
    return _checked_hessian.__wrapped__(P.tobytes(), n)
