"""Scenario files: `load` reads a TOML scenario (every error names the file and the key), `save`
writes one (atomically). The schema is in ``docs/scenarios.md``."""

from __future__ import annotations

import dataclasses
import os
import uuid
from pathlib import Path

import numpy as np

from .._errors import ScenarioError
from ..obstacles import check_polygon
from .model import MAX_COORDINATE, Scenario, antipodal_circle

__all__ = ["load", "save"]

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
        [planner.neighbours]               # jvo.Neighbours fields, e.g. rule = "knn", k = 4
        [planner.solver]                   # jvo.SolverOptions fields, e.g. time_budget = 0.05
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
    _check_planner(rd, planner)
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


def _check_planner(rd: _Reader, planner) -> None:
    """The keys of the ``[planner]`` table and of its group tables (``[planner.solver]``,
    ``[planner.neighbours]``): fields of earlier versions get the note of what replaced them."""
    from ..params import GROUPS, REMOVED_FIELDS, Params

    for name in sorted(set(planner) & set(REMOVED_FIELDS)) if isinstance(planner, dict) else ():
        rd.fail(f"planner.{name}", f"jvo.Params.{name} was {REMOVED_FIELDS[name]}")
    rd.keys(planner, {f.name for f in dataclasses.fields(Params) if f.name != "model"}, "planner")
    for name, cls in GROUPS.items():
        table = planner.get(name)
        if isinstance(table, dict):
            rd.keys(table, {f.name for f in dataclasses.fields(cls)}, f"planner.{name}")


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
