"""Figures of a closed-loop run (matplotlib).

Every plotting function takes an ``ax`` (or ``axes``), creates one when it is None, and returns it.
Agent ``i`` has the same colour in every figure (`agent_colors`). `save_figures` writes the standard
set of PNGs of ``jvo run`` / ``jvo plot`` without touching pyplot's global state.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.collections import PatchCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon

from ._errors import JvoError

__all__ = [
    "agent_colors",
    "compare_profile",
    "compare_solve_times",
    "compare_trajectories",
    "input_profile",
    "interaction_times",
    "obstacles",
    "paths_by_parameter",
    "save_figures",
    "save_paths_by_parameter",
    "snapshots",
    "solve_times",
    "trajectories",
    "velocity_profile",
]

logger = logging.getLogger(__name__)

_OBSTACLE_STYLE = {"facecolor": "0.6", "edgecolor": "0.3", "linewidth": 0.8, "zorder": 1}


def _new_ax(ax):
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt  # only when the caller did not give an ax

    return plt.subplots()[1]


def agent_colors(n: int) -> np.ndarray:
    """(n, 4) RGBA colours, one per agent, from a qualitative colormap (tab10, tab20, cycled)."""
    import matplotlib

    cmap = matplotlib.colormaps["tab10" if n <= 10 else "tab20"]
    return np.asarray([cmap(i % cmap.N) for i in range(n)])


def _agent(run, agent: int) -> int:
    if not 0 <= agent < run.n_agents:
        raise JvoError(f"agent must be in [0, {run.n_agents}) for this run, got {agent}.")
    return int(agent)


def obstacles(polys: Sequence[np.ndarray], ax=None, **style):
    """Draw convex polygons (each (m, 2) [m]) as filled grey patches; ``style`` overrides them."""
    ax = _new_ax(ax)
    if len(polys):
        patches = [Polygon(np.asarray(p, dtype=float), closed=True) for p in polys]
        ax.add_collection(PatchCollection(patches, **{**_OBSTACLE_STYLE, **style}))
        ax.update_datalim(np.concatenate([np.asarray(p, dtype=float) for p in polys]))
        ax.autoscale_view()
    return ax


def _discs(ax, centres: np.ndarray, radii: np.ndarray, colors: np.ndarray, **kw):
    for c, r, col in zip(centres, radii, colors, strict=True):
        ax.add_patch(Circle(tuple(c), float(r), facecolor=col, edgecolor="k", linewidth=0.5, **kw))
    ax.update_datalim(np.concatenate([centres - radii[:, None], centres + radii[:, None]]))


def trajectories(run, ax=None, *, discs: bool = True, title: str | None = None):
    """All agents' paths, start (o) and goal (x) markers, their discs at the end, and the obstacles.

    Args:
        run: a `jvo.simulate.Run`; positions ``states[:, :, :2]`` [m].
        ax: matplotlib Axes, or None for a new one.
        discs: draw each agent's disc (radius ``run.radii``) at its final position.
        title: axes title (default: the scenario name of ``run.info``).
    """
    ax = _new_ax(ax)
    pos = np.asarray(run.states)[:, :, :2]
    colors = agent_colors(run.n_agents)
    obstacles(run.obstacles, ax)
    for i, col in enumerate(colors):
        ax.plot(pos[:, i, 0], pos[:, i, 1], color=col, linewidth=1.2, zorder=2)
    ax.scatter(
        pos[0, :, 0],
        pos[0, :, 1],
        facecolors="none",
        edgecolors=colors,
        marker="o",
        s=30,
        zorder=3,
        label="start",
    )
    ax.scatter(run.goals[:, 0], run.goals[:, 1], c=colors, marker="x", s=30, zorder=3, label="goal")
    if discs:
        _discs(ax, pos[-1], np.asarray(run.radii), colors, alpha=0.6, zorder=4)
    return _finish_map(ax, title if title is not None else run.info.get("scenario", "trajectories"))


def _finish_map(ax, title: str):
    """Equal axes in metres, fitted to the data, with a title."""
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    return ax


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
    """
    if len(runs) != len(labels) or not runs:
        raise JvoError(
            f"paths_by_parameter needs one label per run, got {len(runs)} runs and {len(labels)} labels."
        )
    ax = _new_ax(ax)
    first = runs[0]
    obstacles(first.obstacles, ax)
    if inflate and len(first.obstacles):
        from .obstacles import inflated_outline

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
    return _finish_map(ax, title if title is not None else first.info.get("scenario", "paths"))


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
    (half-width ``zoom`` [m]) around the first run's closest approach to an obstacle, where the
    paths of different risk bounds part. Returns the path (parent folders are created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    first = runs[0]
    fig = Figure(figsize=(11, 6), layout="constrained")
    ax_map, ax_zoom = fig.subplots(1, 2, width_ratios=(1, 1))
    paths_by_parameter(runs, labels, ax_map, title=title)
    if len(first.obstacles):
        from ._continuous import obstacle_clearance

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
        _discs(ax, pos[k], radii, colors, alpha=0.9, zorder=4)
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


def velocity_profile(run, agent: int = 0, ax=None):
    """vx, vy and speed [m/s] of one agent vs time [s], and its velocity commands (dashed)."""
    ax = _new_ax(ax)
    i = _agent(run, agent)
    v = np.asarray(run.states)[:, i, 2:4]
    t = run.times
    ax.plot(t, v[:, 0], label="$v_x$")
    ax.plot(t, v[:, 1], label="$v_y$")
    ax.plot(t, np.linalg.norm(v, axis=1), color="k", label="speed")
    if run.commands is not None:
        cmd = np.asarray(run.commands)[:, i]
        ax.step(t[:-1], cmd[:, 0], where="post", linestyle="--", color="C0", label="$v_x$ command")
        ax.step(t[:-1], cmd[:, 1], where="post", linestyle="--", color="C1", label="$v_y$ command")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("velocity [m/s]")
    ax.set_title(f"agent {i}: velocity")
    ax.legend(loc="best", fontsize="small")
    return ax


def input_profile(run, agent: int = 0, ax=None):
    """Applied inputs ax, ay [m/s²] of one agent vs time [s] (held over each step)."""
    ax = _new_ax(ax)
    i = _agent(run, agent)
    u = np.asarray(run.inputs)[:, i]
    t = run.times
    u_held = np.concatenate([u, u[-1:]]) if len(u) else np.zeros((1, 2))
    ax.step(t[: len(u_held)], u_held[:, 0], where="post", label="$a_x$")
    ax.step(t[: len(u_held)], u_held[:, 1], where="post", label="$a_y$")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("input [m/s$^2$]")
    ax.set_title(f"agent {i}: input")
    ax.legend(loc="best", fontsize="small")
    return ax


def solve_times(run, ax=None):
    """Per-step solve time [ms]: median over agents, with the min-max range over agents shaded."""
    ax = _new_ax(ax)
    ms = 1e3 * np.asarray(run.solve_time, dtype=float)  # shape: (T, n)
    t = run.times[:-1]
    if ms.size:
        ax.fill_between(t, ms.min(axis=1), ms.max(axis=1), alpha=0.3, label="min-max over agents")
        ax.plot(t, np.median(ms, axis=1), label="median over agents")
        ax.legend(loc="best", fontsize="small")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("solve time [ms]")
    ax.set_title("solve time per agent-step")
    return ax


def save_figures(run, out_dir: str | Path, agent: int = 0, dpi: int = 120) -> list[Path]:
    """Write trajectories, snapshots (6 times around the closest approach, `interaction_times`),
    velocity, input and solve-time PNGs.

    Figures are `matplotlib.figure.Figure` objects, not pyplot ones: nothing is left open and no
    window pops up whatever the backend.

    Returns:
        The paths written, in that order, under ``out_dir`` (created if missing).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []

    def save(fig: Figure, name: str) -> None:
        path = out / name
        fig.savefig(path, dpi=dpi)
        paths.append(path)

    fig = Figure(figsize=(6, 6), layout="constrained")
    trajectories(run, fig.add_subplot())
    save(fig, "trajectories.png")
    fig = Figure(figsize=(9.6, 6.4), layout="constrained")
    axes = fig.subplots(2, 3, sharex=True, sharey=True)
    snapshots(run, interaction_times(run, 6), axes)
    save(fig, "snapshots.png")
    for name, draw in (("velocity.png", velocity_profile), ("input.png", input_profile)):
        fig = Figure(figsize=(7, 3.5), layout="constrained")
        draw(run, agent, fig.add_subplot())
        save(fig, name)
    fig = Figure(figsize=(7, 3.5), layout="constrained")
    solve_times(run, fig.add_subplot())
    save(fig, "solve_times.png")
    logger.info("wrote %d figures under %s", len(paths), out)
    return paths


# ------------------------------------------------------------------ comparisons of planners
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
        runs: mapping label -> `jvo.simulate.Run`; agent: the agent index.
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
        i = _agent(run, agent)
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
    range shaded (the paper's "computing time per agent using VO and our method"), log scale."""
    ax = _new_ax(ax)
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
    (agent ``agent``), ``compare_solve_times.png``. Returns the paths in that order.
    """
    runs = dict(runs)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []

    def save(fig: Figure, name: str) -> None:
        path = out / name
        fig.savefig(path, dpi=dpi)
        paths.append(path)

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
    return paths
