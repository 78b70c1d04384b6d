"""Runs of one scenario under a swept parameter on one map (the paper's corridor figure: the paths
for each risk bound ε), and `save_paths_by_parameter`, that map with a close-up.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from .._errors import JvoError
from ..metrics import obstacle_clearance
from ..obstacles import inflated_outline
from .layers import finish_map, new_axes, obstacles

__all__ = ["paths_by_parameter", "save_paths_by_parameter"]


def paths_by_parameter(
    runs: Sequence, labels: Sequence[str], ax=None, *, title: str | None = None, inflate: bool = True
):
    """Several runs of the same scenario on one map, one colour per run (the paper's corridor
    figure: the paths for each risk bound ε).

    Args:
        runs: `jvo.simulate.Run` records of the same scenario (same obstacles, starts, goals).
        labels: one legend label per run (e.g. ``"ε = 0.01"``).
        ax: matplotlib Axes, or None for a new one.
        title: axes title (default: the scenario name).
        inflate: also outline each obstacle grown by the first agent's radius (the region its
            centre must avoid: no edge or corner row of `jvo.obstacles` holds there).

    Returns:
        The Axes.
    """
    if len(runs) != len(labels) or not runs:
        raise JvoError(
            f"paths_by_parameter needs one label per run, got {len(runs)} runs and {len(labels)} labels."
        )
    ax = new_axes(ax)
    first = runs[0]
    obstacles(first.obstacles, ax)
    if inflate and len(first.obstacles):
        r = float(np.asarray(first.radii)[0])
        for poly in first.obstacles:
            grown = inflated_outline(poly, r)  # grown by r, corners chamfered (the planner's rows)
            ax.add_patch(
                Polygon(
                    grown, closed=True, fill=False, edgecolor="0.4", linestyle=":", linewidth=0.8, zorder=1
                )
            )
    colors = [f"C{k % 10}" for k in range(len(runs))]
    for run, label, col in zip(runs, labels, colors, strict=True):
        pos = np.asarray(run.states)[:, :, :2]
        for i in range(pos.shape[1]):
            ax.plot(
                pos[:, i, 0],
                pos[:, i, 1],
                color=col,
                linewidth=1.4,
                zorder=2,
                label=label if i == 0 else None,
            )
    pos0 = np.asarray(first.states)[0, :, :2]
    ax.scatter(pos0[:, 0], pos0[:, 1], facecolors="none", edgecolors="k", marker="o", s=30, zorder=3)
    ax.scatter(first.goals[:, 0], first.goals[:, 1], c="k", marker="x", s=30, zorder=3)
    ax.legend(loc="best", fontsize="small")
    return finish_map(ax, title if title is not None else first.info.get("scenario", "paths"))


def save_paths_by_parameter(
    runs: Sequence,
    labels: Sequence[str],
    path: str | Path,
    *,
    title: str | None = None,
    dpi: int = 120,
    zoom: float = 0.6,
) -> Path:
    """Write `paths_by_parameter` as a PNG at ``path``: the whole map, and beside it a close-up
    around the first run's closest approach to an obstacle, where the paths of different risk
    bounds part.

    Args:
        runs: `jvo.simulate.Run` records of the same scenario.
        labels: one legend label per run.
        path: the PNG file (parent folders are created).
        title: axes title (default: the scenario name).
        dpi: the PNG's resolution [dots per inch].
        zoom: [m] half-width of the close-up.

    Returns:
        The path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    first = runs[0]
    fig = Figure(figsize=(11, 6), layout="constrained")
    ax_map, ax_zoom = fig.subplots(1, 2, width_ratios=(1, 1))
    paths_by_parameter(runs, labels, ax_map, title=title)
    if len(first.obstacles):
        pos = np.asarray(first.states)[:, 0, :2]
        clear = [
            obstacle_clearance(first.states[t : t + 2], first.radii[:1], first.obstacles).min()
            for t in range(len(pos) - 1)
        ]
        centre = pos[int(np.argmin(clear))]
        paths_by_parameter(runs, labels, ax_zoom, title="close-up of the closest approach")
        ax_zoom.set_aspect("equal", adjustable="box")
        ax_zoom.set_xlim(centre[0] - zoom, centre[0] + zoom)
        ax_zoom.set_ylim(centre[1] - zoom, centre[1] + zoom)
    else:
        ax_zoom.set_visible(False)
    fig.savefig(path, dpi=dpi)
    return path
