"""One closed loop: plan, apply ``u_0``, step the noisy plant, repeat (`simulate`), and its noise."""

from __future__ import annotations

import time

import numpy as np

from .._errors import ParamsError, SimulationError
from .._threads import single_threaded_blas
from ..limits import check_scenario
from ..scenarios import Scenario
from .record import Run

__all__ = ["noise_samples", "simulate"]


def check_steps(steps) -> int:
    """``steps`` as an int ≥ 1 (a whole number of control steps), or a `ParamsError` saying why not."""
    import numbers

    whole = (
        isinstance(steps, numbers.Real)
        and not isinstance(steps, bool | np.bool_)
        and bool(np.isfinite(steps) and float(steps).is_integer())
    )
    if not whole or steps < 1:
        raise ParamsError(f"steps must be an integer >= 1, got {steps!r}.")
    return int(steps)


def _sqrtm_psd(S: np.ndarray) -> np.ndarray:
    """A matrix L with L Lᵀ = S for symmetric PSD S (eigen-decomposition; works when singular)."""
    w, V = np.linalg.eigh(0.5 * (S + S.T))
    return V * np.sqrt(np.clip(w, 0.0, None))


def noise_samples(seed: int, steps: int, n: int, W: np.ndarray, P: np.ndarray):
    """Process and observation noise of a run, deterministic from ``seed``.

    Keys: ``jax.random.key(seed)`` split into (process, observation); standard normals of shape
    (steps, n, nx) each, coloured by ``W^{1/2}`` and ``P^{1/2}``.

    Returns:
        w: (steps, n, nx) process noise; e: (steps, n, nx) observation noise.
    """
    import jax

    nx = W.shape[0]
    k_w, k_e = jax.random.split(jax.random.key(int(seed)))
    zw = np.asarray(jax.random.normal(k_w, (steps, n, nx), dtype=np.float64))
    ze = np.asarray(jax.random.normal(k_e, (steps, n, nx), dtype=np.float64))
    if zw.dtype != np.float64:
        raise TypeError("noise sampling needs float64: jax.config.update('jax_enable_x64', True)")
    return zw @ _sqrtm_psd(W).T, ze @ _sqrtm_psd(P).T


class Recorder:
    """The arrays of one run being recorded, step by step (shared by `simulate` and `simulate_batch`)."""

    def __init__(self, scenario: Scenario, steps: int, model, record_plans: bool = False):
        n, nx = scenario.n_agents, model.nx
        self.scenario, self.Lp, self.record_plans = scenario, model.Lp, record_plans
        self.states = np.zeros((steps + 1, n, nx))
        self.states[0, :, :4] = scenario.initial_states
        self.observed = np.zeros((steps, n, nx))
        self.inputs = np.zeros((steps, n, model.nu))
        self.floats = {
            k: np.zeros((steps, n)) for k in ("solve_time", "max_slack", "first_slack", "objective")
        }
        self.ints = {k: np.zeros((steps, n), dtype=np.int64) for k in ("nodes", "qp_solves", "overlaps")}
        self.soft = np.zeros((steps, n), dtype=bool)
        self.status = np.empty((steps, n), dtype=object)
        self.commands = None
        self.plans = None

    def record(self, t: int, plans) -> None:
        """Store step ``t``'s plans: applied inputs ``u_0`` and the solver statistics."""
        steps, n = self.soft.shape
        for i, plan in enumerate(plans):
            u0 = np.asarray(plan.u[0], dtype=np.float64)
            if not np.all(np.isfinite(u0)):
                raise SimulationError(
                    f"agent {i}'s input at control step {t} is not finite: {u0.tolist()} (plan "
                    f"status {plan.status!r}); the plant step was not taken."
                )
            self.inputs[t, i] = u0
            s = plan.stats
            self.floats["solve_time"][t, i] = s.time
            self.floats["max_slack"][t, i] = s.max_slack
            first = getattr(s, "first_slack", None)
            self.floats["first_slack"][t, i] = s.max_slack if first is None else first
            self.floats["objective"][t, i] = plan.objective
            self.ints["nodes"][t, i], self.ints["qp_solves"][t, i] = s.nodes, s.qp_solves
            self.ints["overlaps"][t, i] = s.overlaps
            self.soft[t, i] = s.soft
            self.status[t, i] = plan.status
            command = getattr(plan, "command", None)
            if command is not None:
                if self.commands is None:
                    self.commands = np.zeros((steps, n, 2))
                self.commands[t, i] = command
            if self.record_plans:
                xs = np.asarray(plan.x, dtype=np.float64)  # shape: (N, nx)
                if self.plans is None:
                    self.plans = np.full((steps, n, xs.shape[0], 2), np.nan)
                self.plans[t, i] = xs @ self.Lp.T

    def finish(self, planner, seed: int, wall_time: float, **extra_info) -> Run:
        params, scenario = planner.params, self.scenario
        info = {
            "planner": getattr(planner, "name", type(planner).__name__),
            "scenario": scenario.name,
            "seed": int(seed),
            "steps": int(self.soft.shape[0]),
            "wall_time_s": wall_time,
            "params": params.to_dict(),
            **extra_info,
        }
        return Run(
            tau=float(params.tau),
            states=self.states,
            observed=self.observed,
            inputs=self.inputs,
            solve_time=self.floats["solve_time"],
            nodes=self.ints["nodes"],
            qp_solves=self.ints["qp_solves"],
            soft=self.soft,
            max_slack=self.floats["max_slack"],
            overlaps=self.ints["overlaps"],
            status=self.status.astype(str),
            objective=self.floats["objective"],
            goals=scenario.goals,
            radii=scenario.radii,
            obstacles=scenario.obstacles,
            commands=self.commands,
            plans=self.plans,
            first_slack=self.floats["first_slack"],
            info=info,
        )


