"""The full specification of a study: what its rows depend on, recorded in ``DIR/study.json``.

A `StudySpec` names scenarios and parameters; resolving it (`StudySpec.resolve`) fixes what the
names meant when the runs were made:

- the study seed and the grid (scenarios, planners, noise scales, swept and fixed parameters,
  steps);
- each scenario's SHA-256: of the file's bytes for a scenario file, of its resolved definition
  (starts, goals, radii, obstacles, ...) for a built-in name like ``circle6``;
- each configuration's resolved `jvo.Params` (defaults included, W scaled by the noise) and
  number of steps;
- the code version (`code_version`: ``jvo.__version__`` and a hash of the ``jvo`` and ``bnb``
  source files, so two commits of one release differ).

The SHA-256 of that record is the study configuration id (``runs`` and ``batch_size`` are left
out: more runs or other batches give the same rows). Every run id derives from it, so rows of two
configurations can never be taken for each other: a resumed study skips only runs of its own
configuration, and the summary groups by configuration.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from ._grid import Config, Task, run_seed, scenario_file

__all__ = ["Cell", "ResolvedSpec", "StudySpec", "code_version", "differences", "resolve"]

_RESULT_FREE = ("runs", "batch_size")
"""Spec fields that do not change any row (left out of the configuration id)."""

_SPEC_LABELS = {
    "seed": "study seed",
    "scenarios": "scenarios",
    "planners": "planners",
    "noise": "noise scales",
    "grid": "swept parameters (--param)",
    "fixed": "fixed parameters (--set, --horizon)",
    "steps": "steps",
}


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@functools.cache
def _source_hash() -> str:
    """SHA-256 of every ``.py`` file of the ``jvo`` and ``bnb`` packages (paths and bytes), read
    once per process: the code it loaded, not later edits on disk."""
    import bnb
    import jvo

    h = hashlib.sha256()
    for package in (jvo, bnb):
        root = Path(package.__file__).resolve().parent
        for path in sorted(root.rglob("*.py")):
            h.update(f"{package.__name__}/{path.relative_to(root).as_posix()}\0".encode())
            h.update(path.read_bytes())
            h.update(b"\0")
    return h.hexdigest()


def code_version() -> str:
    """``jvo.__version__`` plus 12 hex characters of the source hash: ``0.1.0+src.1a2b3c4d5e6f``.

    The hash covers every ``.py`` file of ``jvo`` and ``bnb``, so it changes with any edit of the
    code (a version string alone stays the same between commits), installed or not. It is taken
    once per process; study workers compare theirs with the client's.
    """
    from .. import __version__

    return f"{__version__}+src.{_source_hash()[:12]}"


def _jsonable(x):
    """``x`` as plain JSON data: arrays as nested lists, dataclasses as dicts, enums as values."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: _jsonable(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, enum.Enum):
        return _jsonable(x.value)
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    return repr(x)


def _canonical(x) -> str:
    return json.dumps(x, sort_keys=True, separators=(",", ":"))


def _scenario_record(name: str, scenario) -> dict:
    path = scenario_file(name)
    if path is None:
        return {"source": "built-in", "sha256": _sha256(_canonical(_jsonable(scenario)).encode())}
    return {"source": str(path.resolve()), "sha256": _sha256(path.read_bytes())}


@dataclasses.dataclass(frozen=True, eq=False)
class Cell:
    """One configuration of a resolved study.

    Attributes:
        config: the grid cell (`Config`).
        id: its configuration id, 12 hex characters of the SHA-256 of the study configuration id
            and the cell's key (the prefix of its run ids).
        scenario: the `jvo.Scenario` its runs use.
        params: the `jvo.Params` its runs use.
        steps: the control steps of each run.
    """

    config: Config
    id: str
    scenario: object
    params: object
    steps: int


