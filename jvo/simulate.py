"""Closed-loop simulation: plan, apply ``u_0``, step the noisy plant, repeat.

The `Run` record holds everything a metric, a plot or a study needs, and saves to one ``.npz``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
import uuid
import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ._errors import DataFileError, ParamsError, SimulationError
from ._threads import single_threaded_blas
from .limits import check_scenario
from .scenarios import Scenario

__all__ = ["Run", "can_lockstep", "lockstep_teams", "noise_samples", "simulate", "simulate_batch"]


@dataclasses.dataclass(frozen=True, eq=False)
class Run:
    """The record of one closed-loop run of ``T`` control steps for ``n`` agents.

    Attributes:
        tau: sampling time [s].
        states: (T+1, n, 4) float64 [m, m, m/s, m/s] true plant states, ``states[0]`` the start.
        observed: (T, n, 4) float64 the noisy observations the planner saw at each step.
        inputs: (T, n, 2) float64 [m/s²] applied inputs (for velocity-command planners, the
            acceleration their command implies; see ``commands``).
        solve_time: (T, n) float64 [s] wall time of each agent's solve (assembly share included).
        nodes: (T, n) int64 branch-and-bound nodes per agent-step (0 for planners without B&B).
        qp_solves: (T, n) int64 QP solves per agent-step.
        soft: (T, n) bool, the agent-step used the soft fallback (SPEC §6).
        max_slack: (T, n) float64 largest slack of a soft step, in physical units (m/s for VO rows,
            m for polygon edges) over all horizon steps; 0 elsewhere.
        first_slack: (T, n) float64 largest slack of the first predicted step (the applied one) of
            a soft step, same units; None in runs saved before it was recorded.
        overlaps: (T, n) int64 predicted-overlap pairs (SPEC §3 fallback) in the agent's problem.
        status: (T, n) array of str, each agent-step's `jvo.plans.PlanStatus` value (``PlanStatus(s)``
            reads one back).
        objective: (T, n) float64 true cost of each plan (SPEC §2, constant included).
        goals: (n, 2) float64 [m]; radii: (n,) float64 [m].
        obstacles: tuple of (m_o, 2) CCW vertex arrays [m].
        commands: (T, n, 2) float64 [m/s] velocity commands of velocity-command planners, else None.
        plans: (T, n, N, 2) float64 [m] the predicted positions of each step's plan, ``plans[t, i,
            k]`` agent i's planned position at sample t+k+1 (``Lp`` of the plan's ``x``); recorded by
            ``simulate(..., record_plans=True)``, else None (and None in runs saved before it was).
        info: JSON-able dict (planner name, parameters, seed, scenario name, versions).
    """

    tau: float
    states: np.ndarray
    observed: np.ndarray
    inputs: np.ndarray
    solve_time: np.ndarray
    nodes: np.ndarray
    qp_solves: np.ndarray
    soft: np.ndarray
    max_slack: np.ndarray
    overlaps: np.ndarray
    status: np.ndarray
    objective: np.ndarray
    goals: np.ndarray
    radii: np.ndarray
    obstacles: tuple = ()
    commands: np.ndarray | None = None
    first_slack: np.ndarray | None = None
    plans: np.ndarray | None = None
    info: dict = dataclasses.field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        return self.inputs.shape[0]

    @property
    def n_agents(self) -> int:
        return self.states.shape[1]

    @property
    def times(self) -> np.ndarray:
        """(T+1,) float64 [s] sample times of ``states``."""
        return self.tau * np.arange(self.states.shape[0])

    def scenario(self) -> Scenario:
        """The scenario this run was made from (starts are ``states[0]`` positions)."""
        return Scenario(
            starts=self.states[0, :, :2],
            goals=self.goals,
            radii=self.radii,
            obstacles=self.obstacles,
            name=self.info.get("scenario", "scenario"),
            duration=max(self.n_steps * self.tau, 1e-9),
        )

    def save(self, path: str | Path) -> Path:
        """Write the run to ``path`` (``.npz``; arrays plus ``info`` as JSON). Returns the path."""
        path = Path(path)
        arrays = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        obstacles = arrays.pop("obstacles")
        info = arrays.pop("info")
        for optional in ("commands", "first_slack", "plans"):
            value = arrays.pop(optional)
            if value is not None:
                arrays[optional] = value
        arrays["status"] = np.asarray(arrays["status"], dtype=str)
        arrays["tau"] = np.float64(self.tau)
        for o, poly in enumerate(obstacles):
            arrays[f"obstacle_{o}"] = poly
        arrays["info_json"] = np.array(json.dumps(info, default=str))
        # A temporary file of a unique name (concurrent writers never share one), fsynced, then
        # renamed: readers find the old run or the new one, never a part.
        tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.tmp")
        try:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **arrays)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Run:
        """Read a run written by `save` (arrays only: ``allow_pickle=False``).

        Raises:
            DataFileError: the file is missing, empty, truncated, not an ``.npz`` or not a run.
        """
        path = Path(path)
        if not path.is_file():
            raise DataFileError(f"{path}: no such run file")
        try:
            with open(path, "rb") as fh:
                if not zipfile.is_zipfile(fh):
                    raise DataFileError(
                        f"{path}: not a run file (an .npz archive): empty, truncated or another format"
                    )
                fh.seek(0)
                return cls._read(fh)
        except DataFileError as exc:
            raise DataFileError(exc if str(exc).startswith(str(path)) else f"{path}: {exc}") from None
        except (OSError, ValueError, EOFError, KeyError, TypeError, zipfile.BadZipFile) as exc:
            raise DataFileError(f"{path}: not a readable run file ({type(exc).__name__}: {exc})") from None

    @classmethod
    def _read(cls, fh) -> Run:
        with np.load(fh, allow_pickle=False) as data:
            names = set(data.files)
            n_obs = sum(1 for k in names if k.startswith("obstacle_"))
            kwargs = {
                f.name: data[f.name]
                for f in dataclasses.fields(cls)
                if f.name in names and f.name not in ("tau", "info")
            }
            kwargs["tau"] = float(data["tau"])
            kwargs["obstacles"] = tuple(data[f"obstacle_{o}"] for o in range(n_obs))
            kwargs["info"] = json.loads(str(data["info_json"]))
        run = cls(**kwargs)
        _check_shapes(run)
        return run


def _check_shapes(run: Run) -> None:
    """A loaded run's arrays agree: (T+1, n, nx) states, (T, n, …) per-step records, (n, 2) goals."""
    states = run.states
    if states.ndim != 3 or states.shape[0] < 2 or states.shape[2] < 4:
        raise DataFileError(f"states must have shape (T+1, n, 4), got {states.shape}")
    T, n = states.shape[0] - 1, states.shape[1]
    per_step = {
        "observed": 3,
        "inputs": 3,
        "solve_time": 2,
        "nodes": 2,
        "qp_solves": 2,
        "soft": 2,
        "max_slack": 2,
        "overlaps": 2,
        "status": 2,
        "objective": 2,
    }
    for name, ndim in per_step.items():
        arr = getattr(run, name)
        if arr.ndim != ndim or arr.shape[:2] != (T, n):
            raise DataFileError(f"{name} must have shape ({T}, {n}, ...) like states, got {arr.shape}")
    if run.goals.shape != (n, 2) or run.radii.shape != (n,):
        raise DataFileError(
            f"goals and radii must have shapes ({n}, 2) and ({n},), got "
            f"{run.goals.shape} and {run.radii.shape}"
        )
    if run.plans is not None and (
        run.plans.ndim != 4 or run.plans.shape[:2] != (T, n) or run.plans.shape[3] != 2
    ):
        raise DataFileError(f"plans must have shape ({T}, {n}, N, 2) like states, got {run.plans.shape}")
    if not (np.isfinite(run.tau) and run.tau > 0):
        raise DataFileError(f"tau must be a positive number of seconds, got {run.tau}")


