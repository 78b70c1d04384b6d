"""The scenario model: `Scenario` (starts, goals, radii, per-agent bounds, polygon obstacles) and
the built-in tasks (`antipodal_circle`, `circle_task`, `corridor`, `random_team`)."""

from __future__ import annotations

import dataclasses
import numbers

import numpy as np

from .._errors import ParamsError, ScenarioError
from ..limits import check_run
from ..obstacles import band_limit, check_polygon, row_clearance, signed_distance

__all__ = ["MAX_COORDINATE", "Scenario", "antipodal_circle", "circle_task", "corridor", "random_team"]


MAX_COORDINATE = 1e6
"""[m] bound on every start, goal, radius and obstacle vertex: the quadratic cost of a farther
goal overflows float64 (near 1e154 m) and its round-off beats the solvers' tolerances long before."""
_TOUCH = 1e-12
"""[m] how far inside a polygon a start or goal may be by round-off (a start that touches it)."""


def _as_array(name: str, value, shape: tuple) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ScenarioError(f"{name} must be numbers of shape {shape}, got {value!r}.") from None
    if arr.shape != shape:
        raise ScenarioError(f"{name} must have shape {shape}, got {arr.shape}.")
    if not np.all(np.isfinite(arr)):
        raise ScenarioError(f"{name} contains NaN or inf: {arr}.")
    _check_magnitude(name, arr)
    arr.setflags(write=False)
    return arr


def _check_magnitude(name: str, arr: np.ndarray) -> None:
    if arr.size and np.abs(arr).max() > MAX_COORDINATE:
        i = np.unravel_index(int(np.argmax(np.abs(arr))), arr.shape)
        raise ScenarioError(
            f"{name}{list(map(int, i))} = {arr[i]:.6g} m is out of range: coordinates "
            f"and radii must lie within ±{MAX_COORDINATE:g} m."
        )


