"""Open-loop noise rollouts of plans under ``vmap`` (`rollout`, `rollout_plan`) and the per-row
violation counts of the samples (`violation_counts`), chunked to bound memory.

A sample path of one agent is its mean path plus a fixed linear map of ``N·nx`` unit normals
(`_noise_map`): exact for linear dynamics with Gaussian noise, and one matrix product per chunk
of samples; a constraint row's value is an affine map of the same normals (`_row_map`). The
normals are float32 draws (two per 64-bit threefry word, `_unit_normals`) mapped in float64;
samples are drawn in chunks of about `_CHUNK_NORMALS` normals, so that a chunk's normals are
still in cache when the product reads them.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .rows import VELOCITY, RowBlock

__all__ = ["rollout", "rollout_plan", "violation_counts"]

_CHUNK_NORMALS = 2**20  # unit normals drawn per chunk of samples (4 MiB of float32)
_CHUNK_ROWS = 2**20  # row values per chunk of `violation_counts` (8 MiB of float64)


def _sqrt_psd(S) -> np.ndarray:
    w, V = np.linalg.eigh(0.5 * (np.asarray(S, dtype=np.float64) + np.asarray(S).T))
    return V * np.sqrt(np.clip(w, 0.0, None))


def _standard_normals(words):
    """float32 standard normals from uint32 words: ``jax.random.normal``'s transform, ``√2 erf⁻¹(u)``
    of the uniform ``u`` on (−1, 1) that the top 23 bits of each word give."""
    one = lax.shift_right_logical(words, jnp.uint32(9)) | jnp.uint32(0x3F800000)
    f = lax.bitcast_convert_type(one, jnp.float32) - np.float32(1.0)  # uniform on [0, 1)
    lo = np.nextafter(np.float32(-1.0), np.float32(1.0))
    u = lax.max(lo, f * (np.float32(1.0) - lo) + lo)
    return np.float32(np.sqrt(2.0)) * lax.erf_inv(u)


def _unit_normals(key, shape):
    """(*shape) float32 i.i.d. standard normals, two from each 64-bit word of ``jax.random.bits``.

    JAX's default (partitionable) threefry hashes one counter per output word whether it is 32 or
    64 bits wide, so the high and low halves of 64-bit words give twice the normals of
    ``jax.random.normal`` for the same hashing; each half goes through its transform
    (`_standard_normals`). Reproducible from ``key``; the last axis holds the high halves first.
    """
    if not jax.config.jax_enable_x64:
        raise TypeError("noise sampling needs float64: jax.config.update('jax_enable_x64', True)")
    *lead, m = shape
    words = jax.random.bits(key, (*lead, (m + 1) // 2), jnp.uint64)
    hi = lax.convert_element_type(lax.shift_right_logical(words, jnp.uint64(32)), jnp.uint32)
    lo = lax.convert_element_type(words, jnp.uint32)  # the low 32 bits
    z = jnp.concatenate([_standard_normals(hi), _standard_normals(lo)], axis=-1)
    return z[..., :m]


def _noise_map(A, C1, W_half, N):
    """(N, nx, N, nx) ``G``: the deviation of x_{k+1} from its mean is ``Σ_j G[k, :, j] z_j``.

    ``z_0`` drives the first state's deviation ``x_1 − x̄_1 = A (x_0 − x̂_0) + w_0 ~ N(0, A P Aᵀ + W)``
    through ``C1`` with ``C1 C1ᵀ = A P Aᵀ + W`` and ``z_j`` (j ≥ 1) the process noise
    ``w_j = W^½ z_j``, so ``G[k, :, 0] = A^k C1``, ``G[k, :, j] = A^{k-j} W^½`` (1 ≤ j ≤ k) and zero
    for j > k: the dynamics rolled once for the unit noises. ``G Gᵀ`` is the joint covariance of
    x_1..x_N, so ``N·nx`` unit normals per path are exactly enough. With a feedback policy
    (`jvo.Params.feedback`) the deviation evolves by ``A + BK`` after the first step
    (`jvo.prediction`): `_path_map` passes that matrix as ``A``.
    """
    nx = A.shape[0]
    D0 = jnp.zeros((nx, N, nx), A.dtype).at[:, 0, :].set(C1)

    def step(D, k):
        D = jnp.einsum("ab,bjc->ajc", A, D).at[:, k, :].add(W_half)
        return D, D

    _, G = lax.scan(step, D0, jnp.arange(1, N))
    return jnp.concatenate([D0[None], G], axis=0)


def _mean_paths(x0_means, us, A, B):
    """(n, N, nx) noise-free paths x̄_1..x̄_N of the plans: x̄_{k+1} = A x̄_k + B u_k."""

    def one(x0, u):
        def step(x, uk):
            x = A @ x + B @ uk
            return x, x

        return lax.scan(step, x0, u)[1]

    return jax.vmap(one)(x0_means, us)


def _path_map(x0_means, us, A, B, C1, W_half, L=None, A_cl=None):
    """Mean paths (n, N·ny) and flattened noise map (N·ny, N·nx) of x (or of L x); A_cl: the
    feedback policy's ``A + BK`` (None: the plan's inputs open loop)."""
    N = us.shape[1]
    G = _noise_map(A if A_cl is None else A_cl, C1, W_half, N)  # shape: (N, nx, N, nx)
    mean = _mean_paths(x0_means, us, A, B)  # shape: (n, N, nx)
    if L is not None:
        G, mean = jnp.einsum("ax,kxjy->kajy", L, G), mean @ L.T
    n, _, ny = mean.shape
    return mean.reshape(n, N * ny), G.reshape(N * ny, -1)


def _sample_paths(key, mean, G, n_samples):
    """(S, n, N·ny) float64 samples: ``mean`` (n, N·ny) plus the map G applied to unit normals.

    The float32 normals are mapped in float64: the deviations are exact linear images of the
    draws. float32 normals resolve the uniform to 2⁻²⁴ (tails to |z| ≈ 5.3, a probability of
    ~1e-7), far below any Monte-Carlo interval of the risks estimated here.
    """
    with jax.named_scope("sample_paths"):
        z = _unit_normals(key, (n_samples, mean.shape[0], G.shape[1]))  # shape: (S, n, N·nx)
        return mean + z.astype(mean.dtype) @ G.T


def _chunk_samples(n_samples, per_sample):
    return int(max(1, min(n_samples, _CHUNK_NORMALS // max(1, per_sample))))


@functools.partial(jax.jit, static_argnames="n_samples")
def _rollout_team(key, x0_means, us, A, B, C1, W_half, n_samples, A_cl=None):
    """(S, n, N, nx) samples of x_1..x_N of every agent, drawn chunk by chunk.

    Chunk c draws from ``fold_in(key, c)`` into samples ``[s_c, s_c + chunk)``; the last chunk's
    start is clamped to ``S − chunk`` and it overwrites the overlap with fresh, independent draws.
    """
    n, N = us.shape[:2]
    mean, G = _path_map(x0_means, us, A, B, C1, W_half, A_cl=A_cl)
    chunk = _chunk_samples(n_samples, n * G.shape[1])

    def body(c, out):
        paths = _sample_paths(jax.random.fold_in(key, c), mean, G, chunk)
        start = jnp.minimum(c * chunk, n_samples - chunk)
        return lax.dynamic_update_slice_in_dim(out, paths, start, axis=0)

    out = jnp.zeros((n_samples, n, G.shape[0]), mean.dtype)
    out = lax.fori_loop(0, math.ceil(n_samples / chunk), body, out)
    return out.reshape(n_samples, n, N, -1)


def _closed_loop(params):
    """``A + BK`` of ``params.feedback`` as a JAX array; None: the plans are open loop."""
    A_cl = params.closed_loop
    return None if A_cl is None else jnp.asarray(A_cl)


def _model_arrays(params):
    """A, B, ``C1`` (the square root of A P Aᵀ + W) and ``W^½`` as JAX arrays."""
    m = params.model
    A, P, W = (np.asarray(a, dtype=np.float64) for a in (m.A, params.P, params.W))
    return (
        jnp.asarray(A),
        jnp.asarray(m.B),
        jnp.asarray(_sqrt_psd(A @ P @ A.T + W)),
        jnp.asarray(_sqrt_psd(W)),
    )


def rollout_plan(x0_mean, us, params, key, n_samples: int):
    """Monte-Carlo sample paths of one agent's plan, open loop (pure JAX, jitted).

    Draws ``x_0 ~ N(x̂_0, P)`` and ``w_k ~ N(0, W)`` and rolls ``x_{k+1} = A x_k + B u_k + w_k``,
    as the mean path plus the dynamics' noise map (`_noise_map`) applied to unit normals.

    Args:
        x0_mean: (nx,) float64 observed state x̂_0 [m, m, m/s, m/s].
        us: (N, nu) float64 [m/s²] the plan's inputs u_0..u_{N-1} (held fixed).
        params: `jvo.Params` (model A, B and the covariances P, W the planner assumed).
        key: a `jax.random` key.
        n_samples: S, the sample paths drawn.

    Returns:
        (S, N, nx) float64 samples of x_1..x_N [m, m, m/s, m/s].
    """
    return rollout(jnp.asarray(x0_mean)[None], jnp.asarray(us)[None], params, key, n_samples)[:, 0]


def rollout(states, us, params, key, n_samples: int):
    """Monte-Carlo sample paths of every agent's plan at one control step (independent agents).

    Each sample path is its mean path plus the noise map (`_noise_map`) applied to ``N·nx`` fresh
    unit normals (float32 draws, mapped in float64); samples are drawn in chunks, one matrix
    product per chunk for all its samples and agents. The same ``key`` and shapes give the same
    samples.

    Args:
        states: (n, nx) float64 observed states x̂_0 [m, m, m/s, m/s].
        us: (n, N, nu) float64 [m/s²] the plans' inputs.
        params: `jvo.Params` (model and covariances).
        key: a `jax.random` key.
        n_samples: S, the sample paths drawn per agent.

    Returns:
        (S, n, N, nx) float64 samples of x_1..x_N of each agent [m, m, m/s, m/s].
    """
    A, B, C1, Wh = _model_arrays(params)
    return _rollout_team(
        key, jnp.asarray(states), jnp.asarray(us), A, B, C1, Wh, int(n_samples), _closed_loop(params)
    )


class _Counts(NamedTuple):
    rows: jax.Array  # (n, G, M) samples violating each row
    groups: jax.Array  # (n, G) samples violating every side of the group (inside VO / polygon)
    joint: jax.Array  # (n, N) samples violating some active row at step k
    joint_groups: jax.Array  # (n, N) samples inside some group's forbidden set at step k
    horizon: jax.Array  # (n,) samples violating some active row at some step


def _row_map(mean, G, normals, steps):
    """Row values as an affine map of a path's unit normals: ``value = c + H z`` per agent.

    Args: mean (n, N·ny) and G (N·ny, N·nx) of the output paths (`_path_map`); normals
    (n, G, M, ny); steps (n, G). Returns c (n, G, M) and H (n, G·M, N·nx).
    """
    n, Gr, M, ny = normals.shape
    N = mean.shape[1] // ny
    at = jax.vmap(lambda a, s: a[s])  # per agent: the rows' steps
    Gk = at(jnp.broadcast_to(G.reshape(N, ny, -1), (n, N, ny, G.shape[1])), steps)
    H = jnp.einsum("igmd,igdk->igmk", normals, Gk)  # shape: (n, G, M, N·nx)
    c = jnp.einsum("igmd,igd->igm", normals, at(mean.reshape(n, N, ny), steps))
    return c, H.reshape(n, Gr * M, -1)


def _count_block(value, bounds, steps, active, valid, N):
    """Violation counts of one block for a chunk of samples; value (n, G, M, S) row values."""
    bad = (value < bounds[..., None]) & valid[..., None]  # shape: (n, G, M, S)
    group_valid = jnp.any(valid, axis=-1)[..., None]
    inside = jnp.all(bad | ~valid[..., None], axis=2) & group_valid  # shape: (n, G, S)
    active_bad = jnp.any(bad & active[..., None], axis=2)  # shape: (n, G, S)
    onehot = jax.nn.one_hot(steps, N, dtype=jnp.float32)  # shape: (n, G, N); sums are exact
    joint = jnp.einsum("igs,igk->iks", active_bad.astype(jnp.float32), onehot) > 0
    joint_groups = jnp.einsum("igs,igk->iks", inside.astype(jnp.float32), onehot) > 0
    return _Counts(
        rows=jnp.sum(bad, axis=-1),
        groups=jnp.sum(inside, axis=-1),
        joint=jnp.sum(joint, axis=-1),
        joint_groups=jnp.sum(joint_groups, axis=-1),
        horizon=jnp.sum(jnp.any(joint, axis=1), axis=-1),
    )


@functools.partial(jax.jit, static_argnames=("n_chunks", "chunk"))
def _count(key, states, us, A, B, C1, Wh, L, normals, bounds, steps, active, valid, n_chunks, chunk, A_cl):
    n, N = us.shape[:2]
    mean, G = _path_map(states, us, A, B, C1, Wh, L, A_cl)
    c, H = _row_map(mean, G, normals, steps)  # once: the same for every chunk

    def body(carry, k):
        with jax.named_scope("row_values"):  # the normals of `_rollout_team`'s chunk k
            z = _unit_normals(jax.random.fold_in(key, k), (chunk, n, H.shape[2]))
            value = jnp.einsum("irk,sik->irs", H, z.astype(H.dtype))  # shape: (n, G·M, S)
            value = value.reshape(*bounds.shape, chunk) + c[..., None]
        counts = _count_block(value, bounds, steps, active, valid, N)
        return jax.tree_util.tree_map(jnp.add, carry, counts), None

    zero = _Counts(
        rows=jnp.zeros(bounds.shape, jnp.int64),
        groups=jnp.zeros(bounds.shape[:2], jnp.int64),
        joint=jnp.zeros((bounds.shape[0], N), jnp.int64),
        joint_groups=jnp.zeros((bounds.shape[0], N), jnp.int64),
        horizon=jnp.zeros(bounds.shape[:1], jnp.int64),
    )
    out, _ = lax.scan(body, zero, jnp.arange(n_chunks))
    return out


def violation_counts(
    block: RowBlock, states, us, params, key, n_samples: int, chunk: int | None = None
) -> dict:
    """Monte-Carlo violation counts of one `RowBlock` (one jitted call; samples in chunks).

    Each row's value is an affine map of the path's unit normals (`_row_map`), so a chunk is one
    batched product of its normals; blocks counted with the same ``key`` and ``chunk`` see the
    same sample paths (common random numbers).

    Args:
        block: the rows.
        states: (n, nx) float64 observed states x̂_0 [m, m, m/s, m/s].
        us: (n, N, nu) float64 [m/s²] the plans' inputs.
        params: `jvo.Params` (model and covariances).
        key: a `jax.random` key.
        n_samples: S (rounded up to whole chunks).
        chunk: samples per chunk (default: about `_CHUNK_ROWS` row values and at most
            `_CHUNK_NORMALS` unit normals per chunk, at least 64 samples).

    Returns:
        numpy int64 counts of samples:

            - ``rows``: (n, G, M) violating each row;
            - ``groups``: (n, G) violating every side of the group (inside the VO or polygon);
            - ``joint``: (n, N) violating some active row at step k;
            - ``joint_groups``: (n, N) inside some group's forbidden set at step k;
            - ``horizon``: (n,) violating some active row at some step;
            - ``n_samples``: int, the S actually drawn.
    """
    n, G, M = block.bounds.shape
    if chunk is None:
        per_sample = max(n * G * M / _CHUNK_ROWS, n * params.horizon * params.model.nx / _CHUNK_NORMALS)
        chunk = int(max(64, min(n_samples, 1 / per_sample)))
    n_chunks = max(1, math.ceil(n_samples / chunk))
    A, B, C1, Wh = _model_arrays(params)
    L = params.model.Lv if block.output == VELOCITY else params.model.Lp
    out = _count(
        key,
        jnp.asarray(states),
        jnp.asarray(us),
        A,
        B,
        C1,
        Wh,
        jnp.asarray(L),
        jnp.asarray(block.normals),
        jnp.asarray(block.bounds),
        jnp.asarray(block.steps),
        jnp.asarray(block.active),
        jnp.asarray(block.valid),
        n_chunks,
        int(chunk),
        _closed_loop(params),
    )
    counts = {k: np.asarray(v) for k, v in out._asdict().items()}
    counts["n_samples"] = n_chunks * int(chunk)
    return counts
