"""Assembly of every agent's condensed QP and disjunction groups in ONE batched JAX step.

Per agent ``i`` (decision ``U = [u_0; …; u_{N-1}]``, ``2N`` entries):

- cost ``J = ½ Uᵀ H U + qᵀ U + const`` with ``H = 2(Suᵀ Q̄ Su + R̄)``, ``q = 2 Suᵀ Q̄ e``,
  ``const = eᵀ Q̄ e``, ``e = Sx x̂_0 − X_ref`` (SPEC §2, constant included);
- always-on rows: ``-v_max,i ≤ Lv x̂_k ≤ v_max,i`` (loosened to the reachable set when the observed
  speed is already beyond the bound, so the rows are never infeasible on their own);
- one group per (neighbour j, step k) of ``M`` rows ``n_m · Lv Su_k U ≥ c_m + g_m − n_m · Lv Sx_k x̂_0``
  (SPEC §3–4), of which at least one must hold;
- one group per (polygon o, step k) of ``m_o`` rows ``a_n · Lp Su_k U ≥ c_n + r_i + g_n − a_n · Lp Sx_k x̂_0``
  (edge half-planes inflated by the agent radius, `jvo.obstacles`), tightened with the position
  covariance, ``g_n = Φ⁻¹(1 − ε_on) sqrt(a_nᵀ Σp_k a_n)``, ``ε_on = ε_i / (m_o · |obstacles|)``
  (SPEC §4: per step, Boole over the obstacles, and over the edges of each as the SPEC's
  allocation). Groups that hold for every input in the box ``|u| ≤ u_max`` are marked inactive;
- one *stop-point* group per polygon at the first step, on ``s_1 = p_1 + c v_1`` with
  ``c = |v_0|_∞ / u_max + 3τ/2`` [s]: a point beyond where the agent comes to rest when it brakes
  from x_1 along its velocity (see `stop_gain`). It keeps that braking manoeuvre out of the
  polygon, so an agent does not reach a speed at which no input can keep it out of a wall. The
  rows are the polygon's inflated geometry (no chance tightening: the stop point certifies a
  manoeuvre, it is not a predicted position), and they are the first step's usable rows, the
  ones ``p_0`` already satisfies: the certificate needs ``p_1`` and ``s_1`` beside one edge, and
  a stop point beside another edge (round a corner) lets the braking path cut that corner.

`team_problems` returns these as arrays for the whole team (and any leading batch axes of runs);
`jvo.planner` does the one numpy hand-off and builds `bnb.DisjunctiveQP` objects from them.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from . import geometry, risk
from ._condensed import QPMatrices as QPMatrices
from ._condensed import TeamProblems as TeamProblems
from ._condensed import qp_matrices as qp_matrices
from ._polygon_rows import obstacle_rows
from ._polygon_rows import stop_gain as stop_gain
from .params import Params

__all__ = [
    "DENSE_MAX_AGENTS",
    "QPMatrices",
    "TeamProblems",
    "default_capacity",
    "dense_layout",
    "grow_capacity",
    "qp_matrices",
    "stop_gain",
    "team_problems",
]

DENSE_MAX_AGENTS = 32
"""Teams of at most this many agents use the dense layout (K = n): up to 20 agents both layouts
cost the same within the timing noise, from 50 the grid's is several times cheaper
(``bench/results/scale``); the dense layout also keeps one compiled step per team size."""
DEFAULT_CELL = 16
"""Agents per grid cell of the first layout (`default_capacity`)."""
DEFAULT_SLOTS = 16
"""Neighbour slots K of the first grid layout, rules other than ``"knn"`` (`default_capacity`)."""


def _neighbour_sets(states, radii, s: Params, capacity) -> geometry.NeighbourSets:
    """B_i of every agent of one run in the dense (capacity None) or the grid layout."""
    pos, vel = states[:, :2], states[:, 2:4]
    nb = s.neighbours
    rule = dict(
        horizon_time=s.filter_window,
        sensing_radius=nb.radius,
        k_nearest=nb.k,
        ttc_margin=nb.margin,
        near_radius=nb.radius,
    )
    if capacity is None:
        return geometry.dense_sets(*geometry.neighbour_mask(pos, vel, radii, nb.rule, **rule))
    return geometry.neighbour_candidates(
        pos, vel, radii, nb.rule, cell_capacity=capacity[0], slots=capacity[1], **rule
    )


@functools.partial(jax.jit, static_argnames=("static", "capacity"))
def _layout_need(states, radii, static, capacity):
    """(need, overflow) of `_neighbour_sets` for every run (leading axes of ``states``)."""

    def fn(x, r):
        sets = _neighbour_sets(x, r, static, capacity)
        return sets.need, sets.overflow

    for _ in range(states.ndim - 2):
        fn = jax.vmap(fn)
    return fn(states, radii)


def _team(
    states,
    refs,
    radii,
    deltas,
    epsilons,
    v_max,
    u_max,
    obs_normals,
    obs_offsets,
    obs_valid,
    mats: QPMatrices,
    s: Params,
    capacity: tuple[int, int] | None,
) -> TeamProblems:
    """One run: states (n, nx) observed, refs (n, nx), radii (n,), deltas (n,), epsilons (n,),
    per-agent bounds v_max, u_max (n,), polygons (O, E, 2) normals, (O, E) offsets, valid flags;
    capacity: None for the dense layout, else (cell capacity, slots K) of the grid."""
    n = states.shape[0]
    N = s.horizon
    with jax.named_scope("cost"):
        free = jnp.einsum("kxy,iy->ikx", mats.Sx, states)  # shape: (n, N, nx)
        err = free - refs[:, None, :]
        q = 2.0 * jnp.einsum("kxu,kxy,iky->iu", mats.Su, mats.Qbar, err)
        const = jnp.einsum("ikx,kxy,iky->i", err, mats.Qbar, err)
    with jax.named_scope("velocity_bounds"):
        v_free = jnp.einsum("kax,ix->ika", mats.LvSx, states)  # shape: (n, N, 2)
        # shape: (n, N, 2); reach_loss: the input box's tightening (zeros without feedback)
        reach = mats.reach[None] * (u_max / s.u_max)[:, None, None] - mats.reach_loss[None]
        vm = v_max[:, None, None]
        upper = jnp.maximum(vm, v_free - reach + 1e-9)
        lower = jnp.minimum(-vm, v_free + reach - 1e-9)
        vel_lower = (lower - v_free).reshape(n, 2 * N)
        vel_upper = (upper - v_free).reshape(n, 2 * N)
    with jax.named_scope("neighbours"):
        pos, vel = states[:, :2], states[:, 2:4]
        sets = _neighbour_sets(states, radii, s, capacity)
        nb, mask = sets.index, sets.is_member  # shape: (n, K) each
        row_risk = risk.allocate(deltas, sets.count, s.risk_allocation)
    with jax.named_scope("velocity_obstacles"):
        t = s.tau * jnp.arange(1, N + 1)  # shape: (N,)
        p_rel = (pos[:, None] - pos[nb])[:, :, None, :] + t[:, None] * (vel[:, None] - vel[nb])[
            :, :, None, :
        ]  # shape: (n, K, N, 2)
        r = (radii[:, None] + radii[nb] + s.vo_inflation)[:, :, None]
        sign = jnp.where(jnp.arange(n)[:, None] < nb, 1.0, -1.0)
        fallback = jnp.stack([sign, jnp.zeros_like(sign)], axis=-1)[:, :, None, :]
        apex = vel[:, None] + s.responsibility * (vel[nb] - vel[:, None])  # shape: (n, K, 2)
        v_j = jnp.broadcast_to(apex[:, :, None, :], p_rel.shape)
        kernel = functools.partial(geometry.vo_halfplanes, t_cut=s.vo_horizon)
        for _ in range(3):
            kernel = jax.vmap(kernel)
        normals, offsets, overlap = kernel(
            p_rel, v_j, jnp.broadcast_to(r, p_rel.shape[:3]), jnp.broadcast_to(fallback, p_rel.shape)
        )  # shapes: (n, K, N, M, 2), (n, K, N, M), (n, K, N)
    with jax.named_scope("tightening"):
        backoff = risk.tightening(normals, mats.SigmaV[None, None, :, None], row_risk[:, None, None, None])
        vo_lower = offsets + backoff - jnp.einsum("ijkmd,ikd->ijkm", normals, v_free)
    with jax.named_scope("obstacles"):
        rows = obstacle_rows(states, radii, epsilons, u_max, obs_normals, obs_offsets, obs_valid, mats, s)
    return TeamProblems(
        q=q,
        const=const,
        vel_lower=vel_lower,
        vel_upper=vel_upper,
        vo_normals=normals,
        vo_lower=vo_lower,
        vo_backoff=backoff,
        mask=mask,
        overlap=overlap & mask[:, :, None],
        ttc=sets.ttc,
        row_risk=row_risk,
        neighbours=nb,
        layout_need=sets.need,
        overflow=sets.overflow,
        obs_normals=obs_normals,
        obs_valid=obs_valid,
        obs_lower=rows.lower,
        obs_backoff=rows.backoff,
        obs_active=rows.active,
        obs_risk=rows.risk,
        obs_usable=rows.usable,
        stop_gain=rows.stop_gain,
        obs_stop_lower=rows.stop_lower,
        obs_stop_active=rows.stop_active,
        obs_stop_usable=rows.stop_usable,
    )


@functools.partial(jax.jit, static_argnames=("static", "capacity"))
def _team_batched(
    states,
    refs,
    radii,
    deltas,
    epsilons,
    v_max,
    u_max,
    obs_normals,
    obs_offsets,
    obs_valid,
    mats,
    static,
    capacity,
):
    fn = functools.partial(_team, mats=mats, s=static, capacity=capacity)
    for _ in range(states.ndim - 2):
        fn = jax.vmap(fn)
    return fn(states, refs, radii, deltas, epsilons, v_max, u_max, obs_normals, obs_offsets, obs_valid)


def default_capacity(n_agents: int, params: Params) -> tuple[int, int] | None:
    """The first layout `team_problems` tries for a team of ``n_agents``.

    None (dense, K = n) for rule ``"all"`` and for teams of at most `DENSE_MAX_AGENTS`; else the
    grid's (cell capacity, slots K): `DEFAULT_CELL` agents per cell and ``min(neighbours.k, n − 1)``
    slots for ``"knn"``, else ``min(DEFAULT_SLOTS, n − 1)``. `grow_capacity` enlarges it when a
    step needs more, which compiles the step again (seconds: in a 50-agent swap at 8 / 8 the jam
    outgrew the layout at step 13, and that step took 2.4 s); the defaults hold the suite's jams.

    Args:
        n_agents: n, the team size.
        params: the formulation (its neighbour rule and ``neighbours.k``).

    Returns:
        None for the dense layout, else the grid's ``(cell capacity, slots K)``.
    """
    rule = params.neighbours.rule
    if rule == "all" or n_agents <= DENSE_MAX_AGENTS:
        return None
    cap = params.neighbours.k if rule == "knn" else DEFAULT_SLOTS
    return _fit(DEFAULT_CELL, n_agents), max(1, min(cap, n_agents - 1))


def _fit(cell: int, n: int) -> int:
    """A cell capacity whose 3 × 3 cells read fewer places than n, else n (every agent is read)."""
    return cell if 9 * cell < n else n


def _pow2(x: int) -> int:
    return 1 << max(0, int(x) - 1).bit_length()


def grow_capacity(capacity: tuple[int, int], need, n_agents: int) -> tuple[int, int]:
    """A grid capacity that holds ``need``.

    Each part of ``capacity`` that is too small is rounded up to a power of two (slots at most
    n − 1; a cell capacity whose cells would read n places or more becomes n, every agent read
    once).

    Args:
        capacity: the grid's current ``(cell capacity, slots K)``.
        need: (..., 2) int `TeamProblems.layout_need`: the largest cell load and the largest
            |B_i| (any leading axes).
        n_agents: n, the team size.

    Returns:
        The grown ``(cell capacity, slots K)``.
    """
    need = np.asarray(need).reshape(-1, 2).max(axis=0)
    cell = capacity[0] if need[0] <= capacity[0] else _pow2(need[0])
    slots = capacity[1] if need[1] <= capacity[1] else min(_pow2(need[1]), max(n_agents - 1, 1))
    return _fit(cell, n_agents), slots


def dense_layout(team: TeamProblems) -> TeamProblems:
    """The numpy ``team`` (no leading axes) in the dense layout: K = n, slot j holds agent j.

    The pair arrays (vo_*, mask, overlap, ttc) are scattered to (n, n, ...); empty places hold
    zeros (False in ``mask`` and ``overlap``).
    """
    n = team.neighbours.shape[0]
    if team.neighbours.shape[1] == n and np.array_equal(
        team.neighbours, np.broadcast_to(np.arange(n), (n, n))
    ):
        return team
    rows, slots = np.nonzero(team.mask)
    cols = team.neighbours[rows, slots]
    moved = {}
    for name in ("vo_normals", "vo_lower", "vo_backoff", "mask", "overlap", "ttc"):
        a = np.asarray(getattr(team, name))
        out = np.zeros((n, n, *a.shape[2:]), dtype=a.dtype)
        out[rows, cols] = a[rows, slots]
        moved[name] = out
    return team._replace(neighbours=np.broadcast_to(np.arange(n), (n, n)).copy(), **moved)


def team_problems(
    states,
    refs,
    radii,
    deltas,
    mats: QPMatrices,
    params: Params,
    *,
    epsilons=None,
    v_max=None,
    u_max=None,
    obs_normals=None,
    obs_offsets=None,
    obs_valid=None,
    capacity: tuple[int, int] | None | str = "auto",
) -> TeamProblems:
    """Every agent's QP data for one control step, for all agents (and runs) in one jitted call.

    The neighbour sets come from a grid (`jvo.geometry.neighbour_candidates`) into K slots per
    agent, or, for small teams and the rule ``"all"``, from the dense filter with K = n
    (`default_capacity`). The sets are the same either way. When a step needs more room than
    the capacity, the result's ``overflow`` is set. Outside a trace the sets are first computed
    alone and the capacity grown (`grow_capacity`) until they fit: the layout is a function of
    the data. A traced caller
    (inside ``jit``) gets `default_capacity` or the given one and must check ``overflow``.

    Args:
        states: (..., n, nx) float64 observed states [m, m, m/s, m/s].
        refs: (..., n, nx) float64 reference states ``[goal, 0, 0]`` [m, m, m/s, m/s].
        radii: (..., n) float64 [m] agent radii.
        deltas: (..., n) float64 per-agent VO risk bounds δ_i.
        mats: `qp_matrices(params)`.
        params: the formulation (its options are static).
        epsilons: (..., n) float64 per-agent obstacle risk bounds ε_i (default ``params.epsilon``).
        v_max: (..., n) float64 per-agent velocity bounds per axis [m/s] (default ``params.v_max``).
        u_max: (..., n) float64 per-agent input bounds per axis [m/s²] (default ``params.u_max``).
        obs_normals: (..., O, E, 2) float64 polygon row normals from `jvo.obstacles.pack`
            (default: no obstacles).
        obs_offsets: (..., O, E) float64 their offsets [m] (`jvo.obstacles.pack`).
        obs_valid: (..., O, E) bool, False on padding rows (`jvo.obstacles.pack`).
        capacity: ``"auto"`` (`default_capacity`), None for the dense layout, or a grid's
            (cell capacity, slots K) to start from.

    Returns:
        `TeamProblems` of jax arrays with the same leading axes.
    """
    batch = jnp.shape(radii)[:-1]
    if epsilons is None:
        epsilons = jnp.full(jnp.shape(radii), params.epsilon)
    if v_max is None:
        v_max = jnp.full(jnp.shape(radii), params.v_max)
    if u_max is None:
        u_max = jnp.full(jnp.shape(radii), params.u_max)
    if obs_normals is None:
        obs_normals = jnp.zeros((*batch, 0, 3, 2))
        obs_offsets = jnp.zeros((*batch, 0, 3))
        obs_valid = jnp.zeros((*batch, 0, 3), dtype=bool)
    if capacity == "auto":
        capacity = default_capacity(jnp.shape(radii)[-1], params)
    args = (states, refs, radii, deltas, epsilons, v_max, u_max, obs_normals, obs_offsets, obs_valid, mats)
    static = params.formulation()  # hashable: the jit-static form
    if capacity is not None and not isinstance(states, jax.core.Tracer):
        # The sets alone are cheap: find a capacity that holds them before the whole step.
        need, overflow = jax.device_get(_layout_need(states, radii, static, capacity))
        n = jnp.shape(radii)[-1]
        while np.any(overflow):
            capacity = grow_capacity(capacity, need, n)
            need, overflow = jax.device_get(_layout_need(states, radii, static, capacity))
    return _team_batched(*args, static, capacity)
