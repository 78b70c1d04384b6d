"""Shared test helpers for the jvo tests: synthetic `Run` records and small generators."""

from __future__ import annotations

import numpy as np

from jvo.simulate import Run


def make_run(
    positions=None,
    *,
    states=None,
    inputs=None,
    tau: float = 0.05,
    goals=None,
    radii=0.2,
    obstacles=(),
    solve_time=None,
    nodes=None,
    qp_solves=None,
    soft=None,
    max_slack=None,
    overlaps=None,
    commands=None,
    info=None,
) -> Run:
    """A synthetic `Run` from positions (T+1, n, 2) or full states (T+1, n, 4).

    With positions only, velocities are finite differences (the last one repeated) and inputs
    their differences over ``tau``; goals default to the final positions; per agent-step
    statistics default to 1 node, 1 QP solve, 1 ms, no soft steps, status "optimal".
    """
    if states is None:
        pos = np.asarray(positions, dtype=np.float64)
        vel = np.diff(pos, axis=0) / tau
        vel = np.concatenate([vel, vel[-1:]]) if len(vel) else np.zeros_like(pos)
        states = np.concatenate([pos, vel], axis=-1)
    states = np.asarray(states, dtype=np.float64)
    n_steps, n = states.shape[0] - 1, states.shape[1]
    if inputs is None:
        inputs = np.diff(states[..., 2:], axis=0) / tau
    shape = (n_steps, n)
    return Run(
        tau=tau,
        states=states,
        observed=states[:-1].copy(),
        inputs=np.asarray(inputs, dtype=np.float64),
        solve_time=np.full(shape, 1e-3) if solve_time is None else np.asarray(solve_time, float),
        nodes=np.ones(shape, np.int64) if nodes is None else np.asarray(nodes, np.int64),
        qp_solves=np.ones(shape, np.int64) if qp_solves is None else np.asarray(qp_solves, int),
        soft=np.zeros(shape, bool) if soft is None else np.asarray(soft, bool),
        max_slack=np.zeros(shape) if max_slack is None else np.asarray(max_slack, float),
        overlaps=np.zeros(shape, np.int64) if overlaps is None else np.asarray(overlaps, np.int64),
        status=np.full(shape, "optimal"),
        objective=np.zeros(shape),
        goals=states[-1, :, :2].copy() if goals is None else np.asarray(goals, np.float64),
        radii=np.broadcast_to(np.asarray(radii, np.float64), (n,)).copy(),
        obstacles=tuple(np.asarray(p, np.float64) for p in obstacles),
        commands=None if commands is None else np.asarray(commands, np.float64),
        info={"scenario": "synthetic"} if info is None else dict(info),
    )


def swap_run(n: int = 4, steps: int = 40, radius: float = 2.0, tau: float = 0.05, **kw) -> Run:
    """Agents on a circle moving straight to the antipodal point at equal speeds.

    They all meet (collide) at the centre halfway. Keyword arguments go to `make_run`.
    """
    ang = 2 * np.pi * np.arange(n) / n
    starts = radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    s = np.linspace(0.0, 1.0, steps + 1)[:, None, None]
    pos = starts + s * (-2.0 * starts)
    return make_run(pos, tau=tau, goals=-starts, **kw)