@dataclasses.dataclass(frozen=True, eq=False)
class ResolvedSpec:
    """A `StudySpec` with everything its rows depend on fixed (see the module docstring).

    Attributes:
        spec: the grid.
        record: the JSON record kept in ``study.json`` (``id``, ``spec``, ``code_version``,
            ``scenarios``, ``cells``).
        cells: one `Cell` per configuration, in grid order.
    """

    spec: StudySpec
    record: dict
    cells: tuple[Cell, ...]

    @property
    def id(self) -> str:
        """The study configuration id (12 hex characters)."""
        return self.record["id"]

    def tasks(self, done: set[str] = frozenset()) -> list[Task]:
        """Batches of the runs not in ``done`` (run ids), ``spec.batch_size`` runs each.

        Ordered round-robin over configurations (every configuration's first batch, then every
        second batch, ...), so a study stopped early has comparable counts in every cell.
        """
        spec = self.spec
        per_cell = []
        for cell in self.cells:
            todo = [r for r in range(spec.runs) if f"{cell.id}-{r:05d}" not in done]
            per_cell.append(
                [
                    Task(
                        cell.config,
                        idx,
                        tuple(run_seed(spec.seed, cell.config, r) for r in idx),
                        int(spec.seed),
                        cell.id,
                        self.id,
                    )
                    for idx in (
                        tuple(todo[a : a + spec.batch_size]) for a in range(0, len(todo), spec.batch_size)
                    )
                ]
            )
        depth = max((len(t) for t in per_cell), default=0)
        return [tasks[b] for b in range(depth) for tasks in per_cell if b < len(tasks)]


def resolve(spec: StudySpec) -> ResolvedSpec:
    """Resolve ``spec``: load its scenarios, build every configuration's parameters, hash them.

    Raises:
        ScenarioError, ParamsError: a scenario or a parameter value of the grid is invalid.
    """
    built = [(config, *config.build()) for config in spec.configs()]
    scenarios = {}
    for config, scenario, _, _ in built:
        if config.scenario not in scenarios:
            scenarios[config.scenario] = _scenario_record(config.scenario, scenario)
    cells = [
        {
            "scenario": c.scenario,
            "planner": c.planner,
            "noise": float(c.noise),
            "params": dict(c.params),
            "steps": c.steps,
            "resolved_steps": int(steps),
            "resolved_params": _jsonable(params),
        }
        for c, _, params, steps in built
    ]
    spec_dict = spec.to_dict()
    body = json.loads(
        json.dumps(
            {
                "spec": {k: v for k, v in spec_dict.items() if k not in _RESULT_FREE},
                "code_version": code_version(),
                "scenarios": scenarios,
                "cells": cells,
            }
        )
    )
    config_id = _sha256(
        _canonical({**body, "scenarios": {k: v["sha256"] for k, v in body["scenarios"].items()}}).encode()
    )[:12]
    record = {"id": config_id, **body, "spec": json.loads(json.dumps(spec_dict))}
    resolved = tuple(
        Cell(config, _sha256(f"{config_id}\0{config.key}".encode())[:12], scenario, params, steps)
        for config, scenario, params, steps in built
    )
    return ResolvedSpec(spec=spec, record=record, cells=resolved)


def _show(value) -> str:
    return "none" if value is None else json.dumps(value)


def _flat(params: dict) -> dict:
    """Resolved parameters with the groups' fields by dotted name (``solver.time_budget``)."""
    from ..params import GROUPS

    out = {}
    for name, value in params.items():
        if name in GROUPS and isinstance(value, dict):
            out.update({f"{name}.{k}": v for k, v in value.items()})
        else:
            out[name] = value
    return out


def _cell_key(cell: dict) -> str:
    return _canonical([cell[k] for k in ("scenario", "planner", "noise", "params", "steps")])


def differences(old: dict, new: dict, where: str) -> list[str]:
    """What differs between two study records, one ``"what: A in WHERE, B requested"`` each.

    ``runs`` and ``batch_size`` are not compared (they change no row).

    Args:
        old: the record kept in the study folder (`ResolvedSpec.record`).
        new: the record of the study requested.
        where: how the messages name the folder.

    Returns:
        One line per difference; empty when the records agree.
    """
    out = []

    def diff(label, a, b):
        if a != b:
            out.append(f"{label}: {_show(a)} in {where}, {_show(b)} requested")

    old_spec, new_spec = old.get("spec", {}), new["spec"]
    for key, label in _SPEC_LABELS.items():
        diff(label, old_spec.get(key), new_spec.get(key))
    diff("code version", old.get("code_version"), new["code_version"])
    if "scenarios" not in old:
        out.append(f"{where} records no scenario hashes or resolved parameters (an older jvo wrote it)")
    else:
        for name, s in new["scenarios"].items():
            o = old["scenarios"].get(name)
            if o is not None:
                what = "its file" if s["source"] != "built-in" else "its definition"
                diff(f"scenario {name} (sha256 of {what})", o["sha256"][:16], s["sha256"][:16])
        old_cells = {_cell_key(c): c for c in old.get("cells", ())}
        seen = set()
        for c in new["cells"]:
            o = old_cells.get(_cell_key(c))
            if o is None:
                continue
            if o["resolved_steps"] != c["resolved_steps"]:
                seen.add(("steps of each run", _show(o["resolved_steps"]), _show(c["resolved_steps"])))
            old_params, new_params = _flat(o["resolved_params"]), _flat(c["resolved_params"])
            for field in sorted(set(old_params) | set(new_params)):
                a, b = old_params.get(field), new_params.get(field)
                if a != b:
                    seen.add((f"jvo.Params.{field}", _show(a), _show(b)))
        out.extend(f"{label}: {a} in {where}, {b} requested" for label, a, b in sorted(seen, key=str))
    if not out:
        out.append(f"configuration id: {old.get('id')} in {where}, {new['id']} requested")
    return out


