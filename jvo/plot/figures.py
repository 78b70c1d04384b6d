"""The figures of one run: its map (`trajectories`), one agent's profiles, the solve times, and
`save_figures`, the PNG set of ``jvo run`` / ``jvo plot``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .interaction import interaction_times, snapshots
from .layers import Saver, agent_colors, check_agent, draw_discs, finish_map, new_axes, obstacles

__all__ = ["input_profile", "save_figures", "solve_times", "trajectories", "velocity_profile"]

logger = logging.getLogger(__name__)


def trajectories(run, ax=None, *, discs: bool = True, title: str | None = None):
    """All agents' paths, start (o) and goal (x) markers, their discs at the end, and the obstacles.

    Args:
        run: a `jvo.simulate.Run`; positions ``states[:, :, :2]`` [m].
        ax: matplotlib Axes, or None for a new one.
        discs: draw each agent's disc (radius ``run.radii``) at its final position.
        title: axes title (default: the scenario name of ``run.info``).

    Returns:
        The Axes.
    """
    ax = new_axes(ax)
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
        draw_discs(ax, pos[-1], np.asarray(run.radii), colors, alpha=0.6, zorder=4)
    return finish_map(ax, title if title is not None else run.info.get("scenario", "trajectories"))


def velocity_profile(run, agent: int = 0, ax=None):
    """vx, vy and speed [m/s] of one agent vs time [s], and its velocity commands (dashed).

    Args:
        run: a `jvo.simulate.Run`; velocities ``states[:, agent, 2:4]`` [m/s].
        agent: the agent index.
        ax: matplotlib Axes, or None for a new one.

    Returns:
        The Axes.
    """
    ax = new_axes(ax)
    i = check_agent(run, agent)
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
    """Applied inputs ax, ay [m/s²] of one agent vs time [s] (held over each step).

    Args:
        run: a `jvo.simulate.Run`; inputs ``inputs[:, agent]`` (T, 2) [m/s²].
        agent: the agent index.
        ax: matplotlib Axes, or None for a new one.

    Returns:
        The Axes.
    """
    ax = new_axes(ax)
    i = check_agent(run, agent)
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
    """Per-step solve time [ms]: median over agents, with the min-max range over agents shaded.

    Args:
        run: a `jvo.simulate.Run`; ``solve_time`` (T, n) [s].
        ax: matplotlib Axes, or None for a new one.

    Returns:
        The Axes.
    """
    ax = new_axes(ax)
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

    Args:
        run: a `jvo.simulate.Run`.
        out_dir: the folder (created if missing).
        agent: the agent of the velocity and input figures.
        dpi: the PNGs' resolution [dots per inch].

    Returns:
        The paths written, in that order, under ``out_dir`` (created if missing).
    """
    save = Saver(out_dir, dpi)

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
    logger.info("wrote %d figures under %s", len(save.paths), save.out)
    return save.paths
