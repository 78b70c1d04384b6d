"""Open-loop Monte-Carlo of plans under ``vmap`` over noise draws: empirical risk per constraint row.

A plan ``U`` of agent ``i`` made from the observed state ``x̂_0`` is rolled out open loop on the
model the planner assumed: ``x_0 ~ N(x̂_0, P)``, ``x_{k+1} = A x_k + B u_k + w_k``, ``w_k ~ N(0, W)``
(SPEC §1). Every constraint row of the plan is a half-plane on one output ``y_{k+1} = L x_{k+1}``
(``L = Lv`` for velocity-obstacle rows, ``Lp`` for polygon edges) whose normal ``n`` was fixed by
the planner from the observed states:

    VO row (i, j, k, m):        n · (Lv x_{k+1}) ≥ c          c = vo_lower − vo_backoff + n · (Lv Sx_k x̂_0)
    polygon row (i, o, k, e):   a · (Lp x_{k+1}) ≥ b          b = obs_lower − obs_backoff + a · (Lp Sx_k x̂_0)

i.e. the *untightened* chance-constraint event (``vo_lower`` of `jvo.problem.TeamProblems`
includes the back-off ``g`` and subtracts the free motion). The plan satisfies the side it chose
(``Plan.sides``) with margin ``g = Φ⁻¹(1 − δ_row) sqrt(nᵀ Σ_k n)``, so that side's violation
probability is at most its allocated risk ``δ_row`` (`jvo.risk`); the rollout counts, per row,
how often a sample violates it, with a Wilson interval. Per agent and step the *joint* event
"some active row is violated" has probability at most ``Σ δ_row ≤ δ_i`` (Boole), reported against
δ_i (ε_i for polygons); the event "the velocity is inside VO_ij" (every side violated) is a subset.

Rows come in `RowBlock` s (one per kind) that share one counting kernel, so a new kind of row is
one block builder. Everything below the builders is pure JAX under ``jit``/``vmap``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import statistics
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .problem import dense_layout

__all__ = [
    "RiskReport",
    "RowBlock",
    "empirical_risk",
    "rollout",
    "rollout_plan",
    "team_rows",
    "violation_counts",
    "wilson_interval",
]

VELOCITY, POSITION = 0, 1


def wilson_interval(k, n, confidence: float = 0.95):
    """Wilson score interval of a binomial proportion ``k / n``.

    ``(p̂ + z²/2n ± z sqrt(p̂(1 − p̂)/n + z²/4n²)) / (1 + z²/n)`` with ``z = Φ⁻¹(1 − (1 − c)/2)``.

    Args:
        k: successes (array-like, ints); n: trials (> 0, broadcast); confidence: two-sided level.

    Returns:
        (low, high) float64 arrays in [0, 1] (NaN where n = 0).
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}.")
    z = statistics.NormalDist().inv_cdf(1.0 - (1.0 - confidence) / 2.0)
    k, n = np.asarray(k, dtype=np.float64), np.asarray(n, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k / n
        denom = 1.0 + z * z / n
        centre = (p + z * z / (2 * n)) / denom
        half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    low = np.where(k == 0, 0.0, np.clip(centre - half, 0.0, 1.0))
    high = np.where(k == n, 1.0, np.clip(centre + half, 0.0, 1.0))
    return np.minimum(low, p), np.maximum(high, p)


# ----------------------------------------------------------------------------------- rollouts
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


# ----------------------------------------------------------------------------------- rows
class RowBlock(NamedTuple):
    """One kind of constraint row of every agent's plan, dense over groups and sides.

    For agent i, group g (a disjunction: at least one side must hold) and side m, the row's event
    is ``normals[i, g, m] · (L x_{steps[i, g] + 1}) ≥ bounds[i, g, m]``, ``L`` = Lv or Lp by
    ``output``.

    kind: "vo" or "obstacle"; output: `VELOCITY` or `POSITION`;
    normals: (n, G, M, 2); bounds: (n, G, M) untightened thresholds [m/s or m];
    steps: (n, G) int, horizon step k (0-based: x_{k+1}); others: (n, G) int, neighbour j or
    polygon o; sides: (n, G, M) int, side m or edge index e; risk: (n, G, M) allocated risk of
    each row; active: (n, G, M) bool, the side the plan chose; valid: (n, G, M) bool, the row
    exists (padding and groups outside B_i are False); budget: (n,) per-agent per-step bound
    (δ_i or ε_i).
    """

    kind: str
    output: int
    normals: np.ndarray
    bounds: np.ndarray
    steps: np.ndarray
    others: np.ndarray
    sides: np.ndarray
    risk: np.ndarray
    active: np.ndarray
    valid: np.ndarray
    budget: np.ndarray


def _free_outputs(params, states):
    """(n, N, 2) free-motion velocities and positions ``L Sx_k x̂_0`` (numpy)."""
    from .prediction import prediction_matrices

    m = params.model
    Sx, _ = prediction_matrices(jnp.asarray(m.A), jnp.asarray(m.B), params.horizon)
    free = np.einsum("kxy,iy->ikx", np.asarray(Sx), states)  # shape: (n, N, nx)
    return free @ m.Lv.T, free @ m.Lp.T


def _chosen_sides(planner, team, plans):
    """Per agent: dict (kind, other, step) → chosen side index, from each plan's `Plan.sides`."""
    chosen = []
    for i, plan in enumerate(plans):
        sides = getattr(plan, "sides", None)
        out = {}
        if sides is not None and np.size(sides):
            prob = planner.agent_problem(team, i)
            obstacle = getattr(prob, "group_obstacle", np.full(prob.group_step.shape, -1))
            for g, side in enumerate(np.asarray(sides)):
                if prob.group_neighbour[g] >= 0:
                    out[("vo", int(prob.group_neighbour[g]), int(prob.group_step[g]))] = int(side)
                else:
                    out[("obstacle", int(obstacle[g]), int(prob.group_step[g]))] = int(side)
        chosen.append(out)
    return chosen


def team_rows(planner, team, states, plans) -> list[RowBlock]:
    """The constraint rows of every agent's plan at one control step, as `RowBlock` s.

    Args:
        planner: the `jvo.Planner` that made the plans (its params, risk bounds, group layout).
        team: the numpy `jvo.problem.TeamProblems` the plans were solved from.
        states: (n, nx) float64 observed states x̂_0 the team arrays were computed from.
        plans: the n `jvo.Plan` s (``sides`` select the active rows; None: no active rows).

    Returns:
        A VO block and, when the team arrays carry polygon rows, an obstacle block.
    """
    params = planner.params
    team = dense_layout(team)  # groups (j, k) are indexed by the neighbour j below
    states = np.asarray(states, dtype=np.float64)
    n, N = states.shape[0], params.horizon
    v_free, p_free = _free_outputs(params, states)
    chosen = _chosen_sides(planner, team, plans)
    deltas = np.asarray(getattr(planner, "deltas", np.full(n, params.delta)), dtype=np.float64)
    # VO rows: groups (j, k) flattened to G = n·N.
    normals = np.asarray(team.vo_normals)  # shape: (n, n, N, M, 2)
    M = normals.shape[3]
    bounds = (
        np.asarray(team.vo_lower)
        - np.asarray(team.vo_backoff)
        + np.einsum("ijkmd,ikd->ijkm", normals, v_free)
    )
    active = np.zeros((n, n, N, M), dtype=bool)
    for i, sides in enumerate(chosen):
        for (kind, j, k), m in sides.items():
            if kind == "vo":
                active[i, j, k, m] = True
    valid = np.broadcast_to(np.asarray(team.mask, dtype=bool)[:, :, None, None], active.shape)
    jj, kk = np.meshgrid(np.arange(n), np.arange(N), indexing="ij")
    blocks = [
        RowBlock(
            kind="vo",
            output=VELOCITY,
            normals=normals.reshape(n, n * N, M, 2),
            bounds=bounds.reshape(n, n * N, M),
            steps=np.broadcast_to(kk.ravel(), (n, n * N)).copy(),
            others=np.broadcast_to(jj.ravel(), (n, n * N)).copy(),
            sides=np.broadcast_to(np.arange(M), (n, n * N, M)).copy(),
            risk=np.broadcast_to(np.asarray(team.row_risk)[:, None, None], (n, n * N, M)).copy(),
            active=active.reshape(n, n * N, M),
            valid=valid.reshape(n, n * N, M).copy(),
            budget=deltas,
        )
    ]
    if getattr(team, "obs_lower", None) is not None and np.shape(team.obs_lower)[2] > 0:
        blocks.append(_obstacle_block(planner, team, p_free, chosen))
    return blocks


def _obstacle_block(planner, team, p_free, chosen) -> RowBlock:
    """Polygon-edge rows (i, o, k, e): groups (k, o) flattened to G = N·O, sides = edges."""
    params = planner.params
    a = np.asarray(team.obs_normals)  # shape: (O, E, 2)
    lower = np.asarray(team.obs_lower)  # shape: (n, N, O, E)
    n, N, O, E = lower.shape
    bounds = lower - np.asarray(team.obs_backoff) + np.einsum("oed,ikd->ikoe", a, p_free)
    valid_edges = np.asarray(team.obs_valid, dtype=bool)  # shape: (O, E)
    valid = np.asarray(team.obs_active, dtype=bool)[..., None] & valid_edges[None, None]
    active = np.zeros((n, N, O, E), dtype=bool)
    for i, sides in enumerate(chosen):
        for (kind, o, k), m in sides.items():
            if kind == "obstacle":
                active[i, k, o, np.flatnonzero(valid_edges[o])[m]] = True
    kk, oo = np.meshgrid(np.arange(N), np.arange(O), indexing="ij")
    eps = np.asarray(getattr(planner, "epsilons", np.full(n, params.epsilon)), dtype=np.float64)
    return RowBlock(
        kind="obstacle",
        output=POSITION,
        normals=np.broadcast_to(a[None, None], (n, N, O, E, 2)).reshape(n, N * O, E, 2),
        bounds=bounds.reshape(n, N * O, E),
        steps=np.broadcast_to(kk.ravel(), (n, N * O)).copy(),
        others=np.broadcast_to(oo.ravel(), (n, N * O)).copy(),
        sides=np.broadcast_to(np.arange(E), (n, N * O, E)).copy(),
        risk=np.broadcast_to(np.asarray(team.obs_risk)[:, None, :, None], (n, N, O, E))
        .reshape(n, N * O, E)
        .copy(),
        active=active.reshape(n, N * O, E),
        valid=valid.reshape(n, N * O, E),
        budget=eps,
    )


# ----------------------------------------------------------------------------------- counting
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


# ----------------------------------------------------------------------------------- report
@dataclasses.dataclass(frozen=True, eq=False)
class RiskReport:
    """Empirical risk of every agent's plan at one control step.

    rows: dict of (R,) arrays, one entry per existing row: ``agent``, ``kind`` ("vo" /
    "obstacle"), ``other`` (neighbour j / polygon o), ``step`` (k, 0-based: x_{k+1}), ``side``
    (m / edge e), ``active`` (the plan's chosen side), ``soft`` (the agent's plan was soft: no
    promise), ``allocated`` (δ_row), ``violations``, ``frequency``, ``low``, ``high`` (Wilson).
    groups: the same keys per disjunction (no ``side``/``active``), the event "every side
    violated" (inside the velocity obstacle / the polygon).
    joint: dict of (n, N, kinds) arrays: ``frequency``, ``low``, ``high`` of "some active row of
    the kind violated at step k", ``inside`` the frequency of "inside some forbidden set", and
    ``budget`` (δ_i / ε_i); ``kinds`` names the last axis.
    horizon: dict of (n, kinds) frequencies of "some active row violated at some step" (not
    bounded by δ_i: the chance constraints are per step, SPEC §4).
    n_samples: S; confidence: the intervals' level.
    """

    rows: dict
    groups: dict
    joint: dict
    horizon: dict
    n_samples: int
    confidence: float

    def violations(self) -> dict:
        """Active rows of hard plans whose interval lies above the allocated risk (none expected)."""
        r = self.rows
        bad = r["active"] & ~r["soft"] & (r["low"] > r["allocated"])
        return {k: v[bad] for k, v in r.items()}

    @property
    def within_bounds(self) -> bool:
        """Every active row of a hard plan, and every hard agent's per-step joint risk, is
        consistent with its bound (the Wilson interval reaches down to it)."""
        j = self.joint
        soft = self.joint["soft"]
        joint_ok = np.all((j["low"] <= j["budget"]) | soft[:, None, None])
        return bool(self.violations()["agent"].size == 0 and joint_ok)

    def to_markdown(self, top: int = 10) -> str:
        """The ``top`` active rows with the largest frequency / allocation ratio, as a table."""
        r = self.rows
        idx = np.flatnonzero(r["active"])
        order = idx[np.argsort(-(r["frequency"][idx] / r["allocated"][idx]))][:top]
        lines = [
            "| agent | kind | other | step | side | allocated | empirical | Wilson interval | soft |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for t in order:
            lines.append(
                f"| {r['agent'][t]} | {r['kind'][t]} | {r['other'][t]} | {r['step'][t] + 1} | "
                f"{r['side'][t]} | {r['allocated'][t]:.2e} | {r['frequency'][t]:.2e} | "
                f"[{r['low'][t]:.2e}, {r['high'][t]:.2e}] | {'yes' if r['soft'][t] else ''} |"
            )
        return "\n".join(lines)


def empirical_risk(
    planner,
    states,
    plans=None,
    team=None,
    *,
    n_samples: int = 100_000,
    seed: int = 0,
    confidence: float = 0.95,
    chunk: int | None = None,
) -> RiskReport:
    """Empirical risk of every agent's plan at one control step, against its allocation.

    Args:
        planner: a `jvo.Planner` (its params, risk bounds and group layout).
        states: (n, nx) float64 observed team states x̂_0 [m, m, m/s, m/s].
        plans: the plans made from ``states``; None plans them now (``planner.plan_team``, which
            advances the planner's warm-start state).
        team: the numpy team arrays of ``states`` (default: ``planner.team(states)``).
        n_samples: Monte-Carlo samples per agent; seed: their key (``jax.random.key(seed)``).
        confidence: level of the Wilson intervals.
        chunk: samples per chunk inside the jitted call (memory / speed trade-off).

    Returns:
        A `RiskReport`.
    """
    states = np.asarray(states, dtype=np.float64)
    if states.dtype != np.float64 or not jax.config.jax_enable_x64:
        raise TypeError("rollouts need float64: call jax.config.update('jax_enable_x64', True) first.")
    if team is None:
        team = planner.team(states)
    if plans is None:
        plans = planner.plan_team(team, states)
    us = np.stack([np.asarray(p.u, dtype=np.float64) for p in plans])
    soft = np.array([bool(p.stats.soft) for p in plans])
    key = jax.random.key(int(seed))
    rows, groups, kinds = {}, {}, []
    joint = {k: [] for k in ("count", "inside", "budget")}
    horizon = []
    S = None
    for block in team_rows(planner, team, states, plans):
        c = violation_counts(block, states, us, planner.params, key, n_samples, chunk)
        S = c["n_samples"]
        kinds.append(block.kind)
        n, G, M = block.bounds.shape
        sel = np.nonzero(block.valid)
        agent = sel[0]
        _append(
            rows,
            agent=agent,
            kind=np.full(agent.size, block.kind),
            other=block.others[sel[:2]],
            step=block.steps[sel[:2]],
            side=block.sides[sel],
            active=block.active[sel],
            soft=soft[agent],
            allocated=block.risk[sel],
            violations=c["rows"][sel],
        )
        gsel = np.nonzero(block.valid.any(axis=-1))
        _append(
            groups,
            agent=gsel[0],
            kind=np.full(gsel[0].size, block.kind),
            other=block.others[gsel],
            step=block.steps[gsel],
            soft=soft[gsel[0]],
            allocated=np.where(block.active, block.risk, 0.0).sum(-1)[gsel],
            violations=c["groups"][gsel],
        )
        joint["count"].append(c["joint"])
        joint["inside"].append(c["joint_groups"])
        joint["budget"].append(np.broadcast_to(block.budget[:, None], c["joint"].shape))
        horizon.append(c["horizon"])
    for table in (rows, groups):
        table["frequency"] = table["violations"] / S
        table["low"], table["high"] = wilson_interval(table["violations"], S, confidence)
    count = np.stack(joint["count"], axis=-1)
    low, high = wilson_interval(count, S, confidence)
    return RiskReport(
        rows=rows,
        groups=groups,
        joint={
            "frequency": count / S,
            "low": low,
            "high": high,
            "inside": np.stack(joint["inside"], axis=-1) / S,
            "budget": np.stack(joint["budget"], axis=-1),
            "kinds": tuple(kinds),
            "soft": soft,
        },
        horizon={"frequency": np.stack(horizon, axis=-1) / S, "kinds": tuple(kinds)},
        n_samples=int(S),
        confidence=float(confidence),
    )


def _append(table: dict, **columns) -> None:
    for k, v in columns.items():
        v = np.asarray(v)
        table[k] = np.concatenate([table[k], v]) if k in table else v
