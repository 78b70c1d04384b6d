"""Open-loop Monte-Carlo of plans under ``vmap`` over noise draws: empirical risk per constraint row.

A plan ``U`` of agent ``i`` made from the observed state ``x̂_0`` is rolled out open loop on the
model the planner assumed: ``x_0 ~ N(x̂_0, P)``, ``x_{k+1} = A x_k + B u_k + w_k``, ``w_k ~ N(0, W)``
(SPEC §1). With ``Params.feedback`` the plan holds the nominal inputs ``v`` of the policy
``u_0 = v_0``, ``u_k = v_k + K (x_k − x̄_k)`` (k ≥ 1), and the rollout is that policy's
(unsaturated; `jvo.prediction`), the one its chance constraints are about. Every constraint row
of the plan is a half-plane on one output ``y_{k+1} = L x_{k+1}``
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

from .report import RiskReport as RiskReport
from .report import empirical_risk as empirical_risk
from .report import wilson_interval as wilson_interval
from .rows import POSITION as POSITION
from .rows import VELOCITY as VELOCITY
from .rows import RowBlock as RowBlock
from .rows import team_rows as team_rows
from .sampling import rollout as rollout
from .sampling import rollout_plan as rollout_plan
from .sampling import violation_counts as violation_counts

__all__ = [
    "POSITION",
    "VELOCITY",
    "RiskReport",
    "RowBlock",
    "empirical_risk",
    "rollout",
    "rollout_plan",
    "team_rows",
    "violation_counts",
    "wilson_interval",
]
