"""Chance-constraint tightening and risk allocation (SPEC §4).

For a Gaussian ``y ~ N(μ, Σ)`` and a row ``aᵀ y ≥ b``,
``Pr(aᵀ y < b) ≤ δ  ⇔  aᵀ μ − b ≥ sqrt(2 aᵀ Σ a) · erfinv(1 − 2δ) = Φ⁻¹(1 − δ) · sqrt(aᵀ Σ a)``.

Allocations (each a proof sketch of why the per-step joint bound holds, by Boole's inequality):

- ``"paper"``: ``δ_ij = δ_i / (2 |B_i|)`` for both rows of each of the ``|B_i|`` disjunctions — the
  paper's choice (its Theorem sums over both rows m).
- ``"neighbour"``: ``δ_ij = δ_i / |B_i|``. Per step, the event "the realised velocity leaves the safe
  set of neighbour j" is contained in "the realised velocity violates the row the plan satisfies
  with margin", whose probability is ≤ δ_ij; a union over the |B_i| neighbours gives ≤ δ_i. Only one
  row per disjunction needs its margin, so the factor 2 of the paper is not needed.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax.scipy.special import erfinv

__all__ = ["quantile", "tightening", "allocate"]

ALLOCATIONS = ("paper", "neighbour")


def quantile(delta):
    """``sqrt(2) · erfinv(1 − 2δ)``, i.e. ``Φ⁻¹(1 − δ)``, for risk ``δ ∈ (0, 0.5)``.

    Args:
        delta: (...) float64 risks (probabilities).

    Returns:
        (...) float64 standard-normal quantiles (dimensionless).
    """
    return jnp.sqrt(2.0) * erfinv(1.0 - 2.0 * delta)


def tightening(normals, Sigma, delta):
    """Back-off ``g = Φ⁻¹(1 − δ) · sqrt(nᵀ Σ n)`` of rows ``nᵀ y ≥ b``.

    Args:
        normals: (..., d) float64 row normals.
        Sigma: (..., d, d) float64 covariance of y (broadcast against `normals`), in the units
            of y squared.
        delta: (...) float64 risk of each row.

    Returns:
        (...) float64 non-negative back-offs, in the units of ``nᵀ y``.
    """
    var = jnp.einsum("...i,...ij,...j->...", normals, Sigma, normals)
    return quantile(delta) * jnp.sqrt(jnp.maximum(var, 0.0))


def allocate(delta_i, n_neighbours, policy: str):
    """Per-row risk of each agent's VO rows.

    Args:
        delta_i: (n,) float64 per-agent risk bounds δ_i.
        n_neighbours: (n,) int size of each neighbour set |B_i|.
        policy: ``"paper"`` or ``"neighbour"`` (see the module docstring).

    Returns:
        (n,) float64 per-row risk; agents without neighbours get ``δ_i`` (unused).
    """
    count = jnp.maximum(n_neighbours, 1)
    if policy == "paper":
        return delta_i / (2.0 * count)
    if policy == "neighbour":
        return delta_i / count
    raise ValueError(f"unknown risk allocation {policy!r}; expected one of {ALLOCATIONS}.")
