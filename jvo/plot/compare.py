"""Several planners on one scenario: side-by-side maps, one agent's profiles, computing times, and
`save_comparison`, the PNG set of ``jvo compare``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .._errors import JvoError
from .figures import trajectories
from .layers import Saver, check_agent, new_axes

__all__ = ["compare_profile", "compare_solve_times", "compare_trajectories", "save_comparison"]


def compare_trajectories(runs, axes=None):
    """Side-by-side `trajectories` of several runs of the same scenario, one panel per planner.

    Args:
        runs: mapping label -> `jvo.simulate.Run` (e.g. planner name -> run), drawn in order.
        axes: at least ``len(runs)`` Axes, or None for a new row of panels (shared limits).

    Returns:
        The ndarray of Axes used.
    """
    runs = dict(runs)
    if not runs:
        raise JvoError("compare_trajectories needs at least one run.")
    if axes is None:
        import matplotlib.pyplot as plt

        _, axes = plt.subplots(1, len(runs), figsize=(4 * len(runs), 4), squeeze=False, layout="constrained")
    axes = np.asarray(axes, dtype=object).ravel()
    if axes.size < len(runs):
        raise JvoError(f"got {axes.size} axes for {len(runs)} runs.")
    pts = []
    for ax, (label, run) in zip(axes, runs.items(), strict=False):
        trajectories(run, ax, title=label)
        pad = float(np.max(run.radii))
        pos = np.asarray(run.states)[:, :, :2].reshape(-1, 2)
        pts += [pos - pad, pos + pad, np.asarray(run.goals), *map(np.asarray, run.obstacles)]
    lo, hi = np.concatenate(pts).min(axis=0), np.concatenate(pts).max(axis=0)
    for ax in axes[: len(runs)]:
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
    return axes


def compare_profile(runs, agent: int = 0, kind: str = "velocity", axes=None):
    """One agent's velocity [m/s] or input [m/s²] vs time [s] under several planners.

    The paper's "velocities / control inputs of one agent using the two methods": the x and y
    components in two panels, one line per run (label). ``kind="velocity"`` draws the plant
    velocity ``states[:, agent, 2:4]``, ``"input"`` the applied inputs (for velocity-command
    planners the acceleration that realises their command, see `jvo.baselines`).

    Args:
        runs: mapping label -> `jvo.simulate.Run`.
        agent: the agent index.
        kind: ``"velocity"`` or ``"input"``.
        axes: two Axes (x, y), or None for a new figure.

    Returns:
        The ndarray of the two Axes.
    """
    if kind not in ("velocity", "input"):
        raise JvoError(f"kind must be 'velocity' or 'input', got {kind!r}.")
    if axes is None:
        import matplotlib.pyplot as plt

        _, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True, layout="constrained")
    axes = np.asarray(axes, dtype=object).ravel()
    unit = "m/s" if kind == "velocity" else "m/s$^2$"
    for label, run in dict(runs).items():
        i = check_agent(run, agent)
        if kind == "velocity":
            y, t = np.asarray(run.states)[:, i, 2:4], run.times
            for c in range(2):
                axes[c].plot(t, y[:, c], label=label)
        else:
            y, t = np.asarray(run.inputs)[:, i], run.times[:-1]
            for c in range(2):
                axes[c].step(t, y[:, c], where="post", label=label)
    for c, name in enumerate("xy"):
        axes[c].set_ylabel(f"{kind} {name} [{unit}]")
    axes[0].legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(f"agent {agent}: {kind}")
    return axes


def compare_solve_times(runs, ax=None):
    """Per-step computing time per agent [ms] of several planners: median over agents, min-max
    range shaded (the paper's "computing time per agent using VO and our method"), log scale.

    Args:
        runs: mapping label -> `jvo.simulate.Run`; ``solve_time`` (T, n) [s].
        ax: matplotlib Axes, or None for a new one.

    Returns:
        The Axes.
    """
    ax = new_axes(ax)
    for label, run in dict(runs).items():
        ms = 1e3 * np.asarray(run.solve_time, dtype=float)
        if not ms.size:
            continue
        t = run.times[:-1]
        lo = np.maximum(ms.min(axis=1), 1e-4)
        (line,) = ax.plot(t, np.maximum(np.median(ms, axis=1), 1e-4), label=label)
        ax.fill_between(t, lo, ms.max(axis=1), alpha=0.25, color=line.get_color())
    ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("computing time per agent [ms]")
    ax.set_title("computing time per agent-step")
    ax.legend(loc="best", fontsize="small")
    return ax


def save_comparison(runs, out_dir: str | Path, agent: int = 0, dpi: int = 120) -> list[Path]:
    """Write the comparison figures of several runs of one scenario under ``out_dir``.

    ``compare_trajectories.png`` (side by side), ``compare_velocity.png`` and ``compare_input.png``
    (agent ``agent``), ``compare_solve_times.png``.

    Args:
        runs: mapping label -> `jvo.simulate.Run`.
        out_dir: the folder (created if missing).
        agent: the agent of the profile figures.
        dpi: the PNGs' resolution [dots per inch].

    Returns:
        The paths written, in that order.
    """
    runs = dict(runs)
    save = Saver(out_dir, dpi)

    fig = Figure(figsize=(4 * len(runs), 4.2), layout="constrained")
    compare_trajectories(runs, fig.subplots(1, len(runs), squeeze=False))
    save(fig, "compare_trajectories.png")
    for kind in ("velocity", "input"):
        fig = Figure(figsize=(7, 5), layout="constrained")
        compare_profile(runs, agent, kind, fig.subplots(2, 1, sharex=True))
        save(fig, f"compare_{kind}.png")
    fig = Figure(figsize=(7, 3.5), layout="constrained")
    compare_solve_times(runs, fig.add_subplot())
    save(fig, "compare_solve_times.png")
    return save.paths
