"""The run at chosen moments: `interaction_times` finds when the agents interact, `snapshots`
draws their discs and trails at those times (the paper's six-timestamp figure).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .._errors import JvoError
from .layers import agent_colors, draw_discs, obstacles

__all__ = ["interaction_times", "snapshots"]


def interaction_times(run, k: int = 6) -> np.ndarray:
    """``k`` sample times [s] where the agents interact: start, end, and the closest approach.

    The closest approach is the sample ``t*`` of the smallest pairwise gap ``g(t) = min_{i<j}
    |p_i(t) - p_j(t)| - r_i - r_j`` [m]. The interaction window is the stretch of samples around
    ``t*`` where ``g`` stays below the midpoint of its minimum and its smaller end value,
    ``(g(t*) + min(g(0), g(T))) / 2``; the other ``k - 3`` times spread evenly over that window
    (its ends included). Times that fall on one sample are replaced by evenly spaced ones of the
    whole run. A run of one agent has no pairs: its times are evenly spaced.

    Args:
        run: a `jvo.simulate.Run`; positions ``states[:, :, :2]`` (T+1, n, 2) [m], radii (n,) [m].
        k: number of times, >= 3.

    Returns:
        (min(k, T+1),) float64 increasing sample times [s], ``0`` and ``T·tau`` included, and the
        time of the closest approach when ``n >= 2``.
    """
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 3:
        raise JvoError(f"interaction_times needs k >= 3 (start, closest approach, end), got {k!r}.")
    pos = np.asarray(run.states)[:, :, :2]  # shape: (T+1, n, 2)
    last = pos.shape[0] - 1
    chosen = {0, last}
    if run.n_agents >= 2:
        radii = np.asarray(run.radii, dtype=np.float64)
        i, j = np.triu_indices(run.n_agents, 1)
        gaps = np.linalg.norm(pos[:, i] - pos[:, j], axis=-1) - (radii[i] + radii[j])  # shape: (T+1, P)
        g = gaps.min(axis=1)  # shape: (T+1,)
        t_star = int(np.argmin(g))
        level = 0.5 * (g[t_star] + min(g[0], g[-1]))
        below = g <= level
        a = t_star
        while a > 0 and below[a - 1]:
            a -= 1
        b = t_star
        while b < last and below[b + 1]:
            b += 1
        chosen.add(t_star)
        window = np.rint(np.linspace(a, b, k - 2)).astype(int)
        window[np.argmin(np.abs(window - t_star))] = t_star
        for w in window:
            if len(chosen) < k:
                chosen.add(int(w))
    for w in np.rint(np.linspace(0, last, k)).astype(int):
        if len(chosen) < k:
            chosen.add(int(w))
    for w in range(last + 1):  # short runs: every sample until k
        if len(chosen) >= k:
            break
        chosen.add(w)
    return run.tau * np.array(sorted(chosen), dtype=np.float64)


def _index(run, t: float) -> int:
    return int(np.clip(np.rint(t / run.tau), 0, run.states.shape[0] - 1))


def snapshots(run, times: Sequence[float], axes=None, *, trail: float = 1.0):
    """Agents' discs at the given times with a trail of their last ``trail`` seconds.

    The paper's figure "snapshots of 20 agents at six timestamps". Each time [s] is rounded to the
    nearest sample. Panels share limits (the whole run's extent) and show obstacles and goals.

    Args:
        run: a `jvo.simulate.Run`.
        times: the snapshot times [s].
        axes: a sequence of at least ``len(times)`` Axes, or None for a new figure (3 per row).
        trail: trail length [s].

    Returns:
        The ndarray of Axes used (its ``[0].figure`` is the figure).
    """
    times = list(times)
    if not times:
        raise JvoError("snapshots needs at least one time [s].")
    if axes is None:
        import matplotlib.pyplot as plt

        cols = min(3, len(times))
        rows = -(-len(times) // cols)
        _, axes = plt.subplots(
            rows,
            cols,
            figsize=(3.2 * cols, 3.2 * rows),
            squeeze=False,
            sharex=True,
            sharey=True,
            layout="constrained",
        )
    axes = np.asarray(axes, dtype=object).ravel()
    if axes.size < len(times):
        raise JvoError(f"got {axes.size} axes for {len(times)} snapshot times.")
    pos = np.asarray(run.states)[:, :, :2]
    radii = np.asarray(run.radii)
    colors = agent_colors(run.n_agents)
    pad = float(radii.max())
    pts = np.concatenate([pos.reshape(-1, 2), run.goals, *map(np.asarray, run.obstacles)])
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    n_trail = max(1, int(round(trail / run.tau)))
    for ax, t in zip(axes, times, strict=False):
        k = _index(run, t)
        obstacles(run.obstacles, ax)
        ax.scatter(run.goals[:, 0], run.goals[:, 1], c=colors, marker="x", s=12, alpha=0.5)
        seg = pos[max(0, k - n_trail) : k + 1]
        for i, col in enumerate(colors):
            ax.plot(seg[:, i, 0], seg[:, i, 1], color=col, linewidth=1.0, alpha=0.7)
        draw_discs(ax, pos[k], radii, colors, alpha=0.9, zorder=4)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(f"t = {k * run.tau:.2f} s")
        spec = ax.get_subplotspec()
        if spec is None or spec.is_last_row():
            ax.set_xlabel("x [m]")
        if spec is None or spec.is_first_col():
            ax.set_ylabel("y [m]")
    for ax in axes[len(times) :]:
        ax.set_visible(False)
    return axes
