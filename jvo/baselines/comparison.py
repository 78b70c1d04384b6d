"""Several planners on the same scenario and seeds: runs, SPEC §9 metrics and one table.

A planner *spec* is a registry name with optional keyword options, ``"name:key=value;key=value"``
(values are Python literals, else strings), e.g. ``"pbmpc:d_safe=0.5;chance=True"``; the whole
spec is the row's label. `compare` runs every spec on every seed with `jvo.simulate` and the same
noise (the noise derives from the seed alone), and `table_markdown` writes the table of
``jvo compare``.
"""

from __future__ import annotations

import ast
import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np

from .._errors import ParamsError
from ..metrics import summarize
from ..params import Params
from ..registry import PLANNER_NAMES, make_planner
from ..scenarios import Scenario
from ..simulate import Run, simulate

__all__ = ["Comparison", "compare", "parse_spec", "table_markdown", "table_rows"]


def parse_spec(spec: str) -> tuple[str, dict]:
    """``"pbmpc:d_safe=0.5;chance=True"`` -> ``("pbmpc", {"d_safe": 0.5, "chance": True})``."""
    name, _, rest = spec.partition(":")
    name = name.strip()
    if name not in PLANNER_NAMES:
        raise ParamsError(f"unknown planner {name!r} in {spec!r}; choose one of {PLANNER_NAMES}.")
    options = {}
    for item in filter(None, (s.strip() for s in rest.split(";"))):
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise ParamsError(f"planner option {item!r} in {spec!r} must read key=value.")
        try:
            options[key.strip()] = ast.literal_eval(value.strip())
        except (ValueError, SyntaxError):
            options[key.strip()] = value.strip()
    return name, options


@dataclasses.dataclass(frozen=True, eq=False)
class Comparison:
    """Runs and metrics of several planners: ``runs[label][s]`` and ``metrics[label][s]`` for the
    s-th seed of ``seeds``; ``labels`` in the order given."""

    labels: tuple
    seeds: tuple
    runs: dict
    metrics: dict

    def first_runs(self) -> dict:
        """label -> the run of the first seed (what the comparison figures draw)."""
        return {label: self.runs[label][0] for label in self.labels}


def compare(
    scenario: Scenario,
    planners: Sequence[str],
    params: Params | Mapping[str, Params],
    seeds: Sequence[int] = (0,),
    steps: int | None = None,
    *,
    progress: bool = False,
) -> Comparison:
    """Run every planner spec on ``scenario`` for every seed.

    Args:
        scenario: the task (all planners get the same starts, goals and radii).
        planners: specs (see the module docstring), e.g. ``["ours", "vo", "pbmpc", "orca"]``.
        params: one `jvo.Params` for all, or a mapping planner name -> params (e.g. ``"paper"``
            -> `jvo.Params.paper`); horizon, bounds and noise should agree for a fair comparison.
        seeds: run seeds (noise); every planner sees the same noise for the same seed.
        steps: control steps (default ``scenario.duration / tau``).
        progress: progress bars (tqdm).
    """
    labels = tuple(planners)
    if len(set(labels)) != len(labels):
        raise ParamsError(f"planner specs must be distinct, got {labels}.")
    runs, metrics = {}, {}
    for label in labels:
        name, options = parse_spec(label)
        p = params[name] if isinstance(params, Mapping) else params
        n_steps = steps if steps is not None else max(1, round(scenario.duration / p.tau))
        planner = make_planner(name, p, scenario, **options)
        runs[label], metrics[label] = [], []
        for seed in seeds:
            run = simulate(scenario, planner, steps=n_steps, seed=int(seed), progress=progress)
            run.info["planner_spec"] = label
            runs[label].append(run)
            metrics[label].append(summarize(run, scenario))
    return Comparison(labels=labels, seeds=tuple(int(s) for s in seeds), runs=runs, metrics=metrics)


def _pool(values, how):
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return how(vals) if vals else None


def table_rows(comparison: Comparison) -> list[dict]:
    """One JSON-able row per planner, aggregated over seeds.

    Keys: ``planner``; ``runs``; ``safe``, ``reached``, ``success`` (counts); ``min_distance``
    (worst over seeds) and ``min_distance_mean`` [m]; ``mean_squared_jerk`` of the applied
    inputs, ``msj_commands_raw`` and ``msj_commands_tracked`` (velocity-command planners,
    `jvo.metrics.command_smoothness`), means over seeds [m²/s⁶]; ``path_length_ratio`` (mean);
    ``soft_steps`` (mean); ``time_ms_median``, ``time_ms_p90`` over all agent-steps of all seeds.
    """
    rows = []
    for label in comparison.labels:
        ms = comparison.metrics[label]
        runs: list[Run] = comparison.runs[label]
        cs = [m["command_smoothness"] for m in ms]
        times = 1e3 * np.concatenate([np.ravel(r.solve_time) for r in runs])
        rows.append(
            {
                "planner": label,
                "runs": len(ms),
                "safe": sum(m["safe"] for m in ms),
                "reached": sum(m["reached"] for m in ms),
                "success": sum(m["success"] for m in ms),
                "min_distance": _pool([m["min_distance"] for m in ms], min),
                "min_distance_mean": _pool([m["min_distance"] for m in ms], np.mean),
                "mean_squared_jerk": _pool([m["mean_squared_jerk"] for m in ms], np.mean),
                "msj_commands_raw": _pool([c["raw"]["mean_squared_jerk"] for c in cs if c], np.mean),
                "msj_commands_tracked": _pool([c["tracked"]["mean_squared_jerk"] for c in cs if c], np.mean),
                "path_length_ratio": _pool([m["path_length_ratio"] for m in ms], np.mean),
                "soft_steps": float(np.mean([m["soft_steps"] for m in ms])),
                "time_ms_median": float(np.median(times)) if times.size else None,
                "time_ms_p90": float(np.percentile(times, 90)) if times.size else None,
            }
        )
    return rows


def _f(x, spec):
    return "n/a" if x is None else format(float(x), spec)


def table_markdown(comparison: Comparison) -> str:
    """The comparison table in Markdown (see `table_rows` for the columns)."""
    k = len(comparison.seeds)
    head = (
        "| planner | safe | reached | min distance [m] worst / mean | mean sq. jerk, applied "
        "[m²/s⁶] | commands raw | commands through the limited double integrator | "
        "path / straight | soft steps | time per agent-step [ms] median / p90 |\n"
        "|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for r in table_rows(comparison):
        lines.append(
            f"| {r['planner']} | {r['safe']}/{k} | {r['reached']}/{k} | "
            f"{_f(r['min_distance'], '.3f')} / {_f(r['min_distance_mean'], '.3f')} | "
            f"{_f(r['mean_squared_jerk'], '.4g')} | {_f(r['msj_commands_raw'], '.4g')} | "
            f"{_f(r['msj_commands_tracked'], '.4g')} | {_f(r['path_length_ratio'], '.3f')} | "
            f"{r['soft_steps']:.1f} | {_f(r['time_ms_median'], '.3f')} / "
            f"{_f(r['time_ms_p90'], '.3f')} |"
        )
    return head + "\n".join(lines) + "\n"
