"""Scenarios: the agents' starts, goals and radii, and static polygon obstacles.

A scenario holds *what* the team must do; how it plans (horizon, risk bounds, ...) lives in
`jvo.Params`. Scenario files (TOML) are handled by `load` / `save` (see the obstacle issue).
"""

from __future__ import annotations

import dataclasses
import numbers
import os
import uuid
from pathlib import Path

import numpy as np

from ._errors import ParamsError, ScenarioError
from .limits import check_run
from .obstacles import band_limit, check_polygon, row_clearance, signed_distance

__all__ = ["Scenario", "antipodal_circle", "circle_task", "corridor", "load", "random_team", "save"]


MAX_COORDINATE = 1e6
"""[m] bound on every start, goal, radius and obstacle vertex: the quadratic cost of a farther
goal overflows float64 (near 1e154 m) and its round-off beats the solvers' tolerances long before."""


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
        deltas, epsilons: optional (n,) per-agent VO / obstacle risk bounds δ_i, ε_i in (0, 0.5)
            (default: ``Params.delta`` / ``Params.epsilon`` for every agent).
        v_max, u_max: optional (n,) per-agent velocity [m/s] and input [m/s²] bounds per axis
            (default: ``Params.v_max`` / ``Params.u_max``; `jvo.Planner` honours them, the
            baselines use the team-wide values).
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
                if np.any(clear < 0.0):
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
        from .params import Params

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


# ------------------------------------------------------------------------------------- files
_TOP_KEYS = {"name", "description", "duration", "planner", "noise", "agents", "circle", "obstacles"}
_AGENT_KEYS = {"start", "goal", "radius", "delta", "epsilon", "v_max", "u_max"}
_CIRCLE_KEYS = {"agents", "radius", "agent_radius", "phase"}
_OBSTACLE_KEYS = {"vertices", "parts", "name"}
_NOISE_KEYS = {"scale"}
_TEAM_WIDE = {"tau", "horizon", "model", "Q", "QN", "R", "W", "P"}