def _check_steps(steps) -> int:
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


class _Recorder:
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
    from .parallel import solve_pool

    params = planner.params
    model = params.model
    W = params.W if W is None else np.asarray(W, dtype=np.float64)
    P = params.P if P is None else np.asarray(P, dtype=np.float64)
    n = scenario.n_agents
    steps = _check_steps(steps)
    check_scenario(scenario, params, steps)
    w, e = noise_samples(seed, steps, n, W, P)
    planner.reset()
    rec = _Recorder(scenario, steps, model, record_plans)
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


# ------------------------------------------------------------------------------------- lockstep
_MAPPED_TEAMS: dict = {}


def _mapped_team_fn(params, per_run_mats: bool):
    """A jitted ``lax.map`` of `team_problems` over runs, one compilation per formulation.

    ``lax.map`` (not ``vmap``) runs the unbatched kernel once per run inside one XLA call, so each
    run's arrays are bitwise those of ``planner.team(states)``: a batch of B runs then gives
    exactly the B separate runs (``vmap`` reorders reductions and differs in the last bits, which
    B&B can amplify into different side choices).
    """
    import jax

    from .problem import team_problems

    key = (params.formulation(), per_run_mats)
    fn = _MAPPED_TEAMS.get(key)
    if fn is None:

        def one(x, inputs, mats):  # inputs: `Planner.team_inputs()` (refs, radii, polygons, ...)
            return team_problems(x, mats=mats, params=params, **inputs)

        if per_run_mats:

            def mapped(states, inputs, mats):
                return jax.lax.map(lambda a: one(*a), (states, inputs, mats))
        else:

            def mapped(states, inputs, mats):
                return jax.lax.map(lambda a: one(a[0], a[1], mats), (states, inputs))

        fn = _MAPPED_TEAMS[key] = jax.jit(mapped)
    return fn