@dataclasses.dataclass(frozen=True)
class StudySpec:
    """The grid of a study.

    Attributes:
        scenarios: scenario names or paths (`resolve_scenario`).
        planners: `jvo.registry` names.
        noise: scales of W.
        grid: ``(field, values)`` pairs of `jvo.Params` overrides, crossed (a group's fields by
            dotted name, ``"solver.time_budget"``).
        fixed: ``(field, value)`` overrides of every configuration.
        runs: runs per configuration (run indices 0..runs-1).
        seed: the study seed.
        steps: control steps per run (None: each scenario's duration).
        batch_size: runs per lockstep batch (one task).
    """

    scenarios: tuple[str, ...]
    planners: tuple[str, ...] = ("ours",)
    noise: tuple[float, ...] = (1.0,)
    grid: tuple[tuple[str, tuple], ...] = ()
    fixed: tuple[tuple[str, Any], ...] = ()
    runs: int = 10
    seed: int = 0
    steps: int | None = None
    batch_size: int = 4

    def __post_init__(self):
        from .._errors import ParamsError

        if int(self.runs) != self.runs or self.runs < 1:
            raise ParamsError(f"runs must be a positive integer, got {self.runs!r}.")
        if int(self.batch_size) != self.batch_size or self.batch_size < 1:
            raise ParamsError(f"batch_size must be a positive integer, got {self.batch_size!r}.")
        if not self.scenarios or not self.planners or not self.noise:
            raise ParamsError("a study needs at least one scenario, planner and noise scale.")
        for s in self.noise:
            if not float(s) > 0:
                raise ParamsError(f"noise scales must be > 0, got {s!r}.")

    def configs(self) -> list[Config]:
        """Every configuration, in grid order (scenario, planner, noise, then the grid)."""
        import itertools

        names = [name for name, _ in self.grid]
        cells = list(itertools.product(*(values for _, values in self.grid))) or [()]
        out = []
        for scen, planner, noise, cell in itertools.product(self.scenarios, self.planners, self.noise, cells):
            params = dict(self.fixed)
            params.update(zip(names, cell, strict=True))
            out.append(Config(scen, planner, float(noise), tuple(sorted(params.items())), self.steps))
        return out

    def resolve(self):
        """The resolved specification (`jvo.study.ResolvedSpec`): scenarios loaded and hashed,
        parameters built, the code version and the configuration ids fixed."""
        return resolve(self)

    def tasks(self, done: set[str] = frozenset()) -> list[Task]:
        """Batches of the runs not in ``done`` (run ids): `ResolvedSpec.tasks` of `resolve`."""
        return self.resolve().tasks(done)

    def to_dict(self) -> dict:
        """The spec as JSON data (`from_dict` reads it back)."""
        d = dataclasses.asdict(self)
        d["grid"] = [[k, list(v)] for k, v in self.grid]
        d["fixed"] = [list(p) for p in self.fixed]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> StudySpec:
        """The spec of a `to_dict` record."""
        d = dict(d)
        for k in ("scenarios", "planners", "noise"):
            d[k] = tuple(d[k])
        d["grid"] = tuple((k, tuple(v)) for k, v in d.get("grid", ()))
        d["fixed"] = tuple((k, v) for k, v in d.get("fixed", ()))
        return cls(**d)