class _Reader:
    """Typed access to a parsed TOML table whose errors name the file and the key."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, key: str, problem: str):
        raise ScenarioError(f"{self.path}: {key}: {problem}")

    def keys(self, table, allowed: set, where: str) -> None:
        if not isinstance(table, dict):
            self.fail(where, f"expected a table, got {type(table).__name__}")
        unknown = sorted(set(table) - allowed)
        if unknown:
            self.fail(
                f"{where}.{unknown[0]}" if where else unknown[0],
                f"unknown key (allowed: {', '.join(sorted(allowed))})",
            )

    def number(
        self, table, key: str, where: str, default=None, positive=False, maximum: float = MAX_COORDINATE
    ) -> float:
        if key not in table:
            if default is None:
                self.fail(f"{where}{key}", "missing")
            return default
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
            self.fail(f"{where}{key}", f"expected a finite number, got {value!r}")
        if positive and value <= 0:
            self.fail(f"{where}{key}", f"must be > 0, got {value!r}")
        if abs(value) > maximum:
            self.fail(f"{where}{key}", f"must be at most {maximum:g} in magnitude, got {value!r}")
        return float(value)

    def points(self, value, key: str, count: int | None = None) -> np.ndarray:
        ok = isinstance(value, list) and all(
            isinstance(p, list)
            and len(p) == 2
            and all(isinstance(c, int | float) and not isinstance(c, bool) for c in p)
            for p in value
        )
        if not ok:
            self.fail(key, f"expected a list of [x, y] number pairs, got {value!r}")
        if count is not None and len(value) != count:
            self.fail(key, f"expected {count} points, got {len(value)}")
        arr = np.array(value, dtype=np.float64).reshape(-1, 2)
        if not np.all(np.isfinite(arr)) or (arr.size and np.abs(arr).max() > MAX_COORDINATE):
            self.fail(key, f"coordinates must be finite and within ±{MAX_COORDINATE:g} m, got {value!r}")
        return arr

    def point(self, value, key: str) -> np.ndarray:
        return self.points(
            [value]
            if isinstance(value, list)
            and len(value) == 2
            and all(isinstance(c, int | float) and not isinstance(c, bool) for c in value)
            else value,
            key,
            1,
        )[0]


def load(path) -> Scenario:
    """Read a scenario file (TOML).

    Schema (every key but the agents is optional; unknown keys are errors)::

        name = "corridor"                  # label of figures and tables (default: file stem)
        description = "..."                # free text: what the map is and why
        duration = 8.0                     # [s] default simulated time

        [planner]                          # jvo.Params overrides, e.g. horizon = 20, epsilon = 0.01
        [noise]
        scale = 1.0                        # W is scaled by this (plant and planner)

        [[agents]]                         # one table per agent ...
        start = [-5.0, 0.0]                # [m]
        goal = [5.0, 0.0]                  # [m]
        radius = 0.2                       # [m] (default 0.2)
        delta = 0.1                        # optional per-agent VO risk δ_i
        epsilon = 0.01                     # optional per-agent obstacle risk ε_i
        v_max = 3.0                        # optional per-agent bounds [m/s], [m/s²] per axis
        u_max = 5.0

        [circle]                           # ... or the antipodal circle instead of [[agents]]
        agents = 6
        radius = 4.0                       # [m] circle radius R
        agent_radius = 0.2                 # [m]

        [[obstacles]]                      # a convex polygon, vertices counter-clockwise [m] ...
        vertices = [[0, 0], [1, 0], [1, 1], [0, 1]]
        [[obstacles]]                      # ... or a non-convex one as a list of convex parts
        parts = [[[0, 0], [2, 0], [2, 1], [0, 1]], [[0, 1], [1, 1], [1, 3], [0, 3]]]

    Planner parameters are team-wide (one `jvo.Params`); per agent, start, goal, radius, δ_i, ε_i
    and the bounds v_max, u_max can differ (a per-agent key is given for every agent or none).

    Raises:
        ScenarioError: a message naming the file, the key and the problem.
    """
    import sys

    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib

    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: no such scenario file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the file: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        bom = raw[:2] in (b"\xff\xfe", b"\xfe\xff")
        raise ScenarioError(
            f"{path}: not UTF-8 text ({'a UTF-16 file' if bom else f'byte {exc.start}'}); TOML "
            "files are UTF-8: save it again as UTF-8"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    rd = _Reader(path)
    rd.keys(data, _TOP_KEYS, "")
    name = data.get("name", path.stem)
    if not isinstance(name, str):
        rd.fail("name", f"expected a string, got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        rd.fail("description", f"expected a string, got {description!r}")
    if ("agents" in data) == ("circle" in data):
        rd.fail("agents", "give either [[agents]] tables or one [circle] table")
    if "circle" in data:
        c = data["circle"]
        rd.keys(c, _CIRCLE_KEYS, "circle")
        n = c.get("agents")
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            rd.fail("circle.agents", f"expected a positive integer, got {n!r}")
        base = antipodal_circle(
            n,
            rd.number(c, "radius", "circle.", positive=True),
            rd.number(c, "agent_radius", "circle.", 0.2, positive=True),
            phase=rd.number(c, "phase", "circle.", 0.0),
        )
        starts, goals, radii = base.starts, base.goals, base.radii
        deltas = epsilons = v_max = u_max = None
    else:
        agents = data["agents"]
        if not isinstance(agents, list) or not agents:
            rd.fail("agents", "expected a non-empty array of [[agents]] tables")
        starts, goals, radii, d_list, e_list = [], [], [], [], []
        vm_list, um_list = [], []
        for i, a in enumerate(agents):
            where = f"agents[{i}]"
            rd.keys(a, _AGENT_KEYS | _TEAM_WIDE, where)
            team_wide = sorted(set(a) & _TEAM_WIDE)
            if team_wide:
                rd.fail(
                    f"{where}.{team_wide[0]}",
                    "planner parameters are team-wide: set them in "
                    "[planner] (per agent: start, goal, radius, delta, epsilon, v_max, u_max)",
                )
            for key in ("start", "goal"):
                if key not in a:
                    rd.fail(f"{where}.{key}", "missing")
            starts.append(rd.point(a["start"], f"{where}.start"))
            goals.append(rd.point(a["goal"], f"{where}.goal"))
            radii.append(rd.number(a, "radius", f"{where}.", 0.2, positive=True))
            d_list.append(rd.number(a, "delta", f"{where}.", np.nan))
            e_list.append(rd.number(a, "epsilon", f"{where}.", np.nan))
            vm_list.append(rd.number(a, "v_max", f"{where}.", np.nan, positive=True))
            um_list.append(rd.number(a, "u_max", f"{where}.", np.nan, positive=True))
        deltas, epsilons = np.array(d_list), np.array(e_list)
        v_max, u_max = np.array(vm_list), np.array(um_list)
        for label, arr in (("delta", deltas), ("epsilon", epsilons), ("v_max", v_max), ("u_max", u_max)):
            if np.isnan(arr).any() and not np.isnan(arr).all():
                rd.fail(
                    f"agents[{int(np.flatnonzero(np.isnan(arr))[0])}].{label}",
                    "give it for every agent or for none",
                )
        deltas, epsilons, v_max, u_max = (
            None if np.isnan(arr).all() else arr for arr in (deltas, epsilons, v_max, u_max)
        )
    obstacles = []
    raw_obstacles = data.get("obstacles", [])
    if not isinstance(raw_obstacles, list):
        rd.fail("obstacles", "expected an array of [[obstacles]] tables")
    for o, ob in enumerate(raw_obstacles):
        where = f"obstacles[{o}]"
        rd.keys(ob, _OBSTACLE_KEYS, where)
        if ("vertices" in ob) == ("parts" in ob):
            rd.fail(where, "give either vertices (a convex polygon) or parts (convex pieces)")
        parts = [ob["vertices"]] if "vertices" in ob else ob["parts"]
        if not isinstance(parts, list) or not parts:
            rd.fail(f"{where}.parts", "expected a non-empty list of vertex lists")
        for k, part in enumerate(parts):
            key = f"{where}.vertices" if "vertices" in ob else f"{where}.parts[{k}]"
            poly = rd.points(part, key)
            try:
                obstacles.append(check_polygon(poly, key))
            except ScenarioError as exc:
                raise ScenarioError(f"{path}: {exc}") from None
    planner = data.get("planner", {})
    rd.keys(planner, set(_params_fields()), "planner")
    noise = data.get("noise", {})
    rd.keys(noise, _NOISE_KEYS, "noise")
    try:
        scen = Scenario(
            starts=np.array(starts),
            goals=np.array(goals),
            radii=np.array(radii),
            obstacles=tuple(obstacles),
            name=name,
            duration=rd.number(data, "duration", "", 5.0, positive=True, maximum=np.inf),
            deltas=deltas,
            epsilons=epsilons,
            v_max=v_max,
            u_max=u_max,
            planner=planner,
            noise=rd.number(noise, "scale", "noise.", 1.0, positive=True),
            description=description,
        )
        scen.params()  # validates the [planner] table
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    return scen


def _params_fields() -> list[str]:
    from .params import Params

    return [f.name for f in dataclasses.fields(Params) if f.name != "model"]


def save(scenario: Scenario, path) -> Path:
    """Write ``scenario`` as a scenario file (TOML) that `load` reads back to an equal scenario.

    Agents are written as explicit ``[[agents]]`` tables (a ``[circle]`` is expanded). Returns
    the path.
    """
    import tomli_w

    path = Path(path)
    data: dict = {"name": scenario.name, "duration": float(scenario.duration)}
    if scenario.description:
        data["description"] = scenario.description
    if scenario.planner:
        data["planner"] = dict(scenario.planner)
    if scenario.noise != 1.0:
        data["noise"] = {"scale": float(scenario.noise)}
    agents = []
    for i in range(scenario.n_agents):
        a = {
            "start": scenario.starts[i].tolist(),
            "goal": scenario.goals[i].tolist(),
            "radius": float(scenario.radii[i]),
        }
        if scenario.deltas is not None:
            a["delta"] = float(scenario.deltas[i])
        if scenario.epsilons is not None:
            a["epsilon"] = float(scenario.epsilons[i])
        for key in ("v_max", "u_max"):
            if getattr(scenario, key) is not None:
                a[key] = float(getattr(scenario, key)[i])
        agents.append(a)
    data["agents"] = agents
    if scenario.obstacles:
        data["obstacles"] = [{"vertices": np.asarray(p).tolist()} for p in scenario.obstacles]
    _write_atomic(path, tomli_w.dumps(data).encode())
    return path


def _write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file of a unique name in the same folder,
    fsynced, then renamed over ``path`` (readers see the old file or the new one, never a part)."""
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