@dataclasses.dataclass(frozen=True, eq=False)
class Scenario:
    """A team of disc agents with starts, goals and static convex polygon obstacles.

    Attributes:
        starts: (n, 2) float64 [m] initial positions (the agents start at rest).
        goals: (n, 2) float64 [m] goal positions; the reference state is ``[goal, 0, 0]``.
        radii: (n,) float64 [m] agent disc radii, all > 0.
        obstacles: tuple of (m_o, 2) float64 [m] counter-clockwise vertex arrays of convex polygons
            (see `jvo.obstacles`; a non-convex obstacle is a list of convex parts).
        name: a label used in figures and result tables.
        duration: default simulated time [s] (used by the CLI when ``--duration`` is not given).
        deltas: optional (n,) float64 per-agent VO risk bounds δ_i in (0, 0.5) (default:
            ``Params.delta`` for every agent).
        epsilons: optional (n,) float64 per-agent obstacle risk bounds ε_i in (0, 0.5) (default:
            ``Params.epsilon`` for every agent).
        v_max: optional (n,) float64 [m/s] per-agent velocity bounds per axis (default:
            ``Params.v_max``; `jvo.Planner` honours them, the baselines use the team-wide value).
        u_max: optional (n,) float64 [m/s²] per-agent input bounds per axis (default:
            ``Params.u_max``; likewise).
        planner: `jvo.Params` field overrides stored with the scenario (e.g. ``{"horizon": 20}``);
            see `params`.
        noise: scale of the process noise covariance W (plant and planner), 1 = the paper's.
        description: free text (scenario files describe their map here).

    Raises:
        ScenarioError: bad shapes, NaN, non-positive radii, overlapping starts, invalid polygons
            (`jvo.obstacles.check_polygon`), a start or goal whose disc meets an obstacle, or
            one clear of it but satisfying none of its edge or corner rows
            (`jvo.obstacles.row_clearance` < 0: the planner could never accept it).
    """

    starts: np.ndarray
    goals: np.ndarray
    radii: np.ndarray
    obstacles: tuple = ()
    name: str = "scenario"
    duration: float = 5.0
    deltas: np.ndarray | None = None
    epsilons: np.ndarray | None = None
    v_max: np.ndarray | None = None
    u_max: np.ndarray | None = None
    planner: dict = dataclasses.field(default_factory=dict)
    noise: float = 1.0
    description: str = ""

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
        if (
            isinstance(self.duration, bool)
            or not isinstance(self.duration, numbers.Real)
            or not (np.isfinite(self.duration) and self.duration > 0)
        ):
            raise ScenarioError(f"duration must be a positive number of seconds, got {self.duration!r}.")
        obstacles = tuple(check_polygon(poly, f"obstacles[{o}]") for o, poly in enumerate(self.obstacles))
        for o, poly in enumerate(obstacles):
            _check_magnitude(f"obstacles[{o}]", np.asarray(poly))
        object.__setattr__(self, "obstacles", obstacles)
        for name in ("deltas", "epsilons"):
            value = getattr(self, name)
            if value is not None:
                arr = _as_array(name, np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)), (n,))
                if np.any((arr <= 0.0) | (arr >= 0.5)):
                    raise ScenarioError(f"{name} must be risk bounds in (0, 0.5), got {arr.tolist()}.")
                object.__setattr__(self, name, arr)
        for name in ("v_max", "u_max"):
            value = getattr(self, name)
            if value is not None:
                arr = _as_array(name, np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)), (n,))
                if np.any(arr <= 0.0):
                    raise ScenarioError(f"{name} must be > 0 for every agent, got {arr.tolist()}.")
                object.__setattr__(self, name, arr)
        object.__setattr__(self, "planner", dict(self.planner))
        if (
            isinstance(self.noise, bool)
            or not isinstance(self.noise, numbers.Real)
            or not (np.isfinite(self.noise) and self.noise > 0)
        ):
            raise ScenarioError(f"noise (the scale of W) must be a finite number > 0, got {self.noise!r}.")
        for o, poly in enumerate(obstacles):
            for what, points in (("starts", self.starts), ("goals", self.goals)):
                clear = signed_distance(points, poly) - self.radii
                # touching within round-off is not inside; the edge and corner rows decide below
                if np.any(clear < -_TOUCH):
                    i = int(np.argmin(clear))
                    raise ScenarioError(
                        f"agent {i}'s {what[:-1]} {points[i].tolist()} is inside obstacles[{o}] "
                        f"(clearance {clear[i]:.3f} m < 0 with radius {self.radii[i]} m)."
                    )
                # Clear, but in the band by a corner that no edge or corner row covers: the
                # planner's polygon group could never hold there (`jvo.obstacles`).
                rows = row_clearance(points, poly, self.radii)
                if np.any(rows < 0.0):
                    i = int(np.argmin(rows))
                    raise ScenarioError(
                        f"agent {i}'s {what[:-1]} {points[i].tolist()} is clear of obstacles[{o}] "
                        f"(clearance {clear[i]:.3f} m with radius {self.radii[i]} m) but satisfies "
                        f"none of its edge or corner rows (best row {rows[i]:.3g} m < 0), so the "
                        "planner could never accept it; move it away from the corner (a distance "
                        f"of {band_limit(poly, self.radii[i]).max():.3f} m from it always suffices)."
                    )
        check_run(n, 1)  # the pairwise arrays below, and any planner, are quadratic in n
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
        """The team size n."""
        return self.starts.shape[0]

    @property
    def initial_states(self) -> np.ndarray:
        """(n, 4) float64 [m, m, m/s, m/s]: the starts at rest."""
        return np.concatenate([self.starts, np.zeros_like(self.starts)], axis=1)

    @property
    def references(self) -> np.ndarray:
        """(n, 4) float64: the reference states ``[goal_x, goal_y, 0, 0]`` of SPEC §2."""
        return np.concatenate([self.goals, np.zeros_like(self.goals)], axis=1)

    def params(self, base=None, **overrides):
        """The planner parameters of this scenario: ``base`` (default `jvo.Params()`) with the
        scenario's ``planner`` overrides, then ``overrides``, and W scaled by ``noise``.

        Raises:
            ScenarioError: an override is not a valid `jvo.Params` field or value.
        """
        from ..params import Params

        base = Params() if base is None else base
        changes = {**self.planner, **overrides}
        try:
            params = base.replace(**changes)
        except (TypeError, ParamsError) as exc:
            raise ScenarioError(f"scenario {self.name!r}: invalid planner parameters: {exc}") from exc
        if self.noise != 1.0:
            params = params.replace(W=np.asarray(params.W) * self.noise)
        return params

    def replace(self, **changes) -> Scenario:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


def circle_task(n: int) -> dict:
    """The paper's antipodal-circle task for ``n`` agents, as `antipodal_circle` arguments plus
    the horizon: the 20-agent circle (R 10 m, r 0.1 m, N 25, 12.5 s) for n >= 10, else the
    4/6-agent comparison task (R 4 m, r 0.2 m, N 20, 5 s).

    Returns:
        dict with ``radius`` [m], ``agent_radius`` [m], ``horizon`` (steps) and ``duration`` [s].
    """
    if n >= 10:
        return dict(radius=10.0, agent_radius=0.1, horizon=25, duration=12.5)
    return dict(radius=4.0, agent_radius=0.2, horizon=20, duration=5.0)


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


