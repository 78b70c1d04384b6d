"""Open-loop noise rollouts of plans under ``vmap`` (`rollout`, `rollout_plan`) and the per-row
violation counts of the samples (`violation_counts`), chunked to bound memory."""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .rows import VELOCITY, RowBlock

__all__ = ["rollout", "rollout_plan", "violation_counts"]


def _sqrt_psd(S) -> np.ndarray:
    w, V = np.linalg.eigh(0.5 * (np.asarray(S, dtype=np.float64) + np.asarray(S).T))
    return V * np.sqrt(np.clip(w, 0.0, None))


def _noise_map(A, P_half, W_half, N):
    """(N, nx, N + 1, nx) ``G``: the deviation of x_{k+1} from its mean is ``Σ_j G[k, :, j] z_j``.

    ``z_0`` drives the initial state (``x_0 = x̂_0 + P^½ z_0``) and ``z_{j+1}`` the process noise
    ``w_j = W^½ z_{j+1}``, so ``G[k, :, 0] = A^{k+1} P^½``, ``G[k, :, j] = A^{k+1-j} W^½``
    (1 ≤ j ≤ k + 1) and zero for j > k + 1: the dynamics rolled once for the unit noises.
    """
    nx = A.shape[0]
    D0 = jnp.zeros((nx, N + 1, nx), A.dtype).at[:, 0, :].set(P_half)

    def step(D, k):
        D = jnp.einsum("ab,bjc->ajc", A, D).at[:, k + 1, :].add(W_half)
        return D, D

    _, G = jax.lax.scan(step, D0, jnp.arange(N))
    return G


def _mean_paths(x0_means, us, A, B):
    """(n, N, nx) noise-free paths x̄_1..x̄_N of the plans: x̄_{k+1} = A x̄_k + B u_k."""

    def one(x0, u):
        def step(x, uk):
            x = A @ x + B @ uk
            return x, x

        return jax.lax.scan(step, x0, u)[1]

    return jax.vmap(one)(x0_means, us)


def _deviations(key, G, n_agents, n_samples):
    """(S, n, rows) sampled deviations ``z @ Gᵀ`` for a flattened noise map G (rows, (N+1)·nx).

    The standard normals are drawn in float32 and the map is applied in float32: random bits
    and memory traffic are what a rollout costs, and float32 halves both. The error is a
    relative ~1e-7 of each deviation (probabilities move by < 1e-9), far below any
    Monte-Carlo interval; means are added in float64 by the callers.
    """
    z = jax.random.normal(key, (n_samples, n_agents, G.shape[1]), dtype=jnp.float32)
    G = G.astype(jnp.float32)

    def one_path(z_i):  # one agent's sample path: its unit noises through the dynamics
        return G @ z_i

    return jax.vmap(jax.vmap(one_path))(z)  # over samples and agents: one matrix product


def _path_map(x0_means, us, A, B, P_half, W_half, L=None):
    """Mean paths (n, N, ny) and flattened noise map (N·ny, (N+1)·nx) of x (or of L x)."""
    N = us.shape[1]
    G = _noise_map(A, P_half, W_half, N)  # shape: (N, nx, N+1, nx)
    mean = _mean_paths(x0_means, us, A, B)  # shape: (n, N, nx)
    if L is not None:
        G, mean = jnp.einsum("ax,kxjy->kajy", L, G), mean @ L.T
    return mean, G.reshape(N * G.shape[1], -1)


def _sample_paths(key, mean, G, n_samples):
    """(S, n, N, ny) samples: ``mean`` plus the noise map applied to fresh unit normals."""
    n, N, ny = mean.shape
    dev = _deviations(key, G, n, n_samples)
    return mean + dev.reshape(n_samples, n, N, ny).astype(mean.dtype)


@functools.partial(jax.jit, static_argnames="n_samples")
def _rollout_team(key, x0_means, us, A, B, P_half, W_half, n_samples):
    """(S, n, N, nx) samples of x_1..x_N of every agent."""
    mean, G = _path_map(x0_means, us, A, B, P_half, W_half)
    return _sample_paths(key, mean, G, n_samples)


def _model_arrays(params):
    m = params.model
    return (
        jnp.asarray(m.A),
        jnp.asarray(m.B),
        jnp.asarray(_sqrt_psd(params.P)),
        jnp.asarray(_sqrt_psd(params.W)),
    )


def rollout_plan(x0_mean, us, params, key, n_samples: int):
    """Monte-Carlo sample paths of one agent's plan, open loop (pure JAX, jitted).

    Draws ``x_0 ~ N(x̂_0, P)`` and ``w_k ~ N(0, W)`` and rolls ``x_{k+1} = A x_k + B u_k + w_k``
    through the dynamics' noise map (`_noise_map`), the same for every sample.

    Args:
        x0_mean: (nx,) float64 observed state x̂_0 [m, m, m/s, m/s].
        us: (N, nu) float64 [m/s²] the plan's inputs u_0..u_{N-1} (held fixed).
        params: `jvo.Params` (model A, B and the covariances P, W the planner assumed).
        key: a `jax.random` key; n_samples: S.

    Returns:
        (S, N, nx) float64 samples of x_1..x_N.
    """
    return rollout(jnp.asarray(x0_mean)[None], jnp.asarray(us)[None], params, key, n_samples)[:, 0]


