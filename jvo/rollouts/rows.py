"""The constraint rows of a team's plans as `RowBlock` s (one per kind of row), the input of
`jvo.rollouts.violation_counts`."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ..problem import dense_layout

__all__ = ["POSITION", "VELOCITY", "RowBlock", "team_rows"]

VELOCITY, POSITION = 0, 1


class RowBlock(NamedTuple):
    """One kind of constraint row of every agent's plan, dense over groups and sides.

    For agent i, group g (a disjunction: at least one side must hold) and side m, the row's event
    is ``normals[i, g, m] · (L x_{steps[i, g] + 1}) ≥ bounds[i, g, m]``, ``L`` = Lv or Lp by
    ``output``.

    Attributes:
        kind: ``"vo"`` or ``"obstacle"``.
        output: `VELOCITY` (``L = Lv``, bounds in m/s) or `POSITION` (``L = Lp``, bounds in m).
        normals: (n, G, M, 2) float64 unit row normals.
        bounds: (n, G, M) float64 untightened thresholds [m/s or m, by `output`].
        steps: (n, G) int, horizon step k (0-based: x_{k+1}).
        others: (n, G) int, neighbour j or polygon o.
        sides: (n, G, M) int, side m or edge index e.
        risk: (n, G, M) float64 allocated risk of each row.
        active: (n, G, M) bool, the side the plan chose.
        valid: (n, G, M) bool, the row exists (padding and groups outside B_i are False).
        budget: (n,) float64 per-agent per-step bound (δ_i or ε_i).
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
    from ..prediction import prediction_matrices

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
        states: (n, nx) float64 observed states x̂_0 [m, m, m/s, m/s] the team arrays were
            computed from.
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
