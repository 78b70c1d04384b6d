"""SPEC §9 metrics of a closed-loop run: continuous-time safety, arrival, smoothness, compute.

Pure numpy functions of arrays, plus `summarize`, which turns a `jvo.simulate.Run` into the
JSON-able dict written as ``metrics.json`` by ``jvo run``, and `format_summary`, its CLI text.

Continuous check: between two samples every agent's centre moves on the straight segment joining
them, all agents over the same interval. Two agents collide when their centres come closer than
``r_i + r_j`` at any instant; an agent hits a convex polygon when the signed distance from its
centre's segment to the polygon (negative inside) falls below ``r_i``.

Besides the DESIGN.md keys, `summarize` reports ``max_first_step_slack`` (the largest slack of
an applied step, SPEC §6 "how close each soft step came"; ``max_slack`` is over all horizon
steps), ``obstacle_clearances`` (per obstacle, the
minimum over agents and continuous time of signed distance − r_i [m]) and ``path_length_m``
(per agent, the length of the sampled path [m]).

Deadlock (`deadlocks`): an agent is stuck over a window of ``window`` seconds when its net speed
(displacement over the window / its length) is below ``speed``, it stays farther than ``far``
from its goal, and its goal distance falls by less than ``progress``; `summarize` reports
``deadlocked_agents``, ``deadlock_time_s`` and ``n_deadlocked`` with the defaults.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np

from ._continuous import (
    PairDistances,
    closest_approach,
    obstacle_clearance,
    pairwise_min_distance,
    segment_polygon_clearance,
)
from ._errors import ScenarioError, StateError

__all__ = [
    "GOAL_TOLERANCE",
    "SETTLE_WINDOW",
    "Arrival",
    "Deadlocks",
    "PairDistances",
    "arrival",
    "closest_approach",
    "command_inputs",
    "command_smoothness",
    "deadlocks",
    "format_summary",
    "mean_squared_jerk",
    "obstacle_clearance",
    "path_lengths",
    "pairwise_min_distance",
    "path_length_ratio",
    "segment_polygon_clearance",
    "summarize",
    "total_variation",
    "track_commands",
]

logger = logging.getLogger(__name__)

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
        states: (T+1, n, >=2) float64 [m]; goals: (n, 2) float64 [m]; tau: sampling time [s].
        tol: arrival radius [m].
        window: length of the final averaging window [s] (the whole run if it is shorter).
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
        states: (T+1, n, >=2) float64 [m].
        goals: (n, 2) float64 [m].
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


def mean_squared_jerk(inputs, tau: float) -> float:
    """``mean_{t, i} ||(u_{t+1} - u_t) / tau||²`` [m²/s⁶] over agents and steps; NaN if T < 2.

    Args:
        inputs: (T, n, 2) float64 [m/s²]; tau: sampling time [s].
    """
    du = np.diff(np.asarray(inputs, dtype=np.float64), axis=0) / tau
    return float(np.mean(np.sum(du * du, axis=-1))) if du.size else math.nan


def total_variation(inputs) -> np.ndarray:
    """Per agent ``sum_t ||u_{t+1} - u_t||`` [m/s²]: (T, n, 2) -> (n,)."""
    du = np.diff(np.asarray(inputs, dtype=np.float64), axis=0)
    return np.linalg.norm(du, axis=-1).sum(axis=0)


def path_lengths(states) -> np.ndarray:
    """Per agent: travelled path length [m] of the sampled positions; states (T+1, n, >=2) -> (n,)."""
    pos = np.asarray(states, dtype=np.float64)[..., :2]
    return np.linalg.norm(np.diff(pos, axis=0), axis=-1).sum(axis=0)


def path_length_ratio(states, goals) -> np.ndarray:
    """Per agent: travelled path length over the straight start->goal distance; (n,), NaN if 0."""
    pos = np.asarray(states, dtype=np.float64)[..., :2]
    length = np.linalg.norm(np.diff(pos, axis=0), axis=-1).sum(axis=0)
    straight = np.linalg.norm(np.asarray(goals, dtype=np.float64) - pos[0], axis=-1)
    return np.divide(length, straight, out=np.full_like(length, np.nan), where=straight > 0.0)


def command_inputs(commands, v0, tau: float) -> np.ndarray:
    """The accelerations that realise velocity commands instantly (a single integrator).

    ``a_t = (c_t − c_{t−1}) / tau`` with ``c_{−1} = v0``: the input a double integrator needs to
    hold each command from the step it is given (the "raw commands" of `command_smoothness`).

    Args:
        commands: (T, n, 2) float64 [m/s]; v0: (n, 2) [m/s] initial velocities; tau [s].

    Returns:
        (T, n, 2) [m/s²].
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
        commands: (T, n, 2) float64 [m/s]; v0: (n, 2) [m/s]; tau [s]; u_max [m/s²].

    Returns:
        inputs: (T, n, 2) [m/s²]; velocities: (T+1, n, 2) [m/s].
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
    """
    raw = command_inputs(commands, v0, tau)
    tracked, v = track_commands(commands, v0, tau, u_max)
    lag = np.asarray(commands, dtype=np.float64) - v[1:]
    out = {}
    for name, u in (("raw", raw), ("tracked", tracked)):
        out[name] = {
            "mean_squared_jerk": _num(mean_squared_jerk(u, tau)),
            "total_variation": _num(total_variation(u).mean()) if len(u) else None,
        }
    out["tracked"]["lag_rms"] = _num(np.sqrt(np.mean(np.sum(lag * lag, axis=-1))))
    return out


def _num(x) -> float | None:
    """A finite float, or None (JSON null) for NaN / inf."""
    x = float(x)
    return x if math.isfinite(x) else None


def _check(run, goals: np.ndarray, radii: np.ndarray) -> None:
    states, inputs = np.asarray(run.states), np.asarray(run.inputs)
    if states.ndim != 3 or states.shape[2] != 4 or states.shape[0] < 1:
        raise StateError(f"run.states must have shape (T+1, n, 4), got {states.shape}.")
    n_steps, n = states.shape[0] - 1, states.shape[1]
    if inputs.shape != (n_steps, n, 2):
        raise StateError(
            f"run.inputs must have shape (T, n, 2) = {(n_steps, n, 2)} to match states "
            f"{states.shape}, got {inputs.shape}."
        )
    if goals.shape != (n, 2) or radii.shape != (n,):
        raise ScenarioError(
            f"goals {goals.shape} and radii {radii.shape} must be ({n}, 2) and ({n},) for a run "
            f"of {n} agents; is the scenario the one this run was made from?"
        )
    for name, arr in (("states", states), ("inputs", inputs)):
        if not np.all(np.isfinite(arr)):
            t, i = np.argwhere(~np.isfinite(arr))[0][:2]
            raise StateError(
                f"run.{name} contains NaN or inf (first at step {t}, agent {i}); the run diverged "
                "or was not filled in, so no metric of it means anything."
            )
    if not (np.isfinite(run.tau) and run.tau > 0):
        raise StateError(f"run.tau must be a positive number of seconds, got {run.tau}.")


def _stats_ms(seconds: np.ndarray) -> dict:
    ms = 1e3 * np.asarray(seconds, dtype=np.float64).ravel()
    if ms.size == 0:
        return {"median": None, "p90": None, "max": None}
    return {"median": _num(np.median(ms)), "p90": _num(np.percentile(ms, 90)), "max": _num(ms.max())}


def _count_stats(counts: np.ndarray) -> dict:
    c = np.asarray(counts).ravel()
    if c.size == 0:
        return {"mean": None, "max": None}
    return {"mean": _num(c.mean()), "max": int(c.max())}


def summarize(run, scenario=None, *, u_max: float | None = None) -> dict:
    """Every SPEC §9 metric of a run as a JSON-able dict (floats, ints, bools, lists; NaN -> None).

    Args:
        run: a `jvo.simulate.Run` (states (T+1, n, 4), inputs (T, n, 2), agent-step statistics).
        scenario: the `jvo.Scenario` it ran; None uses ``run.goals``, ``run.radii`` and
            ``run.obstacles``.
        u_max: input bound [m/s²] of `command_smoothness` (runs with velocity commands only);
            None reads it from ``run.info["params"]`` (10 m/s², SPEC §7, if absent).

    Returns:
        A dict with at least the ``metrics.json`` keys of DESIGN.md (``safe``, ``reached``,
        ``success``, ``min_distance``, ``min_obstacle_clearance``, ``mean_squared_jerk``,
        ``soft_steps``, ``solve_time_ms``) and the diagnostics listed in the module docs; for runs
        of velocity-command planners (``run.commands`` set) also ``command_smoothness`` (see
        `command_smoothness`), None otherwise.

    Raises:
        StateError: states or inputs of the wrong shape, or containing NaN / inf.
        ScenarioError: goals, radii or obstacles inconsistent with the run.
    """
    src = run if scenario is None else scenario
    goals = np.asarray(src.goals, dtype=np.float64)
    radii = np.asarray(src.radii, dtype=np.float64)
    obstacles = tuple(src.obstacles)
    _check(run, goals, radii)
    states = np.asarray(run.states, dtype=np.float64)
    inputs = np.asarray(run.inputs, dtype=np.float64)
    tau = float(run.tau)
    n_steps, n = inputs.shape[:2]

    pairs = pairwise_min_distance(states, radii, tau)
    clear = obstacle_clearance(states, radii, obstacles) if obstacles else None
    obstacle_hits = int(np.sum(clear < 0.0)) if clear is not None else 0
    collisions = pairs.collisions + obstacle_hits
    arr = arrival(states, goals, tau)
    stuck = deadlocks(states, goals, tau)
    reached = bool(arr.reached.all())
    soft = np.asarray(run.soft, dtype=bool)
    ratio = path_length_ratio(states, goals)
    metrics = {
        "safe": collisions == 0,
        "reached": reached,
        "success": collisions == 0 and reached,
        "n_agents": int(n),
        "n_steps": int(n_steps),
        "duration_s": float(n_steps * tau),
        "min_distance": _num(pairs.distance),
        "min_distance_pair": list(pairs.pair) if pairs.pair else None,
        "min_distance_time_s": _num(pairs.time),
        "min_gap": _num(pairs.gap),
        "min_obstacle_clearance": _num(clear.min()) if clear is not None else None,
        "obstacle_clearances": [_num(c) for c in clear.min(axis=0)] if clear is not None else None,
        "collisions": int(collisions),
        "agent_collisions": int(pairs.collisions),
        "obstacle_collisions": obstacle_hits,
        "reached_agents": [bool(x) for x in arr.reached],
        "stayed_agents": [bool(x) for x in arr.stayed],
        "time_to_goal_s": [_num(x) for x in arr.time_to_goal],
        "final_goal_error_m": [_num(x) for x in arr.final_error],
        "settle_error_m": [_num(x) for x in arr.settle_error],
        "deadlocked_agents": [bool(x) for x in stuck.deadlocked],
        "deadlock_time_s": [float(x) for x in stuck.time_s],
        "n_deadlocked": int(stuck.deadlocked.sum()),
        "mean_squared_jerk": _num(mean_squared_jerk(inputs, tau)),
        "total_variation": _num(total_variation(inputs).mean()) if n_steps else None,
        "path_length_ratio": _num(np.nanmean(ratio)) if np.isfinite(ratio).any() else None,
        "path_length_m": [_num(x) for x in path_lengths(states)],
        "solve_time_ms": _stats_ms(run.solve_time),
        "nodes": _count_stats(run.nodes),
        "qp_solves": _count_stats(run.qp_solves),
        "soft_steps": int(soft.sum()),
        "soft_fraction": _num(soft.mean()) if soft.size else 0.0,
        "max_slack": _num(np.max(run.max_slack)) if np.size(run.max_slack) else 0.0,
        "max_first_step_slack": (
            _num(np.max(run.first_slack))
            if getattr(run, "first_slack", None) is not None and np.size(run.first_slack)
            else None
        ),
        "overlaps": int(np.sum(run.overlaps)),
        "command_smoothness": None,
    }
    if run.commands is not None:
        if u_max is None:
            u_max = float(run.info.get("params", {}).get("u_max", 10.0))
        metrics["command_smoothness"] = command_smoothness(run.commands, states[0, :, 2:4], tau, u_max)
    if collisions:
        logger.info("run collided: %d contacts, min gap %.4f m", collisions, pairs.gap)
    return metrics


def _fmt(x, spec: str = ".3f", unit: str = "") -> str:
    return "n/a" if x is None else f"{x:{spec}}{unit}"


def format_summary(metrics: dict) -> str:
    """A short multi-line text of a `summarize` dict, for the CLI."""
    m = metrics
    yes = {True: "yes", False: "NO"}
    ttg = [t for t in m["time_to_goal_s"] if t is not None]
    settle = [e for e in m["settle_error_m"] if e is not None]
    st, nodes, qps = m["solve_time_ms"], m["nodes"], m["qp_solves"]
    lines = [
        f"safe: {yes[m['safe']]}   reached: {yes[m['reached']]}   success: {yes[m['success']]}",
        f"agents: {m['n_agents']}   steps: {m['n_steps']} ({m['duration_s']:.2f} s)",
        f"min distance: {_fmt(m['min_distance'], unit=' m')} (gap {_fmt(m['min_gap'], unit=' m')})"
        f"   obstacle clearance: {_fmt(m['min_obstacle_clearance'], unit=' m')}"
        f"   collisions: {m['collisions']}",
        f"time to goal: {len(ttg)}/{m['n_agents']} reached, max "
        f"{_fmt(max(ttg) if ttg else None, '.2f', ' s')}   settle error (last 1 s): mean "
        f"{_fmt(float(np.mean(settle)) if settle else None, unit=' m')}, max "
        f"{_fmt(max(settle) if settle else None, unit=' m')}",
        f"deadlocked: {m.get('n_deadlocked', 'n/a')}/{m['n_agents']} agents (stuck "
        f"{_fmt(max(m['deadlock_time_s'], default=0.0) if 'deadlock_time_s' in m else None, '.2f')}"
        " s at most)",
        f"smoothness: mean sq. jerk {_fmt(m['mean_squared_jerk'], '.3g', ' m^2/s^6')}   total "
        f"variation {_fmt(m['total_variation'], '.3g', ' m/s^2')}   path/straight "
        f"{_fmt(m['path_length_ratio'])}",
        f"solve time per agent-step: median {_fmt(st['median'], '.2f')} ms, p90 "
        f"{_fmt(st['p90'], '.2f')} ms, max {_fmt(st['max'], '.2f')} ms",
        f"B&B nodes: mean {_fmt(nodes['mean'], '.1f')} (max {nodes['max']})   QP solves: mean "
        f"{_fmt(qps['mean'], '.1f')} (max {qps['max']})",
        f"soft steps: {m['soft_steps']} ({_fmt(100 * (m['soft_fraction'] or 0.0), '.2f')} %)   max "
        f"slack {_fmt(m['max_slack'], '.3g')} (first step {_fmt(m.get('max_first_step_slack'), '.3g')})"
        f"   overlaps: {m['overlaps']}",
    ]
    cs = m.get("command_smoothness")
    if cs:
        lines.append(
            f"velocity commands: mean sq. jerk raw {_fmt(cs['raw']['mean_squared_jerk'], '.3g')}, "
            f"through the limited double integrator {_fmt(cs['tracked']['mean_squared_jerk'], '.3g')}"
            f" m^2/s^6 (lag {_fmt(cs['tracked']['lag_rms'], '.3g', ' m/s')} rms)"
        )
    return "\n".join(lines)
