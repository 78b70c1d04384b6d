"""Planner parameters: the paper's Appendix values (SPEC §7) and the formulation options.

`Params()` is the project's default formulation; `Params.paper()` the paper's literal one
(all other agents as neighbours, no disc inflation, no VO truncation, ``δ_i / (2|B_i|)``).
See the README ("Making the 20-agent swap safe") for why the defaults differ and by how much.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._errors import ParamsError
from .models import LinearModel, double_integrator

__all__ = ["Params"]

NEIGHBOUR_RULES = ("all", "radius", "knn", "ttc")


def _matrix(name, value, n):
    m = np.array(value, dtype=np.float64)
    if m.ndim == 1:
        m = np.diag(m)
    if m.shape != (n, n):
        raise ParamsError(f"{name} must be ({n}, {n}) or a diagonal of length {n}, got {m.shape}.")
    if not np.all(np.isfinite(m)):
        raise ParamsError(f"{name} contains NaN or inf: {m}.")
    if not np.allclose(m, m.T, atol=1e-12):
        raise ParamsError(f"{name} must be symmetric, got {m}.")
    lo = np.linalg.eigvalsh(m).min()
    if lo < -1e-12:
        raise ParamsError(f"{name} must be positive semidefinite; its smallest eigenvalue is {lo:.3g}.")
    m.setflags(write=False)
    return m


@dataclasses.dataclass(frozen=True, eq=False)
class Params:
    """Everything the planner needs besides the scenario.

    Model and cost (SPEC §1–2, §7):
        horizon: N, prediction steps (>= 1).  tau: sampling time [s].
        Q, QN: (4, 4) stage and terminal state weights.  R: (2, 2) input weight.
        v_max: velocity bound [m/s] per axis on predicted means.  u_max: input bound [m/s²] per axis.
        W: (4, 4) process-noise covariance per step.  P: (4, 4) observation / initial-belief covariance.
        model: the agents' `LinearModel` (default: double integrator with ``tau``).

    Risk (SPEC §4):
        delta: per-agent per-step VO risk bound δ_i in (0, 0.5).
        epsilon: per-agent per-step obstacle risk bound ε_i in (0, 0.5).
        risk_allocation: ``"paper"`` (δ_i / 2|B_i|) or ``"neighbour"`` (δ_i / |B_i|); see `jvo.risk`.
        tightening_steps: if set, the covariance used for the back-off stops growing after this
            many steps (``Σ_min(k, K)``): the far horizon is planned with the risk bound of step K.
            Not a guarantee beyond K; off (None) by default.

    Neighbour set B_i (SPEC §3):
        neighbours: ``"all"`` (the paper), ``"radius"`` (within ``sensing_radius``), ``"knn"``
            (``k_nearest`` closest), or ``"ttc"``: j counts when, at constant velocity from the
            observed states, the two discs come within ``r_i + r_j + ttc_margin`` during
            ``[0, ttc_window]``, or are already within ``near_radius``.
        ttc_window: look-ahead [s] of the ``"ttc"`` filter; None means ``N·tau``, plus
            ``vo_horizon`` when the VO is truncated (a neighbour then enters B_i while its third
            row, "close the gap slower than in T", is still satisfiable at every horizon step).
        vo_inflation: added to ``r_i + r_j`` in the VO discs [m], to cover motion between samples.
        vo_horizon: time-truncated VO [s]: a third half-plane ``p̂·(v_i − v_j) ≥ −(d − r)/T`` per
            disjunction ("no collision within T at constant velocity"). None: the paper's cone.

    Solver:
        big_m: M of the big-M export (1e4).  node_limit, time_limit [s]: B&B limits per solve.
        feasibility_node_limit: when set, the hard B&B goes soft after this many nodes without a
            feasible plan (default None: only ``node_limit`` and ``time_limit``). Proving
            infeasibility took up to ~900 nodes (about 1 s) while every feasible hard problem of
            circle6 (seeds 0–2) and circle20 (seed 0) needed at most 268 nodes, so 200 saves time;
            but in one of 48 noise-study runs (circle6, W/4) the extra soft steps it caused ended
            in a collision that the default avoids, so it is off by default.
        branch_by_step: until the hard B&B has a plan, branch on the earliest prediction step's
            violated groups first (`bnb.solve` ``priorities``). An infeasible problem is then
            usually proved so within the first few steps' groups (5–11 nodes on circle6 problems
            that took 1 s, the time limit, without it) and the first plan is found in time
            order. Never changes an optimum; False: the search order of `bnb.solve` alone.
        time_budget: wall time [s] per agent-step of the real-time contract (SPEC §6): the hard
            B&B may use half of it (at most ``time_limit``); when it ends without a plan the
            previous plan shifted by one step is used if it still satisfies the applied step's
            rows, else the prioritised fallback (`jvo.fallback`) runs until the budget is spent
            and returns the best plan it has. The budget is checked between B&B nodes, so a
            step can overrun it by one node's relaxation; `bench/suite.py` reports overruns.
        fallback_node_limit: B&B node limit of each feasibility check of the fallback.

    Guidance (maps):
        guide: in scenarios with obstacles, the MPC reference follows the shortest path over a
            visibility roadmap of the inflated obstacles (`jvo.guidance.Roadmap`) instead of
            pointing straight at the goal, so agents use the gaps between obstacles and do not
            stall against a wall between them and their goal. False: the goal (the paper).
        guide_lookahead: distance [m] along the path of the reference point (the goal itself
            once it is closer or in sight).
        stop_point: add the first step's stop-point rows per polygon (`jvo.problem.stop_gain`):
            the braking path from x_1 must clear the polygon too, so the first step's polygon
            rows stay satisfiable at the next step. False: positions only (the paper).
        soft_node_limit, soft_weight: node limit and slack weight [cost per m/s] of the pure-VO
            baseline's soft problem (`jvo.baselines.VOPlanner`); not used by `jvo.Planner`.
    """

    horizon: int = 20
    tau: float = 0.05
    Q: np.ndarray = (10.0, 10.0, 0.1, 0.1)
    QN: np.ndarray = (10.0, 10.0, 0.0, 0.0)
    R: np.ndarray = (0.1, 0.1)
    v_max: float = 10.0
    u_max: float = 10.0
    W: np.ndarray = (1e-4, 1e-4, 1e-2, 1e-2)
    P: np.ndarray = (1e-6, 1e-6, 1e-6, 1e-6)
    delta: float = 0.1
    epsilon: float = 0.01
    risk_allocation: str = "neighbour"
    tightening_steps: int | None = None
    neighbours: str = "ttc"
    sensing_radius: float = 1.0
    k_nearest: int = 6
    ttc_margin: float = 0.3
    near_radius: float = 1.0
    ttc_window: float | None = 2.0
    vo_inflation: float = 0.1
    vo_horizon: float | None = None
    big_m: float = 1e4
    node_limit: int = 5000
    feasibility_node_limit: int | None = None
    branch_by_step: bool = True
    soft_node_limit: int = 50
    time_limit: float = 1.0
    soft_weight: float = 1e3
    time_budget: float = 0.02
    guide: bool = True
    guide_lookahead: float = 3.0
    stop_point: bool = True
    fallback_node_limit: int = 200
    model: LinearModel | None = None

    def __post_init__(self):
        if int(self.horizon) != self.horizon or self.horizon < 1:
            raise ParamsError(f"horizon must be an integer >= 1, got {self.horizon!r}.")
        object.__setattr__(self, "horizon", int(self.horizon))
        for name in ("tau", "v_max", "u_max", "big_m", "time_limit", "soft_weight", "time_budget"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ParamsError(f"{name} must be a positive finite number, got {value!r}.")
        for name in ("delta", "epsilon"):
            value = getattr(self, name)
            if not 0.0 < value < 0.5:
                raise ParamsError(f"{name} must lie in (0, 0.5), got {value!r}.")
        model = self.model if self.model is not None else double_integrator(self.tau)
        if not isinstance(model, LinearModel):
            raise ParamsError(f"model must be a jvo.models.LinearModel, got {type(model).__name__}.")
        object.__setattr__(self, "model", model)
        nx, nu = model.nx, model.nu
        for name, n in (("Q", nx), ("QN", nx), ("R", nu), ("W", nx), ("P", nx)):
            object.__setattr__(self, name, _matrix(name, getattr(self, name), n))
        if np.linalg.eigvalsh(self.R).min() <= 0:
            raise ParamsError(f"R must be positive definite (the QP needs it), got {self.R}.")
        if self.neighbours not in NEIGHBOUR_RULES:
            raise ParamsError(f"neighbours must be one of {NEIGHBOUR_RULES}, got {self.neighbours!r}.")
        if self.risk_allocation not in ("paper", "neighbour"):
            raise ParamsError(
                f"risk_allocation must be 'paper' or 'neighbour', got {self.risk_allocation!r}."
            )
        for name in ("sensing_radius", "ttc_margin", "near_radius", "vo_inflation"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ParamsError(f"{name} must be a finite number >= 0 m, got {value!r}.")
        if int(self.k_nearest) != self.k_nearest or self.k_nearest < 1:
            raise ParamsError(f"k_nearest must be an integer >= 1, got {self.k_nearest!r}.")
        if self.ttc_window is not None and not (np.isfinite(self.ttc_window) and self.ttc_window > 0):
            raise ParamsError(f"ttc_window must be None or > 0 s, got {self.ttc_window!r}.")
        if self.vo_horizon is not None and not (np.isfinite(self.vo_horizon) and self.vo_horizon > 0):
            raise ParamsError(f"vo_horizon must be None or > 0 s, got {self.vo_horizon!r}.")
        if self.tightening_steps is not None and not (
            int(self.tightening_steps) == self.tightening_steps and self.tightening_steps >= 1
        ):
            raise ParamsError(
                f"tightening_steps must be None or an integer >= 1, got {self.tightening_steps!r}."
            )
        if self.feasibility_node_limit is not None and (
            int(self.feasibility_node_limit) != self.feasibility_node_limit
            or self.feasibility_node_limit < 1
        ):
            raise ParamsError("feasibility_node_limit must be None or an integer >= 1, got "
                              f"{self.feasibility_node_limit!r}.")
        if not isinstance(self.guide, bool | np.bool_):
            raise ParamsError(f"guide must be True or False, got {self.guide!r}.")
        if not (np.isfinite(self.guide_lookahead) and self.guide_lookahead > 0):
            raise ParamsError(f"guide_lookahead must be a positive number of metres, got "
                              f"{self.guide_lookahead!r}.")
        if not isinstance(self.branch_by_step, bool | np.bool_):
            raise ParamsError(f"branch_by_step must be True or False, got {self.branch_by_step!r}.")
        for name in ("node_limit", "soft_node_limit", "fallback_node_limit"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ParamsError(f"{name} must be an integer >= 1, got {value!r}.")
            object.__setattr__(self, name, int(value))

    @classmethod
    def paper(cls, **overrides) -> Params:
        """The paper's literal formulation (SPEC §3–4 without deviations), with keyword overrides."""
        literal = dict(
            neighbours="all", vo_inflation=0.0, vo_horizon=None, risk_allocation="paper",
            tightening_steps=None,
        )
        literal.update(overrides)
        return cls(**literal)

    def replace(self, **changes) -> Params:
        """A copy with some fields changed (validated again)."""
        if "tau" in changes and "model" not in changes:
            changes["model"] = None
        return dataclasses.replace(self, **changes)

    @property
    def filter_window(self) -> float:
        """The look-ahead [s] of the ``"ttc"`` neighbour filter (see ``ttc_window``)."""
        if self.ttc_window is not None:
            return float(self.ttc_window)
        return self.horizon * self.tau + (self.vo_horizon or 0.0)

    @property
    def n_sides(self) -> int:
        """Rows per VO disjunction: 2 (the cone's sides), 3 with a truncated VO."""
        return 2 if self.vo_horizon is None else 3

    def to_dict(self) -> dict:
        """JSON-able summary of the parameters (matrices as nested lists)."""
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                value = value.tolist()
            elif isinstance(value, LinearModel):
                value = {k: getattr(value, k).tolist() for k in ("A", "B", "Lp", "Lv")}
            out[f.name] = value
        return out
