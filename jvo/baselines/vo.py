"""The pure velocity-obstacle baseline of the paper's comparison, solved exactly by `bnb`.

At every step agent ``i`` takes the velocity closest to its preferred velocity outside the union of
the velocity obstacles of its neighbours, computed from the observed positions and velocities
(SPEC §3 geometry at the current time, no prediction, no noise model):

    minimise_v   ‖v − v_pref‖²
    subject to   v in the speed set (the box ``|v_x|, |v_y| ≤ v_max``, or a regular polygon
                 inscribed in the disc ``‖v‖ ≤ v_max``: an inner approximation),
                 for every neighbour j:  N_1·v ≥ c_1  or  N_2·v ≥ c_2   (v ∉ VO_ij).

A 2-D disjunctive QP with one group of two rows per neighbour: `bnb` returns its global optimum
(the union of VOs is not convex, so a local method or a sampled candidate set would not).
The command is realised as a single integrator (see `jvo.baselines._common`).
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

import bnb

from .. import geometry
from ..params import Params
from ..plans import PlanStats, PlanStatus
from ..scenarios import Scenario
from ._common import (
    REALISATIONS,
    SPEEDS,
    check_option,
    check_states,
    command_plan,
    no_obstacles,
    preferred_velocities,
)

__all__ = ["VOPlanner", "team_velocity_obstacles", "vo_problem"]


@jax.jit
def _team_vos(positions, velocities, radii, inflation):
    n = positions.shape[0]
    p_rel = positions[:, None, :] - positions[None, :, :]  # shape: (n, n, 2)
    r = radii[:, None] + radii[None, :] + inflation
    idx = jnp.arange(n)
    sign = jnp.where(idx[:, None] < idx[None, :], 1.0, -1.0)
    fallback = jnp.stack([sign, jnp.zeros_like(sign)], axis=-1)
    v_j = jnp.broadcast_to(velocities[None, :, :], p_rel.shape)
    kernel = jax.vmap(jax.vmap(geometry.vo_halfplanes))
    return kernel(p_rel, v_j, r, fallback)


def team_velocity_obstacles(states, radii, inflation: float = 0.0):
    """Every ordered pair's velocity obstacle at the current states (one jitted call).

    Args:
        states: (n, 4) float64 observed states [m, m, m/s, m/s].
        radii: (n,) float64 [m] agent radii.
        inflation: [m] added to ``r_i + r_j``.

    Returns:
        normals: (n, n, 2, 2) float64 unit normals ``N_m`` of ego i, neighbour j.
        offsets: (n, n, 2) float64 [m/s] ``c_m`` (v_i ∉ VO_ij iff ``N_m·v_i ≥ c_m`` for some m).
        overlap: (n, n) bool, the discs already overlap (both rows read "separate"); False on
            the diagonal (the diagonal's rows are meaningless and never used).
    """
    states = np.asarray(states, dtype=np.float64)
    out = _team_vos(states[:, :2], states[:, 2:4], np.asarray(radii, dtype=np.float64), float(inflation))
    normals, offsets, overlap = (np.asarray(a) for a in jax.device_get(out))
    overlap = overlap & ~np.eye(len(overlap), dtype=bool)
    if normals.dtype != np.float64:
        raise TypeError("the VO baseline needs float64: jax.config.update('jax_enable_x64', True)")
    return normals, offsets, overlap


def _speed_rows(v_max: float, speed: str, sides: int):
    if speed == "box":
        return np.zeros((0, 2)), np.zeros(0)
    ang = 2.0 * np.pi * (np.arange(sides) + 0.5) / sides
    return np.stack([np.cos(ang), np.sin(ang)], axis=1), np.full(sides, v_max * np.cos(np.pi / sides))


def vo_problem(
    v_pref,
    normals,
    offsets,
    v_max: float,
    *,
    speed: str = "box",
    disc_sides: int = 16,
    soft_weight: float | None = None,
) -> bnb.DisjunctiveQP:
    """The pure-VO command problem of one agent as a `bnb.DisjunctiveQP`.

    Decision ``x = v`` (2,) [m/s], or ``[v, s]`` with one slack ``s_g ≥ 0`` [m/s] per group when
    ``soft_weight`` is given (rows ``N_m·v + s_g ≥ c_m``, cost ``+ soft_weight·Σ s + 1e-6·‖s‖²``).

    Args:
        v_pref: (2,) float64 [m/s] preferred velocity; the cost is ``‖v − v_pref‖²`` (const
            included).
        normals: (G, 2, 2) float64 unit normals of the G neighbours' VOs.
        offsets: (G, 2) float64 [m/s] their offsets ``c_m``.
        v_max: speed bound [m/s].
        speed: ``"box"`` (per axis) or ``"disc"``: the regular ``disc_sides``-gon inscribed in
            ``‖v‖ ≤ v_max`` (edges at ``v_max·cos(π/sides)``).
        disc_sides: the sides of that polygon.
        soft_weight: [cost per m/s] the slack weight, or None for the hard problem.
    """
    v_pref = np.asarray(v_pref, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64).reshape(-1, 2, 2)
    offsets = np.asarray(offsets, dtype=np.float64).reshape(-1, 2)
    G = normals.shape[0]
    S, s_hi = _speed_rows(v_max, speed, disc_sides)
    n_always = S.shape[0]
    n_x = 2 if soft_weight is None else 2 + G
    A = np.zeros((n_always + 2 * G, n_x))
    A[:n_always, :2] = S
    A[n_always:, :2] = normals.reshape(2 * G, 2)
    l = np.concatenate([np.full(n_always, -np.inf), offsets.reshape(2 * G)])
    u = np.concatenate([s_hi, np.full(2 * G, np.inf)])
    groups = n_always + np.arange(2 * G).reshape(G, 2)
    P = np.zeros((n_x, n_x))
    P[:2, :2] = 2.0 * np.eye(2)
    q = np.zeros(n_x)
    q[:2] = -2.0 * v_pref
    lb = np.full(n_x, -v_max)
    ub = np.full(n_x, v_max)
    if soft_weight is not None:
        A[n_always:, 2:] = np.repeat(np.eye(G), 2, axis=0)
        P[2:, 2:] = 2e-6 * np.eye(G)
        q[2:] = soft_weight
        lb[2:] = 0.0
        ub[2:] = 2.0 * v_max + np.max(np.abs(offsets), initial=0.0)
    return bnb.DisjunctiveQP(P, q, A, l, u, groups, lb=lb, ub=ub, const=float(v_pref @ v_pref))


class VOPlanner:
    """Pure velocity obstacle: each step, the velocity nearest the preferred one outside every VO.

    Args:
        params: shared parameters (``v_max``, ``tau``, ``u_max``, ``horizon`` for the plan's
            length; ``solver``'s ``soft_weight``, ``soft_node_limit``, ``node_limit``,
            ``time_limit``); the noise model is not used.
        scenario: goals and radii (obstacles are not supported: `ScenarioError`).
        neighbours: ``"all"`` other agents (default) or ``"radius"`` (within ``sensing_radius`` m).
        sensing_radius: [m], for ``neighbours="radius"``.
        inflation: added to ``r_i + r_j`` in the VO discs [m]; None (default) takes
            ``params.vo_inflation``, the margin our planner uses against motion between samples
            (0.1 m in `jvo.Params()`, 0 in `jvo.Params.paper()`, the literal pure method).
        pass_right: [rad] tie-break: the preferred velocity is turned clockwise by this angle,
            so that two agents meeting head-on both pass on their right. Without it the side is
            a coin flip decided by the observation noise, and when both pick the same side in
            the world frame they stay head-on, re-flip every step and collide (measured on the
            2-agent swap with the 0.1 m margin: 3 of 3 seeds collided at 0, none at 0.05 rad).
        speed: ``"box"`` (default, the MPC planners' per-axis bound) or ``"disc"``.
        disc_sides: sides of the inscribed polygon of ``speed="disc"``.
        realise: ``"instant"`` (default: the paper's single integrator, ``u_0 = (c − v)/tau``
            unclipped) or ``"clipped"`` (``|u_0| ≤ u_max``).

    When every velocity of the speed set is inside some VO, the planner solves the soft problem
    of `vo_problem` (slack [m/s] per neighbour, weight ``params.solver.soft_weight``) and marks the step
    soft, as `jvo.Planner` does.
    """

    name = "vo"

    def __init__(
        self,
        params: Params,
        scenario: Scenario,
        *,
        neighbours: str = "all",
        sensing_radius: float = 2.0,
        inflation: float | None = None,
        speed: str = "box",
        disc_sides: int = 16,
        realise: str = "instant",
        pass_right: float = 0.05,
    ):
        no_obstacles(scenario, "vo")
        check_option("neighbours", neighbours, ("all", "radius"))
        check_option("speed", speed, SPEEDS)
        check_option("realise", realise, REALISATIONS)
        self.params, self.scenario = params, scenario
        self.neighbours, self.sensing_radius = neighbours, float(sensing_radius)
        self.inflation = float(params.vo_inflation if inflation is None else inflation)
        self.speed, self.disc_sides = speed, int(disc_sides)
        self.realise = realise
        self.pass_right = float(pass_right)
        c, s = np.cos(self.pass_right), np.sin(self.pass_right)
        self._turn = np.array([[c, s], [-s, c]])  # R(−pass_right): clockwise, to the right
        self.reset()

    def reset(self) -> None:
        """Forget the previous step's sides (the warm start)."""
        n = self.scenario.n_agents
        self._prev_sides = np.full((n, n), -1, dtype=np.int64)

    def plan_all(self, states) -> list:
        """One control step: a `jvo.Plan` per agent, ``command`` its velocity [m/s].

        Args:
            states: (n, 4) float64 [m, m, m/s, m/s] observed team states.
        """
        p = self.params
        n = self.scenario.n_agents
        t0 = time.perf_counter()
        states = check_states(states, n)
        normals, offsets, overlap = team_velocity_obstacles(states, self.scenario.radii, self.inflation)
        pos = states[:, :2]
        prefs = preferred_velocities(pos, self.scenario.goals, p.v_max, p.tau, self.speed)
        prefs = prefs @ self._turn.T
        mask = ~np.eye(n, dtype=bool)
        if self.neighbours == "radius":
            mask &= np.linalg.norm(pos[:, None] - pos[None], axis=-1) <= self.sensing_radius
        share = (time.perf_counter() - t0) / n
        return [
            self._plan_one(i, states[i], prefs[i], normals[i], offsets[i], overlap[i], mask[i], share)
            for i in range(n)
        ]

    def _plan_one(self, i, state, v_pref, normals, offsets, overlap, mask, share):
        p = self.params
        t0 = time.perf_counter()
        js = np.flatnonzero(mask)
        prob = vo_problem(
            v_pref, normals[js], offsets[js], p.v_max, speed=self.speed, disc_sides=self.disc_sides
        )
        warm = self._prev_sides[i, js]
        sol = bnb.solve(prob, warm_sides=warm, node_limit=p.solver.node_limit, time_limit=p.solver.time_limit)
        nodes, qp_solves, soft, max_slack = sol.nodes, sol.qp_solves, False, 0.0
        status = sol.status.name.lower()
        if sol.x is None:
            sprob = vo_problem(
                v_pref,
                normals[js],
                offsets[js],
                p.v_max,
                speed=self.speed,
                disc_sides=self.disc_sides,
                soft_weight=p.solver.soft_weight,
            )
            full = np.where(warm >= 0, warm, 0)
            ssol = bnb.solve(
                sprob, warm_sides=full, node_limit=p.solver.soft_node_limit, time_limit=p.solver.time_limit
            )
            nodes, qp_solves, soft = nodes + ssol.nodes, qp_solves + ssol.qp_solves, True
            status = PlanStatus.soft(ssol.status.name.lower())
            if ssol.x is not None:
                sol, command = ssol, ssol.x[:2]
                max_slack = float(np.max(ssol.x[2:], initial=0.0))
            else:  # the soft problem is feasible by construction; only limits can get here
                command, max_slack = np.zeros(2), float("inf")
        else:
            command = sol.x[:2]
        command = np.clip(command, -p.v_max, p.v_max)
        self._prev_sides[i].fill(-1)
        if sol.sides is not None and js.size:
            self._prev_sides[i, js] = sol.sides
        objective = float(np.sum((command - v_pref) ** 2))
        stats = PlanStats(
            time=time.perf_counter() - t0 + share,
            nodes=int(nodes),
            qp_solves=int(qp_solves),
            soft=soft,
            max_slack=max_slack,
            gap=float(sol.gap if sol.x is not None else np.inf),
            n_neighbours=int(js.size),
            n_groups=int(js.size),
            overlaps=int(overlap[js].sum()),
        )
        return command_plan(p, state, command, self.realise, objective=objective, status=status, stats=stats)
