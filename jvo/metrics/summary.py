"""`summarize`: every SPEC §9 metric of a run as the JSON-able ``metrics.json`` dict; `format_summary`.

Besides the DESIGN.md keys, `summarize` reports ``max_first_step_slack`` (the largest slack of
an applied step, SPEC §6 "how close each soft step came"; ``max_slack`` is over all horizon
steps), ``obstacle_clearances`` (per obstacle, the minimum over agents and continuous time of
signed distance − r_i [m]), ``path_length_m`` (per agent, the length of the sampled path [m]),
``deadlocked_agents``, ``deadlock_time_s`` and ``n_deadlocked`` (`deadlocks` with its defaults),
and the compute statistics per agent-step (solve time [ms], B&B nodes, QP solves).
"""

from __future__ import annotations

import logging

import numpy as np

from .._errors import ScenarioError, StateError
from .continuous import obstacle_clearance, pairwise_min_distance
from .progress import arrival, deadlocks, path_length_ratio, path_lengths
from .smoothness import command_smoothness, finite_or_none, mean_squared_jerk, total_variation

__all__ = ["format_summary", "summarize"]

logger = logging.getLogger(__name__)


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
    return {
        "median": finite_or_none(np.median(ms)),
        "p90": finite_or_none(np.percentile(ms, 90)),
        "max": finite_or_none(ms.max()),
    }


def _count_stats(counts: np.ndarray) -> dict:
    c = np.asarray(counts).ravel()
    if c.size == 0:
        return {"mean": None, "max": None}
    return {"mean": finite_or_none(c.mean()), "max": int(c.max())}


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
        "min_distance": finite_or_none(pairs.distance),
        "min_distance_pair": list(pairs.pair) if pairs.pair else None,
        "min_distance_time_s": finite_or_none(pairs.time),
        "min_gap": finite_or_none(pairs.gap),
        "min_obstacle_clearance": finite_or_none(clear.min()) if clear is not None else None,
        "obstacle_clearances": [finite_or_none(c) for c in clear.min(axis=0)] if clear is not None else None,
        "collisions": int(collisions),
        "agent_collisions": int(pairs.collisions),
        "obstacle_collisions": obstacle_hits,
        "reached_agents": [bool(x) for x in arr.reached],
        "stayed_agents": [bool(x) for x in arr.stayed],
        "time_to_goal_s": [finite_or_none(x) for x in arr.time_to_goal],
        "final_goal_error_m": [finite_or_none(x) for x in arr.final_error],
        "settle_error_m": [finite_or_none(x) for x in arr.settle_error],
        "deadlocked_agents": [bool(x) for x in stuck.deadlocked],
        "deadlock_time_s": [float(x) for x in stuck.time_s],
        "n_deadlocked": int(stuck.deadlocked.sum()),
        "mean_squared_jerk": finite_or_none(mean_squared_jerk(inputs, tau)),
        "total_variation": finite_or_none(total_variation(inputs).mean()) if n_steps else None,
        "path_length_ratio": finite_or_none(np.nanmean(ratio)) if np.isfinite(ratio).any() else None,
        "path_length_m": [finite_or_none(x) for x in path_lengths(states)],
        "solve_time_ms": _stats_ms(run.solve_time),
        "nodes": _count_stats(run.nodes),
        "qp_solves": _count_stats(run.qp_solves),
        "soft_steps": int(soft.sum()),
        "soft_fraction": finite_or_none(soft.mean()) if soft.size else 0.0,
        "max_slack": finite_or_none(np.max(run.max_slack)) if np.size(run.max_slack) else 0.0,
        "max_first_step_slack": (
            finite_or_none(np.max(run.first_slack))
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
