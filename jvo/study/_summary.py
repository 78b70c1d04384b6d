"""Summary of a study's result table per configuration, as Markdown, and its figures."""

from __future__ import annotations

import json
import math

import numpy as np

from ..rollouts import wilson_interval

__all__ = ["format_markdown", "plot_min_distance", "plot_success", "summarize_table"]


def _f(x):
    return None if x is None or not math.isfinite(x) else float(x)


def summarize_table(table, confidence: float = 0.95) -> list[dict]:
    """One dict per configuration of a study table (pyarrow Table or list of row dicts).

    Rows are grouped by their resolved configuration id (``config_id``), so rows of two study
    configurations (another seed, scenario file, code version, ...: ``jvo.study._spec``) are
    never pooled, even where scenario, planner, noise and params read the same.

    Args:
        table: the study's rows (``runs.parquet``).
        confidence: the level of the Wilson intervals.

    Returns:
        One dict per configuration, with the keys:

            - ``config_id``, ``study_config_id``, ``scenario``, ``planner``, ``noise``, ``params``,
              ``runs``: the configuration and its number of runs;
            - ``success``, ``safe``, ``reached``: rates, each with Wilson ``*_low``/``*_high``
              intervals at ``confidence``;
            - ``collision_rate``: runs with a collision (the empirical collision risk per run), with
              its interval;
            - ``min_distance_mean``, ``min_distance_min`` [m]: over the successful runs (the paper's
              Table II convention), and ``min_distance_all`` [m] over all runs;
            - ``soft_steps_mean``;
            - ``first_step_slack_max``: the largest slack of an applied step over the runs (SPEC §6;
              inf when an agent braked; None when no row recorded it);
            - ``solve_ms_median`` (median of the runs' medians), ``solve_ms_p90`` (median of the
              runs' p90), ``solve_ms_max`` [ms];
            - ``time_limited_runs``;
            - ``deadlocked_runs``: runs with an agent stuck away from its goal
              (`jvo.metrics.deadlocks`), and ``deadlocked_rate`` over the runs that recorded it (both
              None when no row did: parts written before the column existed).
    """
    rows = table.to_pylist() if hasattr(table, "to_pylist") else list(table)
    groups: dict = {}
    for r in rows:
        groups.setdefault(r["config_id"], []).append(r)
    out = []
    for runs in groups.values():
        r0 = runs[0]
        n = len(runs)

        def rate(key, runs=runs, n=n):
            k = sum(bool(r[key]) for r in runs)
            lo, hi = wilson_interval(k, n, confidence)
            return k / n, float(lo), float(hi)

        s = {
            "config_id": r0["config_id"],
            "study_config_id": r0.get("study_config_id"),
            "scenario": r0["scenario"],
            "planner": r0["planner"],
            "noise": r0["noise"],
            "params": r0["params"],
            "runs": n,
        }
        for key in ("success", "safe", "reached"):
            s[key], s[f"{key}_low"], s[f"{key}_high"] = rate(key)
        k = sum(r["collisions"] > 0 for r in runs)
        lo, hi = wilson_interval(k, n, confidence)
        s["collision_rate"], s["collision_low"], s["collision_high"] = k / n, float(lo), float(hi)
        good = [r["min_distance"] for r in runs if r["success"] and r["min_distance"] is not None]
        every = [r["min_distance"] for r in runs if r["min_distance"] is not None]
        s["min_distance_mean"] = _f(np.mean(good)) if good else None
        s["min_distance_min"] = _f(np.min(good)) if good else None
        s["min_distance_all"] = _f(np.min(every)) if every else None
        s["soft_steps_mean"] = float(np.mean([r["soft_steps"] for r in runs]))
        first = [r.get("max_first_step_slack") for r in runs]
        first = [x for x in first if x is not None]
        s["first_step_slack_max"] = float(np.max(first)) if first else None  # inf: braked
        med = [r["solve_ms_median"] for r in runs if r["solve_ms_median"] is not None]
        p90 = [r["solve_ms_p90"] for r in runs if r["solve_ms_p90"] is not None]
        mx = [r["solve_ms_max"] for r in runs if r["solve_ms_max"] is not None]
        s["solve_ms_median"] = _f(np.median(med)) if med else None
        s["solve_ms_p90"] = _f(np.median(p90)) if p90 else None
        s["solve_ms_max"] = _f(np.max(mx)) if mx else None
        s["time_limited_runs"] = int(sum(r["time_limited_steps"] > 0 for r in runs))
        stuck = [r.get("n_deadlocked") for r in runs]
        stuck = [x for x in stuck if x is not None]
        s["deadlocked_runs"] = int(sum(x > 0 for x in stuck)) if stuck else None
        s["deadlocked_rate"] = s["deadlocked_runs"] / len(stuck) if stuck else None
        out.append(s)
    out.sort(key=lambda s: (s["scenario"], s["params"], s["noise"], s["planner"], s["study_config_id"] or ""))
    return out


def _fmt(x, spec=".3f"):
    return "–" if x is None else f"{x:{spec}}"


