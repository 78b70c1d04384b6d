"""One agent's disjunctive QP: its data (`AgentProblem`), its assembly from the team arrays
(`assemble`), the warm-start memory of its solves (`AgentMemory`), the JAX → numpy hand-off
of a control step (`to_numpy`) and the braking plan the fallback completes (`brake_plan`)."""

from __future__ import annotations

import dataclasses

import numpy as np

import bnb

from ._condensed import TeamProblems
from ._errors import ResourceError

__all__ = ["AgentMemory", "AgentProblem", "AgentRows", "assemble", "brake_plan", "stop_groups", "to_numpy"]


@dataclasses.dataclass(frozen=True, eq=False)
class AgentProblem:
    """Agent i's disjunctive QP and the meaning of its groups.

    qp: the `bnb.DisjunctiveQP` (decision U (2N,)). Its first ``n_always`` rows are the velocity
    bounds; then come the grouped rows, group g being rows ``n_always + group_ptr[g] …
    n_always + group_ptr[g+1] − 1``: first the VO groups (neighbour, step; M rows each), then the
    polygon groups (obstacle, step; one row per edge), then the first step's stop-point groups
    (obstacle; `jvo.problem.stop_gain`), which count as polygon groups of step 0.

    group_neighbour: (G,) neighbour j of a VO group, −1 for a polygon group;
    group_obstacle: (G,) polygon o of a polygon group, −1 for a VO group;
    group_step: (G,) horizon step k (0-based, i.e. x_{k+1});
    group_ptr: (G+1,) offsets of the groups into the grouped rows;
    backoff: (R,) tightening of each grouped row [m/s for VO rows, m for edges];
    ttc: (G,) [s] time of closest approach of a VO pair, 0 for polygons (most urgent);
    row_side: (R,) what each grouped row is within its disjunction: the VO side m, or the polygon
    row e (edge or corner, `jvo.obstacles.pack` order); a group may hold a subset of its
    polygon's rows (the first step's chord rule), so warm starts go by this id, not by position;
    overlaps: predicted-overlap pairs handled by the SPEC §3 fallback;
    group_stop: (G,) bool, True for a stop-point group (None: there is none).
    """

    qp: bnb.DisjunctiveQP
    group_neighbour: np.ndarray
    group_obstacle: np.ndarray
    group_step: np.ndarray
    group_ptr: np.ndarray
    backoff: np.ndarray
    ttc: np.ndarray
    n_always: int
    overlaps: int
    row_side: np.ndarray | None = None
    group_stop: np.ndarray | None = None

    @property
    def links(self) -> bnb.Links | None:
        """The families of groups for `bnb.solve`'s linked dive: one per neighbour (its VO
        groups over the steps, labelled by side) and one per polygon (its edge groups and stop
        point, labelled by row); None without row ids."""
        if self.row_side is None:
            return None
        if self.group_step.size == 0:  # most agent-steps: one shared empty family list
            return _NO_LINKS
        # neighbour j ↦ 2j, polygon o ↦ 2o + 1
        family = np.where(self.group_neighbour >= 0, 2 * self.group_neighbour, 2 * self.group_obstacle + 1)
        return bnb.Links(family.astype(np.int64), self.row_side.astype(np.int64))

    def group_max(self, values: np.ndarray) -> np.ndarray:
        """(G,) maximum of per-grouped-row ``values`` (R,) within each group."""
        if self.group_step.size == 0:
            return np.zeros(0)
        return np.maximum.reduceat(values, self.group_ptr[:-1])

    def group_argmax(self, values: np.ndarray) -> np.ndarray:
        """(G,) position within its group of each group's largest ``values`` (R,) entry."""
        G = self.group_step.size
        if G == 0:
            return np.zeros(0, dtype=np.int64)
        sizes = np.diff(self.group_ptr)
        owner = np.repeat(np.arange(G), sizes)
        pad = np.full((G, int(sizes.max())), -np.inf)
        pad[owner, np.arange(values.size) - self.group_ptr[owner]] = values
        return np.argmax(pad, axis=1)


@dataclasses.dataclass(frozen=True, eq=False)
class AgentMemory:
    """What the next solves of some agents read of their previous ones (`Planner.memory`).

    An agent's solve depends on the team arrays, its index and this state of its own only, so
    the agents of a control step can be solved anywhere (`jvo.parallel`) and their memory put back
    (`Planner.restore`).

    Attributes:
        agents: (a,) int64 agent indices.
        sides: (a, n, N) int64 VO side chosen against neighbour j at step k (−1: none).
        obs_sides: (a, O, N) int64 polygon row per obstacle and step.
        stop_sides: (a, O) int64 stop-point row per obstacle.
        U: a previous plans (2N,) [m/s²], None before the first step.
    """

    agents: np.ndarray
    sides: np.ndarray
    obs_sides: np.ndarray
    stop_sides: np.ndarray
    U: tuple


