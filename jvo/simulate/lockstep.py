"""B closed-loop runs advanced in lockstep: one batched team step for all runs per control step."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from .._errors import ParamsError, StateError
from .._threads import single_threaded_blas
from ..limits import check_scenario
from ..scenarios import Scenario
from .closed_loop import Recorder, check_steps, noise_samples
from .record import Run

__all__ = ["can_lockstep", "lockstep_teams", "simulate_batch"]

_MAPPED_TEAMS: dict = {}


def _mapped_team_fn(params, per_run_mats: bool):
    """A jitted ``lax.map`` of `team_problems` over runs, one compilation per formulation.

    ``lax.map`` (not ``vmap``) runs the unbatched kernel once per run inside one XLA call, so each
    run's arrays are bitwise those of ``planner.team(states)``: a batch of B runs then gives
    exactly the B separate runs (``vmap`` reorders reductions and differs in the last bits, which
    B&B can amplify into different side choices).
    """
    import jax

    from ..problem import team_problems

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

    Raises:
        StateError: ``states`` is not (B, n, nx).
        ParamsError: the planners differ in formulation or team size, or are not `jvo.Planner`.
    """
    import jax

    from ..planner import to_numpy
    from ..problem import TeamProblems

    states = np.asarray(states, dtype=np.float64)
    if states.shape[0] != len(planners) or not planners:
        raise StateError(f"states must have shape (B={len(planners)}, n, nx), got {states.shape}.")
    if not can_lockstep(planners):
        raise ParamsError("lockstep_teams needs jvo.Planner objects with one formulation and team size.")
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
    from ..protocols import TeamPlanner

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

    Raises:
        ParamsError: the counts of planners, scenarios and seeds differ, a planner object is
            given twice, or ``steps`` is not a positive integer.
        ResourceError: the batch's memory estimate exceeds the limit (`jvo.limits`).
    """
    from ..parallel import solve_pool

    planners = list(planners)
    B = len(planners)
    if isinstance(scenarios, Scenario):
        scenarios = [scenarios] * B
    scenarios, seeds = list(scenarios), [int(s) for s in seeds]
    if len(scenarios) != B or len(seeds) != B or B == 0:
        raise ParamsError(
            f"need one scenario and one seed per planner; got {len(planners)} planners, "
            f"{len(scenarios)} scenarios and {len(seeds)} seeds."
        )
    if len({id(p) for p in planners}) != B:
        raise ParamsError("simulate_batch needs B distinct planner objects (each keeps its run's state).")
    steps = check_steps(steps)
    check_scenario(scenarios[0], planners[0].params, steps, runs=B)
    models = [p.params.model for p in planners]
    recs, noise = [], []
    for scen, planner, seed, model in zip(scenarios, planners, seeds, models, strict=True):
        Wb = planner.params.W if W is None else np.asarray(W, dtype=np.float64)
        Pb = planner.params.P if P is None else np.asarray(P, dtype=np.float64)
        noise.append(noise_samples(seed, steps, scen.n_agents, Wb, Pb))
        planner.reset()
        recs.append(Recorder(scen, steps, model))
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
