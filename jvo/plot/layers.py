"""The layers every map figure shares: agent colours, obstacle patches, agent discs, metric axes.

Agent ``i`` has the same colour in every figure (`agent_colors`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.collections import PatchCollection
from matplotlib.patches import Circle, Polygon

from .._errors import JvoError

__all__ = ["agent_colors", "obstacles"]

_OBSTACLE_STYLE = {"facecolor": "0.6", "edgecolor": "0.3", "linewidth": 0.8, "zorder": 1}


def new_axes(ax):
    """``ax`` itself, or a new figure's axes when it is None (pyplot is imported only then)."""
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt  # only when the caller did not give an ax

    return plt.subplots()[1]


def agent_colors(n: int) -> np.ndarray:
    """(n, 4) float64 RGBA colours, one per agent, from a qualitative colormap (tab10, tab20, cycled)."""
    import matplotlib

    cmap = matplotlib.colormaps["tab10" if n <= 10 else "tab20"]
    return np.asarray([cmap(i % cmap.N) for i in range(n)])


def check_agent(run, agent: int) -> int:
    """``agent`` as an int index of ``run``'s agents, or a `JvoError` naming the valid range."""
    if not 0 <= agent < run.n_agents:
        raise JvoError(f"agent must be in [0, {run.n_agents}) for this run, got {agent}.")
    return int(agent)


def obstacles(polys: Sequence[np.ndarray], ax=None, **style):
    """Draw convex polygons as filled grey patches.

    Args:
        polys: the polygons, (m, 2) float64 [m] vertices each.
        ax: matplotlib Axes, or None for a new one.
        **style: `matplotlib.collections.PatchCollection` options that override the grey style.

    Returns:
        The Axes.
    """
    ax = new_axes(ax)
    if len(polys):
        patches = [Polygon(np.asarray(p, dtype=float), closed=True) for p in polys]
        ax.add_collection(PatchCollection(patches, **{**_OBSTACLE_STYLE, **style}))
        ax.update_datalim(np.concatenate([np.asarray(p, dtype=float) for p in polys]))
        ax.autoscale_view()
    return ax


def draw_discs(ax, centres: np.ndarray, radii: np.ndarray, colors: np.ndarray, **kw):
    """Agents as discs on ``ax``: centres (n, 2) [m], radii (n,) [m], colors (n, 4) RGBA; ``kw``
    goes to each `matplotlib.patches.Circle`. The data limits include the discs."""
    for c, r, col in zip(centres, radii, colors, strict=True):
        ax.add_patch(Circle(tuple(c), float(r), facecolor=col, edgecolor="k", linewidth=0.5, **kw))
    ax.update_datalim(np.concatenate([centres - radii[:, None], centres + radii[:, None]]))


def finish_map(ax, title: str):
    """Equal axes in metres, fitted to the data, with a title."""
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    return ax


class Saver:
    """Writes figures as PNGs under one folder (created if missing) and keeps their paths."""

    def __init__(self, out_dir, dpi: int):
        from pathlib import Path

        self.out, self.dpi, self.paths = Path(out_dir), dpi, []
        self.out.mkdir(parents=True, exist_ok=True)

    def __call__(self, fig, name: str) -> None:
        path = self.out / name
        fig.savefig(path, dpi=self.dpi)
        self.paths.append(path)