def rollout(states, us, params, key, n_samples: int):
    """Monte-Carlo sample paths of every agent's plan at one control step (independent agents).

    One draw of unit noises for all agents and samples; each sample path is the noise map
    (`_noise_map`) applied to its noises, under ``vmap`` over samples and agents.

    Args:
        states: (n, nx) float64 observed states x̂_0; us: (n, N, nu) [m/s²] the plans' inputs.
        params: `jvo.Params`; key: a `jax.random` key; n_samples: S.

    Returns:
        (S, n, N, nx) float64 samples of x_1..x_N of each agent.
    """
    A, B, Ph, Wh = _model_arrays(params)
    return _rollout_team(key, jnp.asarray(states), jnp.asarray(us), A, B, Ph, Wh, int(n_samples))


class _Counts(NamedTuple):
    rows: jax.Array  # (n, G, M) samples violating each row
    groups: jax.Array  # (n, G) samples violating every side of the group (inside VO / polygon)
    joint: jax.Array  # (n, N) samples violating some active row at step k
    joint_groups: jax.Array  # (n, N) samples inside some group's forbidden set at step k
    horizon: jax.Array  # (n,) samples violating some active row at some step


def _count_block(outputs, normals, bounds, steps, active, valid, N):
    """Violation counts of one block for a chunk of samples; outputs (S, n, N, 2)."""
    y = jax.vmap(lambda o, s: o[:, s], in_axes=(1, 0), out_axes=1)(outputs, steps)  # (S, n, G, 2)
    value = jnp.einsum("sigd,igmd->sigm", y, normals)
    bad = (value < bounds) & valid  # shape: (S, n, G, M)
    group_valid = jnp.any(valid, axis=-1)
    inside = jnp.all(bad | ~valid, axis=-1) & group_valid  # shape: (S, n, G)
    active_bad = jnp.any(bad & active, axis=-1)  # shape: (S, n, G)
    onehot = jax.nn.one_hot(steps, N, dtype=outputs.dtype)  # shape: (n, G, N)
    joint = jnp.einsum("sig,igk->sik", active_bad.astype(outputs.dtype), onehot) > 0
    joint_groups = jnp.einsum("sig,igk->sik", inside.astype(outputs.dtype), onehot) > 0
    return _Counts(
        rows=jnp.sum(bad, axis=0),
        groups=jnp.sum(inside, axis=0),
        joint=jnp.sum(joint, axis=0),
        joint_groups=jnp.sum(joint_groups, axis=0),
        horizon=jnp.sum(jnp.any(joint, axis=-1), axis=0),
    )


@functools.partial(jax.jit, static_argnames=("n_chunks", "chunk"))
def _count(key, states, us, A, B, Ph, Wh, L, normals, bounds, steps, active, valid, n_chunks, chunk):
    N = us.shape[1]
    mean, G = _path_map(states, us, A, B, Ph, Wh, L)  # once: the same for every chunk

    def body(carry, k):
        outputs = _sample_paths(jax.random.fold_in(key, k), mean, G, chunk)  # shape: (S, n, N, 2)
        c = _count_block(outputs, normals, bounds, steps, active, valid, N)
        return jax.tree_util.tree_map(jnp.add, carry, c), None

    zero = _Counts(
        rows=jnp.zeros(bounds.shape, jnp.int64),
        groups=jnp.zeros(bounds.shape[:2], jnp.int64),
        joint=jnp.zeros((bounds.shape[0], N), jnp.int64),
        joint_groups=jnp.zeros((bounds.shape[0], N), jnp.int64),
        horizon=jnp.zeros(bounds.shape[:1], jnp.int64),
    )
    out, _ = jax.lax.scan(body, zero, jnp.arange(n_chunks))
    return out


def violation_counts(
    block: RowBlock, states, us, params, key, n_samples: int, chunk: int | None = None
) -> dict:
    """Monte-Carlo violation counts of one `RowBlock` (one jitted call; samples in chunks).

    The same ``key`` gives the same sample paths for every block (common random numbers).

    Args:
        block: the rows; states: (n, nx) observed x̂_0; us: (n, N, nu) the plans' inputs.
        params: `jvo.Params`; key: a `jax.random` key; n_samples: S (rounded up to whole chunks).
        chunk: samples per chunk (default: about 2·10^7 row evaluations per chunk).

    Returns:
        dict of numpy int64 counts: ``rows`` (n, G, M), ``groups`` (n, G), ``joint`` (n, N),
        ``joint_groups`` (n, N), ``horizon`` (n,), and ``n_samples`` (the S actually drawn).
    """
    n, G, M = block.bounds.shape
    if chunk is None:
        chunk = int(max(64, min(n_samples, 2e7 // max(1, n * G * M + n * params.horizon * 8))))
    n_chunks = max(1, math.ceil(n_samples / chunk))
    A, B, Ph, Wh = _model_arrays(params)
    L = params.model.Lv if block.output == VELOCITY else params.model.Lp
    out = _count(
        key,
        jnp.asarray(states),
        jnp.asarray(us),
        A,
        B,
        Ph,
        Wh,
        jnp.asarray(L),
        jnp.asarray(block.normals),
        jnp.asarray(block.bounds),
        jnp.asarray(block.steps),
        jnp.asarray(block.active),
        jnp.asarray(block.valid),
        n_chunks,
        int(chunk),
    )
    counts = {k: np.asarray(v) for k, v in out._asdict().items()}
    counts["n_samples"] = n_chunks * int(chunk)
    return counts
