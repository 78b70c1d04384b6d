"""Planner parameters: the paper's Appendix values (SPEC §7) and the formulation options.

`Params()` is the project's default formulation; `Params.paper()` the paper's literal one
(all other agents as neighbours, no disc inflation, no VO truncation, ``δ_i / (2|B_i|)``).
See the README ("Making the 20-agent swap safe") for why the defaults differ and by how much.
"""

from __future__ import annotations

import dataclasses
import functools
import statistics
from collections.abc import Mapping

import numpy as np

from ._errors import ParamsError
from ._fields import hashable, matrix, parse_matrix_text, parse_text, scalar, scalar_fields
from ._options import FEEDBACKS as FEEDBACKS
from ._options import GROUPS as GROUPS
from ._options import NEIGHBOUR_RULES as NEIGHBOUR_RULES
from ._options import REMOVED_FIELDS as REMOVED_FIELDS
from ._options import RULES
from ._options import Neighbours as Neighbours
from ._options import SolverOptions as SolverOptions
from .models import LinearModel, double_integrator
from .prediction import lqr_gain

__all__ = ["GROUPS", "REMOVED_FIELDS", "Neighbours", "Params", "SolverOptions", "check_field_name"]


def check_field_name(name: str) -> tuple[str, str | None]:
    """``name`` (a `Params` field or a dotted group field, ``"solver.time_budget"``) as
    (field, group field or None); `ParamsError` for an unknown name, and a removed or moved
    field gets its own note."""
    if name in REMOVED_FIELDS:
        raise ParamsError(f"jvo.Params.{name} was {REMOVED_FIELDS[name]}.")
    names = [f.name for f in dataclasses.fields(Params) if f.name != "model"]
    field, dot, sub = name.partition(".")
    if field not in names or (dot and field not in GROUPS):
        raise ParamsError(f"unknown Params field {name!r}; the fields are: {', '.join(names)}.")
    if dot:
        subs = [f.name for f in dataclasses.fields(GROUPS[field])]
        if sub not in subs:
            raise ParamsError(
                f"unknown Params field {name!r}; the fields of {field} are: "
                f"{', '.join(f'{field}.{s}' for s in subs)}."
            )
    return field, sub or None


def _updated(group, prefix: str, changes):
    """Group ``group`` with the fields of mapping ``changes`` replaced (each name checked)."""
    for name in changes:
        check_field_name(f"{prefix}.{name}")
    return dataclasses.replace(group, **changes)


def _group_value(name: str, value, current):
    """Field ``name`` of `Params` given as ``value``: a group instance as it is; a mapping of
    its fields (a TOML table) updates ``current``; for ``neighbours``, a rule string too."""
    cls = GROUPS[name]
    if name == "neighbours" and isinstance(value, str):
        value = {"rule": value}
    if isinstance(value, Mapping):
        return _updated(current, name, value)
    if not isinstance(value, cls):
        extra = ", a rule string" if name == "neighbours" else ""
        raise ParamsError(
            f"{name} must be a jvo.{cls.__name__}{extra} or a table of its fields, got {value!r}."
        )
    return value


