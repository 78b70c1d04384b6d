"""Smoothness of the inputs (SPEC §9): mean squared jerk, total variation, velocity commands.

Velocity-command planners are measured twice: on the accelerations that realise each command
instantly (`command_inputs`) and on the inputs of the acceleration-limited double integrator that
tracks them (`track_commands`); `command_smoothness` reports both.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "command_inputs",
    "command_smoothness",
    "mean_squared_jerk",
    "total_variation",
    "track_commands",
]


def mean_squared_jerk(inputs, tau: float) -> float:
    """``mean_{t, i} ||(u_{t+1} - u_t) / tau||²`` [m²/s⁶] over agents and steps; NaN if T < 2.

    Args:
        inputs: (T, n, 2) float64 [m/s²] applied inputs.
        tau: sampling time [s].
    """
    du = np.diff(np.asarray(inputs, dtype=np.float64), axis=0) / tau
    return float(np.mean(np.sum(du * du, axis=-1))) if du.size else math.nan


def total_variation(inputs) -> np.ndarray:
    """Per agent ``sum_t ||u_{t+1} - u_t||``.

    Args:
        inputs: (T, n, 2) float64 [m/s²] applied inputs.

    Returns:
        (n,) float64 [m/s²] total variations.
    """
    du = np.diff(np.asarray(inputs, dtype=np.float64), axis=0)
    return np.linalg.norm(du, axis=-1).sum(axis=0)


def command_inputs(commands, v0, tau: float) -> np.ndarray:
    """The accelerations that realise velocity commands instantly (a single integrator).

    ``a_t = (c_t − c_{t−1}) / tau`` with ``c_{−1} = v0``: the input a double integrator needs to
    hold each command from the step it is given (the "raw commands" of `command_smoothness`).

    Args:
        commands: (T, n, 2) float64 [m/s] velocity commands.
        v0: (n, 2) float64 [m/s] initial velocities.
        tau: sampling time [s].

    Returns:
        (T, n, 2) float64 [m/s²] accelerations.
    """
    c = np.asarray(commands, dtype=np.float64)
    prev = np.concatenate([np.asarray(v0, dtype=np.float64)[None], c[:-1]])
    return (c - prev) / tau


def track_commands(commands, v0, tau: float, u_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity commands through the acceleration-limited double integrator (open loop, no noise).

    ``u_t = clip((c_t − v_t)/tau, −u_max, u_max)`` per axis, ``v_{t+1} = v_t + tau·u_t`` from
    ``v_0 = v0``: the same input bound as the MPC planners' (SPEC §7), so that the smoothness of a
    velocity-command planner is measured on inputs a double-integrator agent could apply.

    Args:
        commands: (T, n, 2) float64 [m/s] velocity commands.
        v0: (n, 2) float64 [m/s] initial velocities.
        tau: sampling time [s].
        u_max: [m/s²] input bound per axis.

    Returns:
        inputs: (T, n, 2) float64 [m/s²] the tracking inputs.
        velocities: (T+1, n, 2) float64 [m/s] the velocities, ``v0`` first.
    """
    c = np.asarray(commands, dtype=np.float64)
    v = np.empty((c.shape[0] + 1,) + c.shape[1:])
    v[0] = v0
    u = np.empty_like(c)
    for t in range(c.shape[0]):
        u[t] = np.clip((c[t] - v[t]) / tau, -u_max, u_max)
        v[t + 1] = v[t] + tau * u[t]
    return u, v


def command_smoothness(commands, v0, tau: float, u_max: float) -> dict:
    """SPEC §9 smoothness of velocity commands, raw and through the limited double integrator.

    ``raw``: of `command_inputs` (the velocity applied instantly, whatever acceleration it takes);
    ``tracked``: of the inputs of `track_commands` (``|u| ≤ u_max``), plus the RMS lag
    ``lag_rms`` [m/s] of the tracked velocity behind the command. Each has ``mean_squared_jerk``
    [m²/s⁶] and ``total_variation`` [m/s², per agent, mean over agents].

    Args:
        commands: (T, n, 2) float64 [m/s] velocity commands.
        v0: (n, 2) float64 [m/s] initial velocities.
        tau: sampling time [s].
        u_max: [m/s²] input bound per axis.

    Returns:
        ``{"raw": {...}, "tracked": {...}}`` of floats, None where not finite (JSON null).
    """
    raw = command_inputs(commands, v0, tau)
    tracked, v = track_commands(commands, v0, tau, u_max)
    lag = np.asarray(commands, dtype=np.float64) - v[1:]
    out = {}
    for name, u in (("raw", raw), ("tracked", tracked)):
        out[name] = {
            "mean_squared_jerk": finite_or_none(mean_squared_jerk(u, tau)),
            "total_variation": finite_or_none(total_variation(u).mean()) if len(u) else None,
        }
    out["tracked"]["lag_rms"] = finite_or_none(np.sqrt(np.mean(np.sum(lag * lag, axis=-1))))
    return out


def finite_or_none(x) -> float | None:
    """``x`` as a finite float, or None (JSON null) for None, NaN and inf."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None
