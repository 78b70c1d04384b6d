"""Scenarios: the agents' starts, goals and radii, and static polygon obstacles.

A scenario holds *what* the team must do; how it plans (horizon, risk bounds, ...) lives in
`jvo.Params`. Scenario files (TOML) are handled by `load` / `save` (see the obstacle issue).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._errors import ScenarioError

__all__ = ["Scenario", "antipodal_circle"]


def _as_array(name: str, value, shape: tuple) -> np.ndarray:
    arr = np.array(value, dtype=np.float64)
    if arr.shape != shape:
        raise ScenarioError(f"{name} must have shape {shape}, got {arr.shape}.")
    if not np.all(np.isfinite(arr)):
        raise ScenarioError(f"{name} contains NaN or inf: {arr}.")
    arr.setflags(write=False)
    return arr


@dataclasses.dataclass(frozen=True, eq=False)
class Scenario:
    """A team of disc agents with starts, goals and static convex polygon obstacles.

    Attributes:
        starts: (n, 2) float64 [m] initial positions (the agents start at rest).
        goals: (n, 2) float64 [m] goal positions; the reference state is ``[goal, 0, 0]``.
        radii: (n,) float64 [m] agent disc radii, all > 0.
        obstacles: tuple of (m_o, 2) float64 [m] counter-clockwise vertex arrays of convex polygons.
        name: a label used in figures and result tables.
        duration: default simulated time [s] (used by the CLI when ``--duration`` is not given).
    """

    starts: np.ndarray
    goals: np.ndarray
    radii: np.ndarray
    obstacles: tuple = ()
    name: str = "scenario"
    duration: float = 5.0

    def __post_init__(self):
        starts = np.asarray(self.starts)
        if starts.ndim != 2 or starts.shape[1] != 2 or starts.shape[0] < 1:
            raise ScenarioError(f"starts must have shape (n, 2) with n >= 1, got {starts.shape}.")
        n = starts.shape[0]
        object.__setattr__(self, "starts", _as_array("starts", self.starts, (n, 2)))
        object.__setattr__(self, "goals", _as_array("goals", self.goals, (n, 2)))
        radii = np.broadcast_to(np.asarray(self.radii, dtype=np.float64), (n,))
        object.__setattr__(self, "radii", _as_array("radii", radii, (n,)))
        if np.any(self.radii <= 0):
            raise ScenarioError(f"agent radii must be > 0 m, got {self.radii}.")
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ScenarioError(f"duration must be a positive number of seconds, got {self.duration}.")
        obstacles = tuple(
            _as_array(f"obstacles[{o}]", poly, np.shape(poly)) for o, poly in enumerate(self.obstacles)
        )
        for o, poly in enumerate(obstacles):
            if poly.ndim != 2 or poly.shape[1] != 2 or poly.shape[0] < 3:
                raise ScenarioError(
                    f"obstacles[{o}] must be an (m, 2) vertex array with m >= 3, got {poly.shape}."
                )
        object.__setattr__(self, "obstacles", obstacles)
        d = np.linalg.norm(self.starts[:, None] - self.starts[None], axis=-1)
        gap = d - (self.radii[:, None] + self.radii[None])
        np.fill_diagonal(gap, np.inf)
        if np.any(gap < 0):
            i, j = np.unravel_index(np.argmin(gap), gap.shape)
            raise ScenarioError(
                f"agents {i} and {j} overlap at the start: distance {d[i, j]:.3f} m < "
                f"r_i + r_j = {self.radii[i] + self.radii[j]:.3f} m."
            )

    @property
    def n_agents(self) -> int:
        return self.starts.shape[0]

    @property
    def initial_states(self) -> np.ndarray:
        """(n, 4) float64 [m, m, m/s, m/s]: the starts at rest."""
        return np.concatenate([self.starts, np.zeros_like(self.starts)], axis=1)

    @property
    def references(self) -> np.ndarray:
        """(n, 4) float64: the reference states ``[goal_x, goal_y, 0, 0]`` of SPEC §2."""
        return np.concatenate([self.goals, np.zeros_like(self.goals)], axis=1)


def antipodal_circle(
    n: int,
    radius: float = 4.0,
    agent_radius: float = 0.2,
    *,
    phase: float = 0.0,
    duration: float | None = None,
) -> Scenario:
    """The paper's antipodal circle: ``n`` agents evenly on a circle, each going to the opposite point.

    Args:
        n: number of agents (>= 1).
        radius: circle radius R [m] (4 m in the 4- and 6-agent tasks, 10 m with 20 agents).
        agent_radius: disc radius r_i [m] of every agent (0.2 m; 0.1 m with 20 agents).
        phase: angle of agent 0 [rad]; agent i sits at angle ``phase + 2πi/n``.
        duration: default simulated time [s]; 5 s, or 12.5 s when R >= 10 m (the paper's 20 agents).

    Returns:
        A `Scenario` named ``circle{n}``.
    """
    if int(n) != n or n < 1:
        raise ScenarioError(f"n must be a positive integer, got {n}.")
    if not radius > 0:
        raise ScenarioError(f"radius must be > 0 m, got {radius}.")
    angles = phase + 2.0 * np.pi * np.arange(n) / n
    starts = radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    if duration is None:
        duration = 12.5 if radius >= 10.0 else 5.0
    return Scenario(
        starts=starts,
        goals=-starts,
        radii=np.full(n, float(agent_radius)),
        name=f"circle{n}",
        duration=float(duration),
    )