def format_markdown(summary: list[dict]) -> str:
    """The summary as a Markdown table (rates in %, distances in m, times in ms); the last
    column is the study configuration id (rows of two configurations are two rows)."""
    lines = [
        "| scenario | planner | noise | params | runs | success [%] (95% CI) | safe [%] "
        "| collision rate [%] (95% CI) "
        "| min distance mean / min [m] (successful) | soft steps | max first-step slack "
        "| solve ms median / p90 / max | deadlocked runs | configuration |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summary:
        params = ", ".join(f"{k}={v}" for k, v in json.loads(s["params"]).items()) or "–"
        lines.append(
            f"| {s['scenario']} | {s['planner']} | {s['noise']:g}W | {params} | {s['runs']} | "
            f"{100 * s['success']:.1f} ({100 * s['success_low']:.1f}–{100 * s['success_high']:.1f}) | "
            f"{100 * s['safe']:.1f} | "
            f"{100 * s['collision_rate']:.1f} ({100 * s['collision_low']:.1f}–"
            f"{100 * s['collision_high']:.1f}) | {_fmt(s['min_distance_mean'])} / "
            f"{_fmt(s['min_distance_min'])} | {s['soft_steps_mean']:.1f} | "
            f"{_fmt(s.get('first_step_slack_max'), '.3g')} | "
            f"{_fmt(s['solve_ms_median'], '.2f')} / {_fmt(s['solve_ms_p90'], '.2f')} / "
            f"{_fmt(s['solve_ms_max'], '.0f')} | {_fmt(s.get('deadlocked_runs'), 'd')} | "
            f"{s.get('study_config_id') or '–'} |"
        )
    return "\n".join(lines)


def _series(summary):
    """Lines over the noise scale: one per study configuration, scenario, planner and params."""
    series: dict = {}
    for s in summary:
        key = (s["scenario"], s["planner"], s["params"], s.get("study_config_id"))
        series.setdefault(key, []).append(s)
    for key in series:
        series[key].sort(key=lambda s: s["noise"])
    return series


def _labels(series) -> dict:
    n_configs = len({key[3] for key in series})
    labels = {}
    for key in series:
        scenario, planner, params, config = key
        extra = ", ".join(f"{k}={v}" for k, v in json.loads(params).items())
        tag = f" [{config or 'unrecorded'}]" if n_configs > 1 else ""
        labels[key] = f"{planner} ({scenario}{', ' + extra if extra else ''}){tag}"
    return labels


def plot_success(summary: list[dict], ax=None):
    """Success rate [%] against the noise scale, one line per planner, Wilson error bars.

    Args:
        summary: the dicts of `summarize_table`.
        ax: matplotlib Axes, or None for the current one.

    Returns:
        The Axes.
    """
    import matplotlib.pyplot as plt

    ax = ax or plt.gca()
    series = _series(summary)
    labels = _labels(series)
    for key, ss in series.items():
        x = np.array([s["noise"] for s in ss])
        y = np.array([100 * s["success"] for s in ss])
        err = np.maximum(
            0.0,
            np.array(
                [
                    [100 * (s["success"] - s["success_low"]) for s in ss],
                    [100 * (s["success_high"] - s["success"]) for s in ss],
                ]
            ),
        )
        ax.errorbar(x, y, yerr=err, marker="o", capsize=3, label=labels[key])
    ax.set_xscale("log")
    ax.set_xlabel("process noise [× W]")
    ax.set_ylabel("success rate [%] (95% Wilson)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize="small")
    return ax


def plot_min_distance(summary: list[dict], ax=None, safety: float | None = None):
    """Minimum distance [m] (mean and min over successful runs) against the noise scale.

    Args:
        summary: the dicts of `summarize_table`.
        ax: matplotlib Axes, or None for the current one.
        safety: [m] a horizontal line at the collision distance, or None.

    Returns:
        The Axes.
    """
    import matplotlib.pyplot as plt

    ax = ax or plt.gca()
    plotted = False
    series = _series(summary)
    labels = _labels(series)
    for key, ss in series.items():
        x = np.array([s["noise"] for s in ss])
        if all(s["min_distance_mean"] is None for s in ss):
            continue
        plotted = True
        mean = np.array([np.nan if s["min_distance_mean"] is None else s["min_distance_mean"] for s in ss])
        low = np.array([np.nan if s["min_distance_min"] is None else s["min_distance_min"] for s in ss])
        (line,) = ax.plot(x, mean, marker="o", label=f"{labels[key]} mean")
        ax.plot(x, low, marker="v", ls="--", color=line.get_color(), label=f"{labels[key]} min")
    if not plotted:
        ax.text(0.5, 0.5, "no successful runs", transform=ax.transAxes, ha="center")
        return ax
    if safety is not None:
        ax.axhline(safety, color="k", lw=0.8, ls=":", label="collision distance")
    ax.set_xscale("log")
    ax.set_xlabel("process noise [× W]")
    ax.set_ylabel("minimum distance [m] (successful runs)")
    ax.legend(fontsize="small")
    return ax
