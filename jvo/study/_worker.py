"""One task of a study: a lockstep batch of runs of one configuration → one result row per run."""

from __future__ import annotations

import json
import math
import os

import numpy as np

from ..metrics.smoothness import finite_or_none
from ..plans import PlanStatus

__all__ = ["COLUMNS", "TIMING_COLUMNS", "run_task", "run_row"]

TIMING_COLUMNS = ("solve_ms_median", "solve_ms_p90", "solve_ms_max", "solve_ms_mean", "wall_s")
"""Wall-clock measurements: the only columns that differ between repeats of the same run."""

COLUMNS = (
    "run_id",
    "config_id",
    "study_config_id",
    "scenario",
    "planner",
    "noise",
    "params",
    "steps",
    "run_index",
    "seed",
    "study_seed",
    "n_agents",
    "success",
    "safe",
    "reached",
    "collisions",
    "min_distance",
    "min_obstacle_clearance",
    "time_to_goal_max_s",
    "time_to_goal_mean_s",
    "settle_error_max_m",
    "mean_squared_jerk",
    "total_variation",
    "path_length_ratio",
    "soft_steps",
    "soft_fraction",
    "max_slack",
    "max_first_step_slack",
    "nodes_mean",
    "nodes_max",
    "qp_solves_mean",
    "time_limited_steps",
    "n_deadlocked",
    *TIMING_COLUMNS,
    "code_version",
)
"""The columns of a study's result table (one row per run). ``config_id`` (the prefix of
``run_id``) and ``study_config_id`` name the resolved configuration (``jvo.study._spec``)."""

WORKER_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
    "JAX_PLATFORMS": "cpu",
    "JAX_ENABLE_X64": "1",
}
"""Environment of worker processes: one BLAS/OpenMP/XLA thread each, float64 JAX on CPU."""


def _count(status: np.ndarray, test) -> int:
    """How many entries of a run's status array (str) have ``test(PlanStatus(entry))``."""
    names, counts = np.unique(status, return_counts=True)
    return int(sum(c for name, c in zip(names, counts, strict=True) if test(PlanStatus(name))))


def run_row(run, scenario, task, config, b: int, code_version: str) -> dict:
    """The result row of run ``b`` of ``task`` (SPEC §9 metrics from `jvo.metrics.summarize`).

    Args:
        run: the finished `jvo.Run`.
        scenario: its `jvo.Scenario`.
        task: the `Task` it belongs to.
        config: the task's grid cell (`Config`).
        b: the run's index within the task.
        code_version: the code version recorded with the row.

    Returns:
        The row: ids, configuration, metrics and solve-time statistics [ms].
    """
    from .. import metrics

    m = metrics.summarize(run, scenario)
    ttg = [t for t in m["time_to_goal_s"] if t is not None]
    settle = [e for e in m["settle_error_m"] if e is not None]
    ms = 1e3 * np.asarray(run.solve_time, dtype=np.float64).ravel()
    status = np.asarray(run.status).astype(str)
    return {
        "run_id": task.run_ids[b],
        "config_id": task.config_id,
        "study_config_id": task.study_config_id,
        "scenario": config.scenario,
        "planner": config.planner,
        "noise": float(config.noise),
        "params": json.dumps(dict(config.params), sort_keys=True),
        "steps": int(run.n_steps),
        "run_index": int(task.run_indices[b]),
        "seed": int(task.seeds[b]),
        "study_seed": int(task.study_seed),
        "n_agents": int(m["n_agents"]),
        "success": bool(m["success"]),
        "safe": bool(m["safe"]),
        "reached": bool(m["reached"]),
        "collisions": int(m["collisions"]),
        "min_distance": finite_or_none(m["min_distance"]),
        "min_obstacle_clearance": finite_or_none(m["min_obstacle_clearance"]),
        "time_to_goal_max_s": max(ttg) if len(ttg) == m["n_agents"] else None,
        "time_to_goal_mean_s": float(np.mean(ttg)) if ttg else None,
        "settle_error_max_m": max(settle) if settle else None,
        "mean_squared_jerk": finite_or_none(m["mean_squared_jerk"]),
        "total_variation": finite_or_none(m["total_variation"]),
        "path_length_ratio": finite_or_none(m["path_length_ratio"]),
        "soft_steps": int(m["soft_steps"]),
        "soft_fraction": finite_or_none(m["soft_fraction"]),
        "max_slack": finite_or_none(m["max_slack"]),
        "max_first_step_slack": (
            None if m.get("max_first_step_slack") is None else float(m["max_first_step_slack"])
        ),  # inf: braked
        "nodes_mean": finite_or_none(m["nodes"]["mean"]),
        "nodes_max": int(m["nodes"]["max"] or 0),
        "qp_solves_mean": finite_or_none(m["qp_solves"]["mean"]),
        # agent-steps a limit (the time budget or a node limit) ended early
        "time_limited_steps": _count(status, lambda s: s.is_limited),
        "n_deadlocked": int(m["n_deadlocked"]),  # agents stuck away from their goals
        "solve_ms_median": finite_or_none(np.median(ms)),
        "solve_ms_p90": finite_or_none(np.percentile(ms, 90)),
        "solve_ms_max": finite_or_none(ms.max()),
        "solve_ms_mean": finite_or_none(ms.mean()),
        "wall_s": float(run.info.get("wall_time_s", math.nan)),
        "code_version": code_version,
    }


