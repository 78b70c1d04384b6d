"""What the baselines share: preferred velocities, state checks, and plans from velocity commands.

Velocity-command planners (pure VO, ORCA) decide a velocity ``c`` for the coming step. In the
double-integrator plant of `jvo.simulate` that command is realised by the first input

    ``u_0 = (c − v) / tau``                               (``realise="instant"``, the default)

which reaches ``v_1 = c`` in one step up to the plant noise: the agent behaves as the paper's
single integrator ("the control inputs are the command velocities"), whatever acceleration it
takes. ``realise="clipped"`` applies ``clip((c − v)/tau, −u_max, u_max)`` instead, i.e. the same
acceleration-limited double integrator as the MPC planners, in closed loop. Either way
`jvo.Plan.command` holds ``c`` and `jvo.metrics.command_smoothness` reports the smoothness of the
raw commands and of the commands tracked by the acceleration-limited double integrator.
"""

from __future__ import annotations

import numpy as np

from .._errors import ParamsError, ScenarioError
from .._states import check_team_states
from ..params import Params
from ..plans import Plan, PlanStats, PlanStatus
from ..scenarios import Scenario

__all__ = ["REALISATIONS", "SPEEDS", "command_plan", "preferred_velocities"]

REALISATIONS = ("instant", "clipped")
SPEEDS = ("box", "disc")


def check_option(name: str, value, choices) -> None:
    if value not in choices:
        raise ParamsError(f"{name} must be one of {choices}, got {value!r}.")


def no_obstacles(scenario: Scenario, planner: str) -> None:
    """Raise a clear error: this baseline does not avoid static polygons (yet)."""
    if scenario.obstacles:
        raise ScenarioError(
            f"the {planner} baseline ignores static obstacles, but scenario {scenario.name!r} has "
            f"{len(scenario.obstacles)}; use planner 'ours' or 'orca' (RVO2 handles polygons)."
        )


def check_states(states, n: int) -> np.ndarray:
    """(n, 4) float64 finite team states, or a `StateError` saying what was received."""
    return check_team_states(states, n, 4)


def preferred_velocities(positions, goals, v_max: float, tau: float, speed: str = "box"):
    """The velocity each agent would take alone: towards its goal, capped at the speed bound.

    ``v_pref = (g − p) / tau`` (reach the goal within one step when it is that close), scaled
    down, direction kept, to the speed bound: the box ``|v_x|, |v_y| ≤ v_max`` (``speed="box"``,
    the MPC planners' bound) or the disc ``‖v‖ ≤ v_max`` (``speed="disc"``, ORCA's).

    Args:
        positions: (n, 2) float64 [m] current positions.
        goals: (n, 2) float64 [m] goal positions.
        v_max: [m/s] the speed bound.
        tau: [s] the sampling time.
        speed: ``"box"`` or ``"disc"``, the shape of the speed bound.

    Returns:
        (n, 2) float64 [m/s] preferred velocities.
    """
    want = (np.asarray(goals, dtype=np.float64) - np.asarray(positions, dtype=np.float64)) / tau
    if speed == "box":
        size = np.max(np.abs(want), axis=1)
    else:
        size = np.linalg.norm(want, axis=1)
    scale = np.minimum(1.0, v_max / np.maximum(size, 1e-300))
    return want * scale[:, None]


def command_plan(
    params: Params,
    state: np.ndarray,
    command: np.ndarray,
    realise: str,
    *,
    objective: float,
    status: PlanStatus | str,
    stats: PlanStats,
) -> Plan:
    """The `jvo.Plan` of a velocity command.

    ``u[0]`` realises the command (see the module docstring), ``u[1:] = 0``; ``x`` is the
    double-integrator rollout of ``u`` without noise: ``v_k = v_1 = v + tau·u_0`` and
    ``p_k = p + tau (v + v_1)/2 + (k − 1)·tau·v_1`` (the command held at constant velocity).

    Args:
        params: the planner's parameters (horizon, tau, u_max).
        state: (4,) float64 the agent's state [m, m, m/s, m/s].
        command: (2,) float64 [m/s] the velocity command c.
        realise: ``"instant"`` or ``"clipped"`` (module docstring).
        objective: the planner's objective value, stored in the plan.
        status: the plan's status.
        stats: the plan's statistics.

    Returns:
        The plan: ``u`` (N, 2) [m/s²], ``x`` (N, 4) [m, m, m/s, m/s], ``command`` (2,) [m/s].
    """
    N, tau = params.horizon, params.tau
    p, v = state[:2], state[2:4]
    a = (command - v) / tau
    if realise == "clipped":
        a = np.clip(a, -params.u_max, params.u_max)
    u = np.zeros((N, 2))
    u[0] = a
    v1 = v + tau * a
    k = np.arange(1, N + 1)[:, None]
    pos = p + tau * 0.5 * (v + v1) + (k - 1) * tau * v1
    x = np.concatenate([pos, np.broadcast_to(v1, (N, 2))], axis=1)
    return Plan(
        u=u,
        x=x,
        objective=float(objective),
        status=status,
        stats=stats,
        command=np.array(command, dtype=np.float64),
    )
