"""The record of a closed-loop run (`Run`) and its ``.npz`` file format."""

from __future__ import annotations

import dataclasses
import json
import os
import uuid
import zipfile
from pathlib import Path

import numpy as np

from .._errors import DataFileError
from ..scenarios import Scenario

__all__ = ["Run"]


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
        goals: (n, 2) float64 [m] the agents' goals.
        radii: (n,) float64 [m] the agents' radii.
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
        """T, the number of control steps."""
        return self.inputs.shape[0]

    @property
    def n_agents(self) -> int:
        """n, the number of agents."""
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