def simulate(
    scenario: Scenario,
    planner,
    steps: int,
    seed: int = 0,
    *,
    W: np.ndarray | None = None,
    P: np.ndarray | None = None,
    progress: bool = False,
    record_plans: bool = False,
    workers=1,
) -> Run:
    """Closed-loop run: observe with noise P, plan every agent, apply ``u_0``, step with noise W.

    Args:
        scenario: starts (at rest), goals, radii, obstacles.
        planner: a `jvo.protocols.PlannerProtocol` (`jvo.Planner` or a baseline): ``params``,
            ``plan_all(states) -> list[Plan]``, ``reset()``; ``name`` labels the run.
        steps: number of control steps T (duration T·tau).
        seed: the run's seed; all noise derives from it (see `noise_samples`).
        W: plant process noise covariance (default: the planner's).
        P: plant observation noise covariance (default: the planner's).
        progress: show a progress bar over steps (tqdm).
        record_plans: also record every plan's predicted positions (``Run.plans``, (T, n, N, 2)
            [m]; 8·T·n·N·2 bytes), which `jvo.animate` draws.
        workers: solve the agents of each step on this many processes (1: here), or on a
            `jvo.parallel.SolvePool`; a `jvo.Planner` only. The Run is bitwise the serial one
            when no wall clock decides a solve (see `jvo.parallel`).

    Returns:
        The `Run` record.

    Raises:
        ParamsError: ``steps`` is not an integer >= 1, or ``workers`` is not valid for ``planner``.
        ResourceError: the run's memory estimate exceeds the limit (`jvo.limits`).
        SimulationError: a planner returned a non-finite input (named by agent and step).
        WorkerError: a worker process died (`jvo.parallel.SolvePool`).
    """
    from ..parallel import solve_pool

    params = planner.params
    model = params.model
    W = params.W if W is None else np.asarray(W, dtype=np.float64)
    P = params.P if P is None else np.asarray(P, dtype=np.float64)
    n = scenario.n_agents
    steps = check_steps(steps)
    check_scenario(scenario, params, steps)
    w, e = noise_samples(seed, steps, n, W, P)
    planner.reset()
    rec = Recorder(scenario, steps, model, record_plans)
    iterator = range(steps)
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(iterator, desc=f"{getattr(planner, 'name', 'plan')} {scenario.name}", unit="step")
    with solve_pool(workers, [planner]) as pool, single_threaded_blas():
        t_start = time.perf_counter()
        for t in iterator:
            rec.observed[t] = rec.states[t] + e[t]
            if pool is None:
                plans = planner.plan_all(rec.observed[t])
            else:
                t0 = time.perf_counter()
                team = planner.team(rec.observed[t])
                plans = pool.plan_team(planner, team, rec.observed[t], time.perf_counter() - t0)
            rec.record(t, plans)
            rec.states[t + 1] = rec.states[t] @ model.A.T + rec.inputs[t] @ model.B.T + w[t]
        wall = time.perf_counter() - t_start
    return rec.finish(planner, seed, wall, workers=1 if pool is None else pool.workers)
