"""A closed-loop study as a grid: scenario × planner × noise scale × parameter values × seeds.

Every run is independent and deterministic from (study seed, run id): its noise seed is a hash
of the study seed, the scenario, the noise scale, the number of steps and the run index — not
of the planner or the swept parameters, so every planner and parameter value of a grid meets
the same noise realisations (common random numbers: differences between them are not noise).
Run ids derive from the resolved specification (`StudySpec.resolve`, ``jvo.study._spec``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from pathlib import Path
from typing import Any

__all__ = ["Config", "StudySpec", "Task", "resolve_scenario", "run_seed", "scenario_file"]

_CIRCLE = re.compile(r"^circle(\d+)$")


def _digest(text: str, n: int = 12) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:n]


def scenario_file(spec: str) -> Path | None:
    """The scenario file ``spec`` names (see `resolve_scenario`), or None for a built-in name."""
    path = Path(spec)
    candidates = (
        [path]
        if path.suffix == ".toml"
        else [
            Path.cwd() / "scenarios" / f"{spec}.toml",
            Path(__file__).resolve().parents[2] / "scenarios" / f"{spec}.toml",
        ]
    )
    return next((c for c in candidates if c.is_file()), None)


def resolve_scenario(spec: str):
    """The `jvo.Scenario` named by ``spec``: a TOML path, a shipped name (``scenarios/NAME.toml``
    of the working directory or the source tree), or ``circleN`` (the paper's circle task).

    Returns:
        (scenario, has_file_params): has_file_params is True for scenario files (their
        ``Scenario.params`` carries the planner settings).
    """
    from .. import scenarios
    from .._errors import ScenarioError

    path = scenario_file(spec)
    if path is not None:
        return scenarios.load(path), True
    if Path(spec).suffix == ".toml":
        raise ScenarioError(f"scenario file {spec!r} not found.")
    m = _CIRCLE.match(spec)
    if m:
        from ..cli import _circle_defaults

        n = int(m.group(1))
        d = _circle_defaults(n)
        scen = scenarios.antipodal_circle(n, d["radius"], d["agent_radius"], duration=d["duration"])
        return scen, False
    raise ScenarioError(
        f"unknown scenario {spec!r}: give a .toml path, a file name under scenarios/, or circleN."
    )


@dataclasses.dataclass(frozen=True)
class Config:
    """One cell of the grid.

    scenario: a scenario name or path (see `resolve_scenario`); planner: a `jvo.registry` name;
    noise: the scale of W (plant and planner); params: sorted ``(field, value)`` overrides of
    `jvo.Params`; steps: control steps per run (None: the scenario's duration / tau).
    """

    scenario: str
    planner: str
    noise: float = 1.0
    params: tuple[tuple[str, Any], ...] = ()
    steps: int | None = None

    @property
    def key(self) -> str:
        """Canonical JSON of the configuration (what makes two runs comparable)."""
        return json.dumps(
            {
                "scenario": self.scenario,
                "planner": self.planner,
                "noise": float(self.noise),
                "params": [list(p) for p in self.params],
                "steps": self.steps,
            },
            sort_keys=True,
        )

    @property
    def id(self) -> str:
        """12 hex characters of the key's SHA-256: names the cell within a grid. Its runs are
        named by the resolved configuration id instead (`Cell.id`), which also covers the study
        seed, the scenario's contents, the resolved `jvo.Params` and the code version."""
        return _digest(self.key)

    def build(self):
        """(scenario, params, steps) of this configuration."""
        from .. import Params

        scen, from_file = resolve_scenario(self.scenario)
        base = Params.paper() if self.planner == "paper" else Params()
        overrides = dict(self.params)
        if from_file:
            params = scen.params(base, **overrides)
        else:
            from ..cli import _circle_defaults

            overrides.setdefault("horizon", _circle_defaults(scen.n_agents)["horizon"])
            params = base.replace(**overrides)
        if self.noise != 1.0:
            params = params.replace(W=params.W * float(self.noise))
        steps = self.steps if self.steps is not None else max(1, round(scen.duration / params.tau))
        return scen, params, int(steps)


def run_seed(study_seed: int, config: Config, run_index: int) -> int:
    """The noise seed of run ``run_index`` of ``config``: common to planners and parameters."""
    text = json.dumps([int(study_seed), config.scenario, float(config.noise), config.steps, int(run_index)])
    return int(hashlib.sha256(text.encode()).hexdigest()[:8], 16) & 0x7FFFFFFF


@dataclasses.dataclass(frozen=True)
class Task:
    """A batch of runs of one configuration (advanced in lockstep by one worker).

    config_id: the resolved configuration id of ``config`` (`Cell.id`); study_config_id: the
    study configuration id (`ResolvedSpec.id`). Build tasks with `StudySpec.tasks`.
    """

    config: Config
    run_indices: tuple[int, ...]
    seeds: tuple[int, ...]
    study_seed: int
    config_id: str
    study_config_id: str

    @property
    def run_ids(self) -> tuple[str, ...]:
        """``<config id>-<run index>`` of each run."""
        return tuple(f"{self.config_id}-{r:05d}" for r in self.run_indices)

    @property
    def name(self) -> str:
        """The task's part name: configuration id, first and last run index."""
        return f"{self.config_id}-{self.run_indices[0]:05d}-{self.run_indices[-1]:05d}"


@dataclasses.dataclass(frozen=True)
class StudySpec:
    """The grid of a study.

    scenarios, planners: names; noise: W scales; grid: ``(field, values)`` pairs of `jvo.Params`
    overrides, crossed; fixed: ``(field, value)`` overrides of every configuration; runs: runs
    per configuration (run indices 0..runs-1); seed: the study seed; steps: control steps per
    run (None: each scenario's duration); batch_size: runs per lockstep batch (one task).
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
        from ._spec import resolve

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