CORRIDOR_DESCRIPTION = """The paper's narrow-corridor task (the paper gives no map; this one is ours).
One agent flies from (0, 0) to (0, 10) m. Between y = 4.5 and 6.5 m the way is a 1.3 m wide corridor
(x from -1.55 to -0.25 m, 6.5 agent radii) between two convex blocks. The right block covers the
straight line x = 0, and its slanted faces (a funnel, 1.5 m rise over 1.75 m) lead the agent in
and out. The goal pulls the agent against the right wall all the way through, so the clearance it
keeps there is the chance tightening of that edge: it grows as the risk bound ε falls.
Run: jvo run scenarios/corridor.toml --epsilon 0.1,0.01,0.001"""


def corridor(width: float = 1.3, wall: float = -0.25, agent_radius: float = 0.2) -> Scenario:
    """The narrow-corridor map of ``scenarios/corridor.toml`` (see its description).

    Args:
        width: corridor width [m] between the blocks (1.3 m).
        wall: x [m] of the right block's corridor face; the straight path x = 0 is blocked
            when ``wall < agent_radius`` (−0.25 m).
        agent_radius: r [m] (0.2 m).

    Returns:
        A one-agent `Scenario` named ``corridor``, N = 20, 8 s.
    """
    if not width > 2 * agent_radius:
        raise ScenarioError(f"width must exceed the agent's diameter {2 * agent_radius} m, got {width}.")
    left = [[-4.0, 3.5], [wall - width, 4.5], [wall - width, 6.5], [-4.0, 7.5]]
    right = [[1.5, 3.0], [3.0, 3.0], [3.0, 8.0], [1.5, 8.0], [wall, 6.5], [wall, 4.5]]
    return Scenario(
        starts=[[0.0, 0.0]],
        goals=[[0.0, 10.0]],
        radii=[agent_radius],
        obstacles=(np.array(left), np.array(right)),
        name="corridor",
        duration=8.0,
        planner={"horizon": 20},
        description=CORRIDOR_DESCRIPTION,
    )


def random_team(
    n: int,
    seed: int = 0,
    extent: float = 5.0,
    agent_radius: float = 0.2,
    *,
    separation: float = 1.0,
    obstacles=(),
    duration: float = 8.0,
) -> Scenario:
    """``n`` agents with random starts and goals in the square ``[-extent, extent]²``.

    Starts are pairwise at least ``separation`` [m] apart, and so are goals. Points whose disc
    meets an obstacle are redrawn. Draws are deterministic from ``seed`` (numpy's PCG64).

    Args:
        n: the team size.
        seed: the random seed.
        extent: [m] half-width of the square.
        agent_radius: [m] the radius of every agent.
        separation: [m] the least distance between two starts, and between two goals.
        obstacles: (m, 2) float64 [m] CCW convex polygons, avoided by every start and goal disc.
        duration: [s] the scenario's simulated time.

    Raises:
        ScenarioError: no placement was found in 10,000 draws per point (the square is too
            crowded for ``n`` and ``separation``).
    """
    if int(n) != n or n < 1:
        raise ScenarioError(f"n must be a positive integer, got {n}.")
    if separation < 2 * agent_radius:
        raise ScenarioError(f"separation must be >= 2 r = {2 * agent_radius} m, got {separation}.")
    rng = np.random.default_rng(seed)
    polys = [check_polygon(p, f"obstacles[{o}]") for o, p in enumerate(obstacles)]

    def draw() -> np.ndarray:
        pts: list[np.ndarray] = []
        for _ in range(n):
            for _ in range(10_000):
                p = rng.uniform(-extent, extent, 2)
                if all(np.linalg.norm(p - q) >= separation for q in pts) and all(
                    signed_distance(p, poly) >= agent_radius
                    and row_clearance(p, poly, agent_radius) >= 0.0  # what the Scenario checks
                    for poly in polys
                ):
                    pts.append(p)
                    break
            else:
                raise ScenarioError(
                    f"could not place {n} points {separation} m apart in the "
                    f"{2 * extent} m square; enlarge extent or lower separation."
                )
        return np.array(pts)

    return Scenario(
        starts=draw(),
        goals=draw(),
        radii=np.full(n, float(agent_radius)),
        obstacles=tuple(polys),
        name=f"random{n}_seed{seed}",
        duration=duration,
    )
