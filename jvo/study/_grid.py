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

__all__ = ["Config", "Task", "resolve_scenario", "run_seed", "scenario_file"]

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
        n = int(m.group(1))
        d = scenarios.circle_task(n)
        scen = scenarios.antipodal_circle(n, d["radius"], d["agent_radius"], duration=d["duration"])
        return scen, False
    raise ScenarioError(
        f"unknown scenario {spec!r}: give a .toml path, a file name under scenarios/, or circleN."
    )


@dataclasses.dataclass(frozen=True)
class Config:
    """One cell of the grid.

    Attributes:
        scenario: a scenario name or path (see `resolve_scenario`).
        planner: a `jvo.registry` name.
        noise: the scale of W (plant and planner).
        params: sorted ``(field, value)`` overrides of `jvo.Params`.
        steps: control steps per run (None: the scenario's duration / tau).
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
        from .. import Params, scenarios

        scen, from_file = resolve_scenario(self.scenario)
        base = Params.paper() if self.planner == "paper" else Params()
        overrides = dict(self.params)
        if from_file:
            params = scen.params(base, **overrides)
        else:
            overrides.setdefault("horizon", scenarios.circle_task(scen.n_agents)["horizon"])
            params = base.replace(**overrides)
        if self.noise != 1.0:
            params = params.replace(W=params.W * float(self.noise))
        steps = self.steps if self.steps is not None else max(1, round(scen.duration / params.tau))
        return scen, params, int(steps)


def run_seed(study_seed: int, config: Config, run_index: int) -> int:
    """The noise seed of run ``run_index`` of ``config``: common to planners and parameters.

    Args:
        study_seed: the study's seed.
        config: the grid cell (its scenario, noise and steps enter the seed).
        run_index: the run's index within the cell.

    Returns:
        A seed in ``[0, 2³¹)``.
    """
    text = json.dumps([int(study_seed), config.scenario, float(config.noise), config.steps, int(run_index)])
    return int(hashlib.sha256(text.encode()).hexdigest()[:8], 16) & 0x7FFFFFFF


@dataclasses.dataclass(frozen=True)
class Task:
    """A batch of runs of one configuration (advanced in lockstep by one worker).

    Build tasks with `StudySpec.tasks`.

    Attributes:
        config: the grid cell.
        run_indices: the runs' indices within the cell.
        seeds: their noise seeds (`run_seed`).
        study_seed: the study's seed.
        config_id: the resolved configuration id of ``config`` (`Cell.id`).
        study_config_id: the study configuration id (`ResolvedSpec.id`).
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
