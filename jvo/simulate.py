"""Closed-loop simulation: plan, apply ``u_0``, step the noisy plant, repeat.

The `Run` record holds everything a metric, a plot or a study needs, and saves to one ``.npz``.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from .scenarios import Scenario

__all__ = ["Run", "simulate"]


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
            m for polygon edges); 0 elsewhere.
        overlaps: (T, n) int64 predicted-overlap pairs (SPEC §3 fallback) in the agent's problem.
        status: (T, n) array of str, the solver status per agent-step.
        objective: (T, n) float64 true cost of each plan (SPEC §2, constant included).
        goals: (n, 2) float64 [m]; radii: (n,) float64 [m].
        obstacles: tuple of (m_o, 2) CCW vertex arrays [m].
        commands: (T, n, 2) float64 [m/s] velocity commands of velocity-command planners, else None.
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
        commands = arrays.pop("commands")
        if commands is not None:
            arrays["commands"] = commands
        arrays["status"] = np.asarray(arrays["status"], dtype=str)
        arrays["tau"] = np.float64(self.tau)
        for o, poly in enumerate(obstacles):
            arrays[f"obstacle_{o}"] = poly
        arrays["info_json"] = np.array(json.dumps(info, default=str))
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(tmp, **arrays)
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Run:
        """Read a run written by `save`."""
        with np.load(Path(path), allow_pickle=False) as data:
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
        return cls(**kwargs)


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


def simulate(
    scenario: Scenario,
    planner,
    steps: int,
    seed: int = 0,
    *,
    W: np.ndarray | None = None,
    P: np.ndarray | None = None,
    progress: bool = False,
) -> Run:
    """Closed-loop run: observe with noise P, plan every agent, apply ``u_0``, step with noise W.

    Args:
        scenario: starts (at rest), goals, radii, obstacles.
        planner: anything with ``params`` (a `jvo.Params`), ``plan_all(states) -> list[Plan]``
            and ``reset()``; ``name`` labels the run.
        steps: number of control steps T (duration T·tau).
        seed: the run's seed; all noise derives from it (see `noise_samples`).
        W, P: plant process / observation noise covariances (default: the planner's).
        progress: show a progress bar over steps (tqdm).

    Returns:
        The `Run` record.
    """
    import time

    params = planner.params
    model = params.model
    W = params.W if W is None else np.asarray(W, dtype=np.float64)
    P = params.P if P is None else np.asarray(P, dtype=np.float64)
    n, nx = scenario.n_agents, model.nx
    if int(steps) != steps or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}.")
    w, e = noise_samples(seed, steps, n, W, P)
    planner.reset()
    states = np.zeros((steps + 1, n, nx))
    states[0, :, :4] = scenario.initial_states
    observed = np.zeros((steps, n, nx))
    inputs = np.zeros((steps, n, model.nu))
    per_step = {k: np.zeros((steps, n)) for k in ("solve_time", "max_slack", "objective")}
    ints = {k: np.zeros((steps, n), dtype=np.int64) for k in ("nodes", "qp_solves", "overlaps")}
    soft = np.zeros((steps, n), dtype=bool)
    status = np.empty((steps, n), dtype=object)
    commands = None
    iterator = range(steps)
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(iterator, desc=f"{getattr(planner, 'name', 'plan')} {scenario.name}",
                        unit="step")
    t_start = time.perf_counter()
    for t in iterator:
        observed[t] = states[t] + e[t]
        plans = planner.plan_all(observed[t])
        for i, plan in enumerate(plans):
            inputs[t, i] = plan.u[0]
            s = plan.stats
            per_step["solve_time"][t, i] = s.time
            per_step["max_slack"][t, i] = s.max_slack
            per_step["objective"][t, i] = plan.objective
            ints["nodes"][t, i], ints["qp_solves"][t, i] = s.nodes, s.qp_solves
            ints["overlaps"][t, i] = s.overlaps
            soft[t, i] = s.soft
            status[t, i] = plan.status
            command = getattr(plan, "command", None)
            if command is not None:
                if commands is None:
                    commands = np.zeros((steps, n, 2))
                commands[t, i] = command
        states[t + 1] = states[t] @ model.A.T + inputs[t] @ model.B.T + w[t]
    info = {
        "planner": getattr(planner, "name", type(planner).__name__),
        "scenario": scenario.name,
        "seed": int(seed),
        "steps": int(steps),
        "wall_time_s": time.perf_counter() - t_start,
        "params": params.to_dict(),
    }
    return Run(
        tau=float(params.tau), states=states, observed=observed, inputs=inputs,
        solve_time=per_step["solve_time"], nodes=ints["nodes"], qp_solves=ints["qp_solves"],
        soft=soft, max_slack=per_step["max_slack"], overlaps=ints["overlaps"],
        status=status.astype(str), objective=per_step["objective"], goals=scenario.goals,
        radii=scenario.radii, obstacles=scenario.obstacles, commands=commands, info=info,
    )
