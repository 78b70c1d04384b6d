"""Progress towards the goals on the sampled states: arrival, deadlocks, path lengths (SPEC §9).

Deadlock (`deadlocks`): an agent is stuck over a window of ``window`` seconds when its net speed
(displacement over the window / its length) is below ``speed``, it stays farther than ``far``
from its goal, and its goal distance falls by less than ``progress``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = [
    "GOAL_TOLERANCE",
    "SETTLE_WINDOW",
    "Arrival",
    "Deadlocks",
    "arrival",
    "deadlocks",
    "path_length_ratio",
    "path_lengths",
]

GOAL_TOLERANCE = 0.1  # [m] "came within 0.1 m of its goal" (SPEC §9)
SETTLE_WINDOW = 1.0  # [s] the last-second goal error of SPEC §3 ("hovering")


@dataclasses.dataclass(frozen=True)
class Arrival:
    """Per-agent arrival diagnostics (on the sampled states).

    Attributes:
        reached: (n,) bool, came within the tolerance of its goal at some sample.
        time_to_goal: (n,) float64 [s], first such time; NaN if never.
        stayed: (n,) bool, within the tolerance at every sample from its first arrival to the end.
        final_error: (n,) float64 [m] distance to the goal at the last sample.
        settle_error: (n,) float64 [m] mean distance to the goal over the last `SETTLE_WINDOW`.
    """

    reached: np.ndarray
    time_to_goal: np.ndarray
    stayed: np.ndarray
    final_error: np.ndarray
    settle_error: np.ndarray


def arrival(states, goals, tau: float, tol: float = GOAL_TOLERANCE, window: float = SETTLE_WINDOW) -> Arrival:
    """Arrival of each agent at its goal.

    Args:
        states: (T+1, n, >=2) float64 sampled states, positions first [m, m, ...].
        goals: (n, 2) float64 [m] goal positions.
        tau: sampling time [s].
        tol: arrival radius [m].
        window: length of the final averaging window [s] (the whole run if it is shorter).

    Returns:
        The `Arrival` diagnostics.
    """
    states = np.asarray(states, dtype=np.float64)
    err = np.linalg.norm(states[..., :2] - np.asarray(goals, dtype=np.float64), axis=-1)  # (T+1, n)
    inside = err <= tol
    reached = inside.any(axis=0)
    first = np.argmax(inside, axis=0)
    times = tau * np.arange(err.shape[0])
    after = np.arange(err.shape[0])[:, None] >= first[None]
    stayed = reached & np.all(inside | ~after, axis=0)
    last = times >= times[-1] - window - 1e-9 * max(tau, 1.0)
    return Arrival(
        reached=reached,
        time_to_goal=np.where(reached, times[first], np.nan),
        stayed=stayed,
        final_error=err[-1],
        settle_error=err[last].mean(axis=0),
    )


@dataclasses.dataclass(frozen=True)
class Deadlocks:
    """Per-agent deadlock diagnostics (see `deadlocks`).

    Attributes:
        deadlocked: (n,) bool, stuck over at least one window of the run.
        time_s: (n,) float64 [s], total time covered by the agent's stuck windows (their union).
        first_time_s: (n,) float64 [s], start of its first stuck window; NaN if never stuck.
    """

    deadlocked: np.ndarray
    time_s: np.ndarray
    first_time_s: np.ndarray


def deadlocks(
    states,
    goals,
    tau: float,
    *,
    window: float = 1.0,
    speed: float = 0.1,
    far: float = 0.5,
    progress: float = 0.1,
) -> Deadlocks:
    """Agents stuck away from their goals: slow, far, and not getting closer, over a window.

    The window ``[t, t + w·tau]`` (``w = max(1, round(window / tau))`` steps, every start ``t``
    of the run) is *stuck* for agent ``i`` when all three hold:

    - net speed ``||p_{t+w} - p_t|| / (w·tau) < speed`` — the displacement over the window, not
      the sampled path length: the SPEC §7 position noise alone (0.01 m per step and axis) gives a
      parked agent a sampled-path speed near 0.25 m/s at ``tau`` = 0.05 s, while its net
      displacement over a second stays a few centimetres;
    - ``min_{s in [t, t+w]} ||p_s - g|| > far`` — an agent parked at its goal is never stuck;
    - ``||p_t - g|| - ||p_{t+w} - g|| < progress`` — creeping towards the goal is not stuck.

    A run shorter than one window has no window, so no deadlock.

    Args:
        states: (T+1, n, >=2) float64 sampled states, positions first [m, m, ...].
        goals: (n, 2) float64 [m] goal positions.
        tau: sampling time [s].
        window: the window length above [s].
        speed: the net-speed threshold above [m/s].
        far: the goal-distance threshold above [m].
        progress: the progress threshold above [m].

    Returns:
        A `Deadlocks`; ``time_s`` counts each step covered by some stuck window once.
    """
    pos = np.asarray(states, dtype=np.float64)[..., :2]
    dist = np.linalg.norm(pos - np.asarray(goals, dtype=np.float64), axis=-1)  # shape: (T+1, n)
    n_steps, n = pos.shape[0] - 1, pos.shape[1]
    w = max(1, round(window / tau))
    if n_steps < w:
        return Deadlocks(np.zeros(n, bool), np.zeros(n), np.full(n, np.nan))
    net = np.linalg.norm(pos[w:] - pos[:-w], axis=-1) / (w * tau)  # shape: (K, n), K = T+1-w
    nearest = np.lib.stride_tricks.sliding_window_view(dist, w + 1, axis=0).min(axis=-1)
    stuck = (net < speed) & (nearest > far) & (dist[:-w] - dist[w:] < progress)  # shape: (K, n)
    # step s (the interval [s, s+1]) is covered when a stuck window starts in [s - w + 1, s]
    starts = np.concatenate([np.zeros((1, n), np.int64), np.cumsum(stuck, axis=0)])  # (K+1, n)
    s = np.arange(n_steps)
    hi = np.minimum(s, stuck.shape[0] - 1) + 1
    lo = np.maximum(s - w + 1, 0)
    covered = starts[hi] - starts[lo] > 0  # shape: (T, n)
    any_stuck = stuck.any(axis=0)
    return Deadlocks(
        deadlocked=any_stuck,
        time_s=tau * covered.sum(axis=0),
        first_time_s=np.where(any_stuck, tau * np.argmax(stuck, axis=0), np.nan),
    )


def path_lengths(states) -> np.ndarray:
    """Per agent: travelled path length of the sampled positions.

    Args:
        states: (T+1, n, >=2) float64 sampled states, positions first [m, m, ...].

    Returns:
        (n,) float64 [m] path lengths.
    """
    pos = np.asarray(states, dtype=np.float64)[..., :2]
    return np.linalg.norm(np.diff(pos, axis=0), axis=-1).sum(axis=0)


def path_length_ratio(states, goals) -> np.ndarray:
    """Per agent: travelled path length over the straight start->goal distance.

    Args:
        states: (T+1, n, >=2) float64 sampled states, positions first [m, m, ...].
        goals: (n, 2) float64 [m] goal positions.

    Returns:
        (n,) float64 ratios (dimensionless); NaN where the start is the goal.
    """
    pos = np.asarray(states, dtype=np.float64)[..., :2]
    length = np.linalg.norm(np.diff(pos, axis=0), axis=-1).sum(axis=0)
    straight = np.linalg.norm(np.asarray(goals, dtype=np.float64) - pos[0], axis=-1)
    return np.divide(length, straight, out=np.full_like(length, np.nan), where=straight > 0.0)