def stop_groups(prob: AgentProblem) -> np.ndarray:
    """(G,) bool: the stop-point groups of ``prob``."""
    if prob.group_stop is None:
        return np.zeros(prob.group_step.size, dtype=bool)
    return prob.group_stop


def to_numpy(tree: TeamProblems) -> TeamProblems:
    """``tree`` (`jvo.problem.TeamProblems` of JAX arrays, any leading batch axes) as numpy arrays:
    the one JAX → numpy hand-off of a control step, with the float64 check and the check that
    the neighbour layout held every set (`jvo.problem.team_problems` recomputes when it did not,
    except inside a traced call)."""
    if tree.vo_lower.dtype != np.float64:
        raise TypeError(
            "jvo needs float64 for solver-facing arrays but got "
            f"{tree.vo_lower.dtype}; call jax.config.update('jax_enable_x64', True) first."
        )
    # np.asarray per leaf: read-only numpy views of the CPU buffers, without device_get's
    # asynchronous copy per leaf (33 against 226 µs of hand-off for 25 small arrays).
    out = TeamProblems(*(np.asarray(a) for a in tree))
    if np.any(out.overflow):
        need = np.asarray(out.layout_need).reshape(-1, 2).max(axis=0)
        raise ResourceError(
            f"the neighbour layout of {out.neighbours.shape[-1]} slots per agent was too small "
            f"(largest grid cell {need[0]} agents, largest neighbour set {need[1]}): the sets "
            "are incomplete. Call jvo.problem.team_problems outside jit (it grows the layout) "
            "or pass a capacity from jvo.problem.grow_capacity."
        )
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class AgentRows:
    """The matrices every agent problem of a planner shares (`jvo.problem.qp_matrices`).

    Attributes:
        H: (nU, nU) cost Hessian, nU = nu · N.
        LvSu: (N, 2, nU) the predicted velocities v_{k+1} = LvSu[k] U + (state part) [m/s].
        LpSu: (N, 2, nU) the predicted positions p_{k+1} = LpSu[k] U + (state part) [m].
        vel_rows: (2N, nU) the always-on velocity-bound rows.
        lb: (n, nU) each agent's lower input bounds [m/s²] (tightened by a feedback's spread).
        ub: (n, nU) the upper input bounds [m/s²].
        horizon: N.
        n_sides: M, rows of a VO group.
        without_groups: agent i ↦ its checked problem without groups, whose vectors each such
            step replaces (filled by `assemble`).
    """

    H: np.ndarray
    LvSu: np.ndarray
    LpSu: np.ndarray
    vel_rows: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    horizon: int
    n_sides: int
    without_groups: dict = dataclasses.field(default_factory=dict, repr=False)


def assemble(team: TeamProblems, agent: int, rows: AgentRows) -> AgentProblem:
    """Agent ``agent``'s disjunctive QP from the numpy team arrays and the planner's ``rows``.

    Args:
        team: numpy `jvo.problem.TeamProblems` of one control step (no batch axes).
        agent: the agent index i.
        rows: the planner's fixed matrices (`AgentRows`).
    """
    i = agent
    slots = np.flatnonzero(team.mask[i])  # B_i's slots, in increasing neighbour j
    if not slots.size and not team.obs_active[i].any() and not team.obs_stop_active[i].any():
        return _without_groups(team, i, rows)
    return _with_groups(team, i, rows, slots)