def lockstep_teams(planners: Sequence, states) -> list:
    """Team arrays of B independent runs at one control step, in ONE jitted call.

    Args:
        planners: B `jvo.Planner` objects with equal formulation and team size (the noise
            covariances W, P may differ: they enter as arrays).
        states: (B, n, nx) float64 observed states [m, m, m/s, m/s], one team per planner.

    Returns:
        B numpy `jvo.problem.TeamProblems`; ``out[b]`` is bitwise ``planners[b].team(states[b])``
        (tested); a ``vmap`` over runs differed by ~1e-12, which B&B can turn into other sides.
    """
    import jax

    from .planner import to_numpy
    from .problem import TeamProblems

    states = np.asarray(states, dtype=np.float64)
    if states.shape[0] != len(planners) or not planners:
        raise ValueError(f"states must have shape (B={len(planners)}, n, nx), got {states.shape}.")
    if not can_lockstep(planners):
        raise ValueError("lockstep_teams needs jvo.Planner objects with one formulation and team size.")
    for p, x in zip(planners, states, strict=True):
        p.check_states(x)
    p0 = planners[0]
    per_run = [p.team_inputs(x) for p, x in zip(planners, states, strict=True)]
    inputs = jax.tree_util.tree_map(lambda *a: np.stack([np.asarray(x) for x in a]), *per_run)
    shared = all(
        p.params is p0.params
        or (np.array_equal(p.params.W, p0.params.W) and np.array_equal(p.params.P, p0.params.P))
        for p in planners
    )
    if shared:
        out = _mapped_team_fn(p0.params, False)(states, inputs, p0.mats)
    else:
        mats = jax.tree_util.tree_map(lambda *a: np.stack(a), *(p.mats for p in planners))
        out = _mapped_team_fn(p0.params, True)(states, inputs, mats)
    if np.any(jax.device_get(out.overflow)):  # a neighbour layout too small: grown run by run
        return [p.team(x) for p, x in zip(planners, states, strict=True)]
    out = to_numpy(out)
    return [TeamProblems(*(a[b] for a in out)) for b in range(len(planners))]


def can_lockstep(planners: Sequence) -> bool:
    """Whether `simulate_batch` can run ``planners`` (B,) in lockstep, one batched team step for
    all runs: every one is a `jvo.Planner` with the same formulation and team size."""
    from .protocols import TeamPlanner

    if not all(isinstance(p, TeamPlanner) for p in planners):
        return False
    p0 = planners[0]
    key = p0.params.formulation()
    return all(
        p.scenario.n_agents == p0.scenario.n_agents
        and (p.params is p0.params or p.params.formulation() == key)
        for p in planners
    )