def _ensure_x64(configure: bool) -> None:
    import jax

    if configure:
        jax.config.update("jax_enable_x64", True)
    elif not jax.config.jax_enable_x64:
        raise TypeError("studies need float64: call jax.config.update('jax_enable_x64', True) first.")


def _check_code_version(expected: str) -> None:
    """Refuse to make rows labelled with another code version than this process runs."""
    from .._errors import StudyError
    from ._spec import code_version  # read at call time: a test may replace it

    mine = code_version()
    if mine != expected:
        raise StudyError(
            f"this worker runs jvo {mine}, the study was specified with {expected}: install the "
            "same jvo and bnb on every worker (and restart workers after editing the code)."
        )


def run_task(payload: dict) -> dict:
    """Run one task (a lockstep batch) and return its rows (and runs when trajectories are kept).

    Args:
        payload: ``task`` (a `Task`), ``scenario``, ``params``, ``steps`` (built by the client),
            ``code_version`` (the client's; a worker running other code raises `StudyError`),
            ``keep_runs`` (bool), ``configure_jax`` (True in worker processes:
            they are entry points and enable float64 themselves).

    Returns:
        dict with ``name`` (the task name), ``rows`` (list of dicts, `COLUMNS`), ``runs`` (the
        `jvo.Run` records, or None) and ``pid`` (the worker's process id).
    """
    _ensure_x64(payload.get("configure_jax", False))
    _check_code_version(payload["code_version"])
    from ..registry import make_planner
    from ..simulate import can_lockstep, lockstep_teams, simulate_batch

    task, scen, params, steps = payload["task"], payload["scenario"], payload["params"], payload["steps"]
    config = task.config
    planners = [make_planner(config.planner, params, scen) for _ in task.run_indices]
    if can_lockstep(planners):  # compile the batched step outside the timed runs
        lockstep_teams(planners, np.stack([scen.initial_states] * len(planners)))
    runs = simulate_batch(scen, planners, steps, task.seeds)
    rows = [run_row(run, scen, task, config, b, payload["code_version"]) for b, run in enumerate(runs)]
    return {
        "name": task.name,
        "rows": rows,
        "runs": runs if payload.get("keep_runs") else None,
        "pid": os.getpid(),
    }


def init_worker() -> None:
    """Process-pool initializer: float64 JAX (the environment already pins the threads)."""
    _ensure_x64(True)
