"""Size limits of a run: a memory estimate, checked before anything large is allocated.

A closed loop's memory grows with the horizon N (the prediction matrices and every agent
problem's constraint matrix, quadratic in N), with the team size n (the team step's arrays over
each agent's K neighbour slots, `jvo.problem.TeamProblems`, and the planner's warm-start sides
over every pair) and with the control steps T (the recorded run). Too large a request
would end in a JAX out-of-memory error or an XLA abort; `check_run` refuses it first with a
`jvo.ResourceError` that gives the estimate and the limit.

The limit is ``JVO_MEMORY_LIMIT_GB`` from the environment, else `DEFAULT_MEMORY_LIMIT_GB`.
The estimate is an approximation fitted to the peak resident memory of `jvo.simulate`
(within a factor of about 1.5 for N = 100–600 and n = 4–10, every other agent a neighbour):

    bytes ≈ 256 N² + runs · (64 R C + 320 n K N + 8 n² N + 400 n T)

with C = 2N decision variables and R = 4N + |B| N M + N E rows per agent problem (|B|
neighbours, M rows per velocity obstacle, E polygon edge and corner rows per step), K the
neighbour slots of the team step (n in the dense layout; at most n − 1 in the grid's, the
largest |B_i| rounded up to a power of two) and 8 n² N the int64 warm-start sides. The term
320 n K N gives the difference between the peaks of the dense and the grid layout measured by
``bench/scale.py`` (circles of 100 and 250 agents) within a factor of 1.5, an upper bound. The
whole estimate is not an upper bound for large teams: a whole run of the 250-agent circle
(``bench/results/scale/circle250_run.json``) peaked at 1.35 GiB resident (about 0.37 GiB of it
the JAX runtime) against an estimate of 0.43 GiB.
"""

from __future__ import annotations

import math
import os

from ._errors import ResourceError

__all__ = [
    "DEFAULT_MEMORY_LIMIT_GB",
    "MEMORY_LIMIT_ENV",
    "check_run",
    "check_scenario",
    "memory_estimate",
    "memory_limit",
]

MEMORY_LIMIT_ENV = "JVO_MEMORY_LIMIT_GB"
DEFAULT_MEMORY_LIMIT_GB = 4.0
_GIB = 2.0**30


def memory_limit() -> float:
    """The memory limit [bytes]: ``JVO_MEMORY_LIMIT_GB`` GiB, else `DEFAULT_MEMORY_LIMIT_GB`.

    Raises:
        ResourceError: the environment variable is not a positive number.
    """
    text = os.environ.get(MEMORY_LIMIT_ENV)
    if text is None or not text.strip():
        return DEFAULT_MEMORY_LIMIT_GB * _GIB
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ResourceError(f"{MEMORY_LIMIT_ENV} must be a positive number of GiB, got {text!r}.")
    return value * _GIB


def memory_estimate(
    n_agents: int,
    horizon: int,
    steps: int = 1,
    *,
    n_neighbours: int | None = None,
    n_sides: int = 2,
    obstacle_rows: int = 0,
    runs: int = 1,
    slots: int | None = None,
) -> float:
    """Estimated peak memory [bytes] of ``runs`` closed loops run together (module docstring).

    Args:
        n_agents: n, the team size.
        horizon: N, the prediction steps.
        steps: T, the control steps per run.
        n_neighbours: |B| (default n − 1, the worst case of every neighbour rule).
        n_sides: M, rows per velocity obstacle (2, or 3 when truncated).
        obstacle_rows: E, polygon rows per prediction step (edges and corners of every polygon).
        runs: closed loops held in memory at once (a lockstep batch).
        slots: K, neighbour slots per agent of the team step (default n, the dense layout).
    """
    n, N, T = float(n_agents), float(horizon), float(steps)
    K = n if slots is None else float(slots)
    nb = n - 1.0 if n_neighbours is None else float(n_neighbours)
    rows = 4.0 * N + nb * N * n_sides + N * obstacle_rows
    cols = 2.0 * N
    per_run = 64.0 * rows * cols + 320.0 * n * K * N + 8.0 * n * n * N + 400.0 * n * T
    return 256.0 * N * N + float(runs) * per_run


def check_run(
    n_agents: int,
    horizon: int,
    steps: int = 1,
    *,
    tau: float | None = None,
    n_neighbours: int | None = None,
    n_sides: int = 2,
    obstacle_rows: int = 0,
    runs: int = 1,
    slots: int | None = None,
) -> float:
    """Refuse a run whose `memory_estimate` exceeds `memory_limit`; return the estimate [bytes].

    Args:
        n_agents: n, the team size.
        horizon: N, the prediction steps.
        steps: T, the control steps per run.
        tau: [s] the sampling time; when given, the message gives the simulated duration.
        n_neighbours: |B|, as for `memory_estimate`.
        n_sides: M, as for `memory_estimate`.
        obstacle_rows: E, as for `memory_estimate`.
        runs: closed loops held in memory at once.
        slots: K, as for `memory_estimate`.

    Raises:
        ResourceError: naming the team size, horizon and steps, the estimate and the limit.
    """
    need = memory_estimate(
        n_agents,
        horizon,
        steps,
        n_neighbours=n_neighbours,
        n_sides=n_sides,
        obstacle_rows=obstacle_rows,
        runs=runs,
        slots=slots,
    )
    limit = memory_limit()
    if need > limit:
        duration = "" if tau is None else f" (duration {steps * tau:.6g} s at tau = {tau:g} s)"
        batch = f" x {runs} runs at once" if runs > 1 else ""
        raise ResourceError(
            f"a run of {n_agents} agents with horizon N = {horizon} and {steps:.6g} control "
            f"steps{duration}{batch} needs about {need / _GIB:.3g} GiB (estimate), above the limit "
            f"of {limit / _GIB:.3g} GiB: lower the horizon, the agents or the duration, or raise "
            f"{MEMORY_LIMIT_ENV}."
        )
    return need


def check_scenario(scenario, params, steps: int, runs: int = 1) -> float:
    """`check_run` for ``scenario`` (a `jvo.Scenario`) planned with ``params`` (a `jvo.Params`).

    The neighbour count is the worst case of the rule (``neighbours.k`` for ``"knn"``, else every
    other agent), and so are the slots of the team step's layout (`jvo.problem.default_capacity`:
    n for the dense layout, else the neighbour count); each polygon of m vertices adds 2m rows
    per step (edges and corners).

    Args:
        scenario: the `jvo.Scenario`.
        params: the `jvo.Params` it is planned with.
        steps: T, the control steps per run.
        runs: closed loops held in memory at once.

    Returns:
        The estimate [bytes].

    Raises:
        ResourceError: the estimate exceeds `memory_limit` (`check_run`).
    """
    from .problem import default_capacity

    n = scenario.n_agents
    nb = min(params.neighbours.k, n - 1) if params.neighbours.rule == "knn" else n - 1
    slots = n if default_capacity(n, params) is None else max(nb, 1)
    rows = sum(2 * len(poly) for poly in scenario.obstacles)
    return check_run(
        n,
        params.horizon,
        steps,
        tau=params.tau,
        n_neighbours=nb,
        n_sides=params.n_sides,
        obstacle_rows=rows,
        runs=runs,
        slots=slots,
    )