@dataclasses.dataclass(frozen=True, eq=False)
class Params:
    """Everything the planner needs besides the scenario.

    **Model and cost** (SPEC §1–2, §7):

    - `horizon`: N, prediction steps (>= 1).
    - `tau`: sampling time [s].
    - `Q`, `QN`: (4, 4) stage and terminal state weights.
    - `R`: (2, 2) input weight.
    - `v_max`: velocity bound [m/s] per axis on predicted means.
    - `u_max`: input bound [m/s²] per axis.
    - `W`: (4, 4) process-noise covariance per step.
    - `P`: (4, 4) observation / initial-belief covariance.
    - `model`: the agents' `LinearModel` (default: double integrator with ``tau``).

    **Risk** (SPEC §4):

    - `delta`: per-agent per-step VO risk bound δ_i in (0, 0.5).
    - `epsilon`: per-agent per-step obstacle risk bound ε_i in (0, 0.5).
    - `risk_allocation`: ``"paper"`` (δ_i / 2|B_i|) or ``"neighbour"`` (δ_i / |B_i|); see `jvo.risk`.

    **Neighbour set B_i** (SPEC §3):

    - `neighbours`: the filter (`Neighbours`: rule ``"all"``, ``"radius"``, ``"knn"`` or
      ``"ttc"``, the default, with its radius, k, margin and window). A rule string or a
      mapping of its fields is accepted too: ``Params(neighbours="knn")`` is
      ``Params(neighbours=Neighbours(rule="knn"))``, and in `replace` (as in a scenario's
      ``[planner.neighbours]`` table) a string or mapping changes only the fields it names.
    - `vo_inflation`: added to ``r_i + r_j`` in the VO discs [m], to cover motion between samples.
    - `vo_horizon`: time-truncated VO [s]: a third half-plane ``p̂·(v_i − v_j) ≥ −(d − r)/T`` per
      disjunction ("no collision within T at constant velocity"). None: the paper's cone.
    - `responsibility`: the share ρ of each avoidance agent i takes: the cone's apex is
      ``v_i + ρ (v_j − v_i)`` (the generalised reciprocal VO of van den Berg et al. 2008,
      with ``v_i``, ``v_j`` the observed velocities). 1: the paper's VO (j keeps its
      velocity, i avoids alone); 0.5 (default): the reciprocal VO (each leaves half of
      the cone, and two agents that both do so leave it together; in the suite's jams it
      cut the least-penetration steps about eightfold, see docs/formulations.md). Below 1
      the chance guarantee is ``Pr(v_i in RVO_ij) <= δ`` per row, and avoiding the
      collision assumes that the neighbour takes its share.

    **Prediction** (`jvo.prediction`):

    - `feedback`: None (the paper): the plan's inputs are applied open loop and the predicted
      covariance ``Σ_{k+1} = A Σ_k Aᵀ + W`` grows like ``k³`` in position for the double
      integrator (σ_p = 0.25 m at k = 20 with the default W), so the far steps' back-offs
      (0.79–0.82 m for a polygon edge at ε = 0.01) close corridors of about 2 m.
      ``"lqr"``: the plan is the nominal input sequence ``v`` of the policy ``u_0 = v_0``,
      ``u_k = v_k + K (x_k − x̄_k)`` (k ≥ 1, x̄ the mean path, K = `lqr_gain` of
      (A, B, Q, R)); then ``Σ_{k+1} = (A + BK) Σ_k (A + BK)ᵀ + W`` stays bounded
      (σ_p = 0.054 m at k = 20) and every VO and polygon row is tightened with it. The
      policy's input is random, so the input box becomes a chance constraint: per step
      ``k ≥ 1`` and axis a, ``|v_{k,a}| ≤ u_max − Φ⁻¹(1 − η/(2 nu)) sqrt((K Σ_k Kᵀ)_aa)``
      (``feedback_input_backoff``), which gives ``Pr(|u_k|_∞ > u_max) ≤ η`` (Boole over
      the 2·nu one-sided bounds; η = ``input_risk``); ``v_0`` keeps the full box. A box
      that this would empty raises `ParamsError` (never capped: a cap would void the
      input guarantee). What holds: each plan's chance constraints (per step, SPEC §4)
      for the policy rolled out over the horizon, unsaturated, whose input stays in the
      box with probability ≥ 1 − η per step; `jvo.rollouts` rolls out that policy. The
      closed loop applies ``v_0`` and replans every step (the replanning is the
      feedback); as for the paper's propagation, nothing is claimed about the closed
      loop beyond each plan's promise.
    - `input_risk`: η, the per-step probability that the feedback policy's input leaves the
      box (used only with ``feedback``).

    **Solver**:

    - `solver`: B&B limits and the real-time budget (`SolverOptions`: ``node_limit``,
      ``time_limit``, ``time_budget``, ``settle_share``, ``branch_by_step``, ``fallback_node_limit``, and the
      pure-VO baseline's ``soft_node_limit``, ``soft_weight``); a mapping of its fields is
      accepted as for ``neighbours``.

    **Guidance** (maps):

    - `guide`: in scenarios with obstacles, the MPC reference follows the shortest path over a
      visibility roadmap of the inflated obstacles (`jvo.guidance.Roadmap`) instead of
      pointing straight at the goal, so agents use the gaps between obstacles and do not
      stall against a wall between them and their goal. False: the goal (the paper).
    - `guide_lookahead`: distance [m] along the path of the reference point (the goal itself
      once it is closer or in sight).
    - `stop_point`: add the first step's stop-point rows per polygon (`jvo.problem.stop_gain`):
      the braking path from x_1 must clear the polygon too, so the first step's polygon
      rows stay satisfiable at the next step. False: positions only (the paper).

    Fields of earlier versions (`REMOVED_FIELDS`: ``time_budget`` is now ``solver.time_budget``)
    are refused with a note that says what replaced them.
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
    neighbours: Neighbours = Neighbours()
    vo_inflation: float = 0.1
    vo_horizon: float | None = None
    responsibility: float = 0.5
    feedback: str | None = None
    input_risk: float = 0.01
    solver: SolverOptions = SolverOptions()
    guide: bool = True
    guide_lookahead: float = 3.0
    stop_point: bool = True
    model: LinearModel | None = None

    def __new__(cls, *args, **kwargs):
        # The dataclass __init__ would call a removed field an unexpected keyword: say what replaced it.
        for name in kwargs:
            if name in REMOVED_FIELDS:
                raise ParamsError(f"jvo.Params.{name} was {REMOVED_FIELDS[name]}.")
        return super().__new__(cls)

    def __post_init__(self):
        for name, (kind, optional) in scalar_fields(Params).items():
            object.__setattr__(self, name, scalar(name, getattr(self, name), kind, optional, RULES))
        for name, cls in GROUPS.items():
            object.__setattr__(self, name, _group_value(name, getattr(self, name), cls()))
        model = self.model if self.model is not None else double_integrator(self.tau)
        if not isinstance(model, LinearModel):
            raise ParamsError(f"model must be a jvo.models.LinearModel, got {type(model).__name__}.")
        object.__setattr__(self, "model", model)
        nx, nu = model.nx, model.nu
        for name, n in (("Q", nx), ("QN", nx), ("R", nu), ("W", nx), ("P", nx)):
            object.__setattr__(self, name, matrix(name, getattr(self, name), n))
        if np.linalg.eigvalsh(self.R).min() <= 0:
            raise ParamsError(f"R must be positive definite (the QP needs it), got {self.R}.")
        if self.feedback is not None:
            try:
                K = lqr_gain(model.A, model.B, self.Q, self.R)
            except ValueError as err:
                raise ParamsError(
                    f"feedback={self.feedback!r} needs an LQR gain of (A, B, Q, R): {err}"
                ) from None
            K.setflags(write=False)
            object.__setattr__(self, "_gain", K)
            worst = float(self.feedback_input_backoff.max(initial=0.0))
            if worst >= self.u_max:
                raise ParamsError(
                    f"feedback={self.feedback!r} tightens the input box by up to {worst:.3g} m/s² "
                    f"(input_risk={self.input_risk}), which empties the box |u| ≤ u_max = "
                    f"{self.u_max}; raise u_max or input_risk, lower W, or use feedback=None."
                )

    @classmethod
    def paper(cls, **overrides) -> Params:
        """The paper's literal formulation (SPEC §3–4 without deviations), with keyword overrides."""
        literal = cls(
            neighbours=Neighbours(rule="all"),
            vo_inflation=0.0,
            vo_horizon=None,
            risk_allocation="paper",
            responsibility=1.0,
        )
        return literal.replace(**overrides) if overrides else literal

    @classmethod
    def parse_field(cls, name: str, text: str):
        """The value of field ``name`` written as ``text`` on a command line (``--set NAME=TEXT``).

        Parsed with the field's type: integers (``20``; ``true`` and ``2.5`` are refused), numbers
        (``0.1``, ``1e-3``), booleans (``true``/``false``, ``1``/``0``), strings as given,
        ``none`` for optional fields, and matrices as a JSON list (``[10,10,0.1,0.1]`` for a
        diagonal, ``[[…], […]]`` in full), returned as nested tuples so that the value is
        hashable. Scalars are checked against the field's range; matrices against its shape
        when a `Params` is built. A group's fields have dotted names (``solver.time_budget``,
        ``neighbours.rule``); ``neighbours`` alone takes a rule string (``knn``).

        Raises:
            ParamsError: an unknown field, or a value that is not of its type or range; the
                message names the field and what it accepts.
        """
        field, sub = check_field_name(name)
        if sub is not None:
            return parse_text(name, text, *scalar_fields(GROUPS[field])[sub], RULES)
        if field == "neighbours":
            return parse_text("neighbours.rule", text, str, False, RULES)
        if field in GROUPS:
            fields = ", ".join(f"{field}.{f.name}" for f in dataclasses.fields(GROUPS[field]))
            raise ParamsError(f"{field} is a group of fields: set one of {fields}.")
        typed = scalar_fields(cls).get(name)
        if typed is not None:
            return parse_text(name, text, *typed, RULES)
        return parse_matrix_text(name, text)

    def _key(self) -> tuple:
        """Every field as hashable values (matrices by shape and bytes), cached."""
        key = self.__dict__.get("_cached_key")
        if key is None:
            key = tuple(hashable(getattr(self, f.name)) for f in dataclasses.fields(self))
            object.__setattr__(self, "_cached_key", key)
        return key

    def __eq__(self, other) -> bool:
        if not isinstance(other, Params):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def formulation(self) -> Params:
        """These parameters with the noise covariances ``W``, ``P`` at their defaults: the
        static (jit-compiled) form of the team step, in which the covariances enter as arrays
        (`jvo.problem.QPMatrices`). Two formulations that differ only in noise share it."""
        form = self.__dict__.get("_formulation")  # cached: the team step asks at every call
        if form is None:
            defaults = _default_params()
            if np.array_equal(self.W, defaults.W) and np.array_equal(self.P, defaults.P):
                form = self
            else:
                form = dataclasses.replace(self, W=defaults.W, P=defaults.P)
            object.__setattr__(self, "_formulation", form)
        return form

    def replace(self, **changes) -> Params:
        """A copy with some fields changed (validated again).

        A group (``neighbours``, ``solver``) takes an instance, or a mapping of the fields to
        change (``solver={"time_budget": 0.05}``; for ``neighbours`` a rule string too), and its
        fields can be named dotted, as in scenario files and on the command line:
        ``p.replace(**{"solver.time_budget": 0.05})``; dotted names apply after the group's value.
        """
        direct, dotted = {}, {}
        for name, value in changes.items():
            field, sub = check_field_name(name) if name != "model" else (name, None)
            if sub is None:
                direct[field] = value
            else:
                dotted.setdefault(field, {})[sub] = value
        for name in GROUPS.keys() & (direct.keys() | dotted.keys()):
            group = _group_value(name, direct.get(name, getattr(self, name)), getattr(self, name))
            direct[name] = _updated(group, name, dotted.get(name, {}))
        if "tau" in direct and "model" not in direct:
            direct["model"] = None
        return dataclasses.replace(self, **direct)

    @property
    def filter_window(self) -> float:
        """The look-ahead [s] of the ``"ttc"`` neighbour filter (see `Neighbours` ``window``)."""
        if self.neighbours.window is not None:
            return float(self.neighbours.window)
        return self.horizon * self.tau + (self.vo_horizon or 0.0)

    @property
    def feedback_gain(self) -> np.ndarray | None:
        """(nu, nx) the gain K of ``feedback`` (`jvo.prediction.lqr_gain`), None without feedback."""
        return getattr(self, "_gain", None)

    @property
    def closed_loop(self) -> np.ndarray | None:
        """(nx, nx) ``A + BK`` of ``feedback``, None without feedback."""
        K = self.feedback_gain
        return None if K is None else self.model.A + self.model.B @ K

    @property
    def feedback_input_backoff(self) -> np.ndarray:
        """(N, nu) [m/s²] the input box's tightening per step: 0 at step 0 and without feedback,
        else ``Φ⁻¹(1 − η/(2 nu)) sqrt(diag(K Σ_k Kᵀ))`` for step k ≥ 1 (see ``feedback``)."""
        N, nu = self.horizon, self.model.nu
        out = np.zeros((N, nu))
        K = self.feedback_gain
        if K is not None:
            A, A_cl = self.model.A, self.closed_loop
            S = A @ self.P @ A.T + self.W  # Σ_1
            z = statistics.NormalDist().inv_cdf(1.0 - self.input_risk / (2 * nu))
            for k in range(1, N):
                out[k] = z * np.sqrt(np.clip(np.diag(K @ S @ K.T), 0.0, None))
                S = A_cl @ S @ A_cl.T + self.W
        out.setflags(write=False)
        return out

    @property
    def n_sides(self) -> int:
        """Rows per VO disjunction: 2 (the cone's sides), 3 with a truncated VO."""
        return 2 if self.vo_horizon is None else 3

    def to_dict(self) -> dict:
        """JSON-able summary of the parameters (matrices as nested lists, groups as dicts)."""
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                value = value.tolist()
            elif isinstance(value, LinearModel):
                value = {k: getattr(value, k).tolist() for k in ("A", "B", "Lp", "Lv")}
            elif isinstance(value, tuple(GROUPS.values())):
                value = dataclasses.asdict(value)
            out[f.name] = value
        return out


@functools.cache
def _default_params() -> Params:
    """`Params()`, built once (its W and P are the noise of every formulation)."""
    return Params()