def _with_groups(team: TeamProblems, i: int, rows: AgentRows, slots: np.ndarray) -> AgentProblem:
    """`assemble` in general: ``slots`` (nj,) are agent i's neighbour slots."""
    N, M = rows.horizon, rows.n_sides
    js = team.neighbours[i, slots]
    normals = team.vo_normals[i, slots]  # shape: (nj, N, M, 2)
    G_vo = js.size * N
    vo_rows = np.einsum(
        "gmd,gdu->gmu", normals.reshape(G_vo, M, 2), rows.LvSu[np.tile(np.arange(N), js.size)]
    ).reshape(G_vo * M, rows.H.shape[0])
    # Polygon groups: the active (step, obstacle) pairs, one row per valid edge.
    ks, os = np.nonzero(team.obs_active[i])  # shape: (G_o,) each
    sel = team.obs_usable[i, ks, os]  # shape: (G_o, E)
    gi, es = np.nonzero(sel)
    kr, orow = ks[gi], os[gi]
    obs_rows = np.einsum("rd,rdu->ru", team.obs_normals[orow, es], rows.LpSu[kr]).reshape(
        es.size, rows.H.shape[0]
    )
    # Stop-point groups: rows on s_1 = p_1 + c v_1, the first step's usable rows.
    ss = np.flatnonzero(team.obs_stop_active[i])  # shape: (G_s,)
    sel_s = team.obs_stop_usable[i, ss]  # shape: (G_s, E)
    gs, es_s = np.nonzero(sel_s)
    LsSu = rows.LpSu[0] + team.stop_gain[i] * rows.LvSu[0]  # shape: (2, nU)
    stop_rows = team.obs_normals[ss[gs], es_s] @ LsSu  # shape: (R_s, nU)
    sizes = np.concatenate([np.full(G_vo, M), sel.sum(axis=1), sel_s.sum(axis=1)]).astype(np.int64)
    group_ptr = np.concatenate([[0], np.cumsum(sizes)])
    n_always = rows.vel_rows.shape[0]
    A = np.concatenate([rows.vel_rows, vo_rows, obs_rows, stop_rows])
    l = np.concatenate(
        [
            team.vel_lower[i],
            team.vo_lower[i, slots].reshape(G_vo * M),
            team.obs_lower[i, kr, orow, es],
            team.obs_stop_lower[i, ss[gs], es_s],
        ]
    )
    u = np.concatenate([team.vel_upper[i], np.full(A.shape[0] - n_always, np.inf)])
    groups = bnb.Groups(n_always + np.arange(group_ptr[-1]), group_ptr)
    qp = bnb.DisjunctiveQP(
        rows.H,
        team.q[i],
        A,
        l,
        u,
        groups,
        lb=rows.lb[i],
        ub=rows.ub[i],
        const=float(team.const[i]),
    )
    G_o, G_s = ks.size, ss.size
    return AgentProblem(
        qp=qp,
        group_neighbour=np.concatenate([np.repeat(js, N), np.full(G_o + G_s, -1)]),
        group_obstacle=np.concatenate([np.full(G_vo, -1), os, ss]),
        group_step=np.concatenate([np.tile(np.arange(N), js.size), ks, np.zeros(G_s, np.int64)]),
        group_ptr=group_ptr,
        backoff=np.concatenate(
            [
                team.vo_backoff[i, slots].reshape(G_vo * M),
                team.obs_backoff[i, kr, orow, es],
                np.zeros(es_s.size),
            ]
        ),
        ttc=np.concatenate([np.repeat(team.ttc[i, slots], N), np.zeros(G_o + G_s)]),
        row_side=np.concatenate([np.tile(np.arange(M), G_vo), es, es_s]).astype(np.int64),
        n_always=n_always,
        overlaps=int(team.overlap[i, slots].sum()),
        group_stop=np.concatenate([np.zeros(G_vo + G_o, bool), np.ones(G_s, bool)]),
    )


_NO_INT = np.zeros(0, np.int64)
_NO_INT.flags.writeable = False
_NO_GROUPS = bnb.Groups(_NO_INT, np.zeros(1, np.int64))
_NO_LINKS = bnb.Links(_NO_INT, _NO_INT)


def _without_groups(team: TeamProblems, i: int, rows: AgentRows) -> AgentProblem:
    """`assemble` for an agent with no neighbour and no polygon in range: the velocity rows only
    (most agent-steps in open space; the general path gives the same problem). Its matrices are
    the same at every step, so the checked problem of the agent's first such step is reused with
    the new vectors (`bnb.DisjunctiveQP.with_vectors`)."""
    base = rows.without_groups.get(i)
    if base is None:
        base = rows.without_groups[i] = bnb.DisjunctiveQP(
            rows.H,
            team.q[i],
            rows.vel_rows,
            team.vel_lower[i],
            team.vel_upper[i],
            _NO_GROUPS,
            lb=rows.lb[i],
            ub=rows.ub[i],
            const=float(team.const[i]),
        )
        qp = base
    else:
        qp = base.with_vectors(
            q=team.q[i], l=team.vel_lower[i], u=team.vel_upper[i], const=float(team.const[i])
        )
    return AgentProblem(
        qp=qp,
        group_neighbour=_NO_INT,
        group_obstacle=_NO_INT,
        group_step=_NO_INT,
        group_ptr=np.zeros(1, np.int64),
        backoff=np.zeros(0),
        ttc=np.zeros(0),
        row_side=_NO_INT,
        n_always=rows.vel_rows.shape[0],
        overlaps=0,
        group_stop=np.zeros(0, bool),
    )


# ----------------------------------------------------------------- solving


def brake_plan(model, x0: np.ndarray, lb: np.ndarray, ub: np.ndarray, horizon: int) -> np.ndarray:
    """(nU,) inputs [m/s²] that cancel the velocity as fast as the box ``lb ≤ U ≤ ub`` (nU,)
    allows, from the state x0 (nx,) of the `jvo.models.LinearModel` ``model``, over ``horizon``
    steps (least squares per step, clipped to the box)."""
    x = np.array(x0, dtype=np.float64)
    U = np.zeros((horizon, model.nu))
    B_v = model.Lv @ model.B  # shape: (2, nu)
    for k in range(horizon):
        v = model.Lv @ x
        box = slice(k * model.nu, (k + 1) * model.nu)
        U[k] = np.clip(np.linalg.lstsq(B_v, -v, rcond=None)[0], lb[box], ub[box])
        x = model.A @ x + model.B @ U[k]
    return U.ravel()