def simulate_batch(
    scenarios: Scenario | Sequence[Scenario],
    planners: Sequence,
    steps: int,
    seeds: Sequence[int],
    *,
    W: np.ndarray | None = None,
    P: np.ndarray | None = None,
    progress: bool = False,
    workers=1,
) -> list[Run]:
    """B closed-loop runs advanced in lockstep; exactly the Runs of B separate `simulate` calls.

    Each control step computes every run's team arrays in one jitted call (`lockstep_teams`:
    runs × agents), then each run's B&B solves (``planner.plan_team``), then the plant step of
    every run. Planners without ``plan_team`` (the baselines) fall back to ``plan_all`` per run.
    Every field of ``out[b]`` equals ``simulate(scenarios[b], planners[b], steps, seeds[b])``
    bitwise, except the wall-clock measurements (``solve_time``, ``info["wall_time_s"]``), as long
    as no solve stops at its wall clock (``Params.solver``'s ``time_budget`` and ``time_limit``; the
    status then says so: ``budget``, ``shifted`` or ``fallback:limit``).

    Args:
        scenarios: one `Scenario` for every run, or a sequence of B (same team size).
        planners: B distinct planner objects (each holds its run's warm-start state).
        steps: control steps T of every run.
        seeds: B run seeds (noise from `noise_samples`).
        W: plant process noise covariance (default: each planner's).
        P: plant observation noise covariance (default: each planner's).
        progress: a progress bar over steps.
        workers: solve the agents of all runs of each step on this many processes (1: here), or
            on a `jvo.parallel.SolvePool`; `jvo.Planner` s only. Bitwise the serial Runs when no
            wall clock decides a solve (see `jvo.parallel`).

    Returns:
        B `Run` records; ``info["batch_size"]`` is B and ``info["wall_time_s"]`` the batch's wall
        time divided by B.
    """
    from .parallel import solve_pool

    planners = list(planners)
    B = len(planners)
    if isinstance(scenarios, Scenario):
        scenarios = [scenarios] * B
    scenarios, seeds = list(scenarios), [int(s) for s in seeds]
    if len(scenarios) != B or len(seeds) != B or B == 0:
        raise ValueError(
            f"need one scenario and one seed per planner; got {len(planners)} planners, "
            f"{len(scenarios)} scenarios and {len(seeds)} seeds."
        )
    if len({id(p) for p in planners}) != B:
        raise ValueError("simulate_batch needs B distinct planner objects (each keeps its run's state).")
    steps = _check_steps(steps)
    check_scenario(scenarios[0], planners[0].params, steps, runs=B)
    models = [p.params.model for p in planners]
    recs, noise = [], []
    for scen, planner, seed, model in zip(scenarios, planners, seeds, models, strict=True):
        Wb = planner.params.W if W is None else np.asarray(W, dtype=np.float64)
        Pb = planner.params.P if P is None else np.asarray(P, dtype=np.float64)
        noise.append(noise_samples(seed, steps, scen.n_agents, Wb, Pb))
        planner.reset()
        recs.append(_Recorder(scen, steps, model))
    lockstep = can_lockstep(planners)
    iterator = range(steps)
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(iterator, desc=f"batch of {B}", unit="step")
    with solve_pool(workers, planners) as pool, single_threaded_blas():
        t_start = time.perf_counter()
        for t in iterator:
            for rec, (_, e) in zip(recs, noise, strict=True):
                rec.observed[t] = rec.states[t] + e[t]
            observed = [rec.observed[t] for rec in recs]
            if lockstep or pool is not None:
                t0 = time.perf_counter()
                if lockstep:
                    teams = lockstep_teams(planners, np.stack(observed))
                else:
                    teams = [p.team(x) for p, x in zip(planners, observed, strict=True)]
                share = (time.perf_counter() - t0) / B
                if pool is None:
                    plans = [
                        p.plan_team(m, x, share) for p, m, x in zip(planners, teams, observed, strict=True)
                    ]
                else:
                    plans = pool.plan_teams(planners, teams, observed, [share] * B)
            else:
                plans = [p.plan_all(x) for p, x in zip(planners, observed, strict=True)]
            for rec, plans_b in zip(recs, plans, strict=True):
                rec.record(t, plans_b)
            for rec, (w, _), model in zip(recs, noise, models, strict=True):
                rec.states[t + 1] = rec.states[t] @ model.A.T + rec.inputs[t] @ model.B.T + w[t]
        wall = (time.perf_counter() - t_start) / B
        n_workers = 1 if pool is None else pool.workers
    return [
        rec.finish(planner, seed, wall, batch_size=B, lockstep=lockstep, workers=n_workers)
        for rec, planner, seed in zip(recs, planners, seeds, strict=True)
    ]
