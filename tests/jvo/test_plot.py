"""Plot functions run on small synthetic runs, take and return an ``ax``, and write PNGs."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from jvo import plot  # noqa: E402
from jvo._errors import JvoError  # noqa: E402
from tests.jvo.helpers import make_run, swap_run  # noqa: E402

SQUARE = np.array([[-0.5, 2.5], [0.5, 2.5], [0.5, 3.5], [-0.5, 3.5]])


@pytest.fixture
def run():
    rng = np.random.default_rng(0)
    return swap_run(n=3, steps=20, obstacles=[SQUARE], solve_time=rng.uniform(1e-3, 4e-3, (20, 3)))


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def test_axes_functions_take_and_return_ax(run, tmp_path):
    fig, axes = plt.subplots(2, 2)
    for ax, draw in zip(
        axes.ravel(),
        (plot.trajectories, plot.velocity_profile, plot.input_profile, plot.solve_times),
        strict=True,
    ):
        assert draw(run, ax=ax) is ax
        assert ax.has_data()
    traj = axes[0, 0]
    assert len(traj.lines) == 3 and len(traj.patches) == 3  # a path and a final disc per agent
    assert len(traj.collections) >= 3  # obstacles, start and goal markers
    lo, hi = traj.get_xlim()
    assert lo <= -2.0 and hi >= 2.0  # the whole run is in view
    assert len(axes[0, 1].lines) == 3  # vx, vy, speed
    fig.savefig(tmp_path / "all.png")
    assert (tmp_path / "all.png").stat().st_size > 0


def test_functions_create_an_ax_when_none(run):
    for draw in (plot.trajectories, plot.velocity_profile, plot.input_profile, plot.solve_times):
        assert isinstance(draw(run), matplotlib.axes.Axes)
    assert isinstance(plot.obstacles([SQUARE]), matplotlib.axes.Axes)


def test_commands_are_drawn_on_the_velocity_profile(run):
    cmd_run = make_run(states=run.states, goals=run.goals, commands=run.states[:-1, :, 2:])
    assert len(plot.velocity_profile(cmd_run, 1).lines) == 5


def test_snapshots_panels(run):
    axes = plot.snapshots(run, [0.0, 0.5, 1.0, 0.27])
    assert axes.size == 6 and sum(ax.get_visible() for ax in axes) == 4
    assert [ax.get_title() for ax in axes[:4]] == ["t = 0.00 s", "t = 0.50 s", "t = 1.00 s", "t = 0.25 s"]
    assert all(len(ax.patches) == 3 for ax in axes[:4])
    fig, given = plt.subplots(1, 2)
    assert plot.snapshots(run, [0.1, 0.2], given)[1] is given[1]
    with pytest.raises(JvoError):
        plot.snapshots(run, [0.1, 0.2, 0.3], given)


def test_colors_are_consistent_and_distinct():
    c = plot.agent_colors(20)
    assert c.shape == (20, 4) and len({tuple(x) for x in c}) == 20
    np.testing.assert_array_equal(plot.agent_colors(3), plot.agent_colors(7)[:3])


def test_bad_agent_index(run):
    with pytest.raises(JvoError, match="agent"):
        plot.velocity_profile(run, 5)


def test_save_figures_writes_pngs(run, tmp_path):
    out = tmp_path / "figs"
    paths = plot.save_figures(run, out, agent=1)
    names = ["trajectories.png", "snapshots.png", "velocity.png", "input.png", "solve_times.png"]
    assert [p.name for p in paths] == names
    for p in paths:
        assert p.parent == out and p.stat().st_size > 1000
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plt.get_fignums() == []  # nothing left open in pyplot


def test_save_figures_without_obstacles_or_steps(tmp_path):
    still = make_run(np.zeros((1, 2, 2)) + np.array([[0.0, 0.0], [1.0, 0.0]]))
    assert len(plot.save_figures(still, tmp_path)) == 5


def test_comparison_figures(tmp_path):
    runs = {"a": swap_run(n=3, steps=8), "b": swap_run(n=3, steps=8, radius=1.5)}
    axes = plot.compare_trajectories(runs)
    assert [ax.get_title() for ax in axes] == ["a", "b"]
    assert axes[0].get_xlim() == axes[1].get_xlim()
    axes = plot.compare_profile(runs, agent=1, kind="input")
    assert len(axes[0].get_lines()) == 2 and "input" in axes[0].get_title()
    assert plot.compare_solve_times(runs).get_yscale() == "log"
    with pytest.raises(JvoError, match="kind"):
        plot.compare_profile(runs, kind="jerk")
    plt.close("all")
    paths = plot.save_comparison(runs, tmp_path)
    assert [p.name for p in paths] == [
        "compare_trajectories.png",
        "compare_velocity.png",
        "compare_input.png",
        "compare_solve_times.png",
    ]
    assert all(p.stat().st_size > 1000 for p in paths)
    assert plt.get_fignums() == []


def test_paths_by_parameter_draws_every_run_and_zooms(run, tmp_path):
    runs = [run, run]
    ax = plot.paths_by_parameter(runs, ["a", "b"])
    assert len(ax.lines) == 2 * run.n_agents
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["a", "b"]
    # the grown obstacle outline: the square pushed out by the first agent's radius (0.2 m)
    outline = [p for p in ax.patches if not p.get_fill()]
    assert len(outline) == 1
    xs = outline[0].get_xy()[:, 0]
    assert xs.min() == pytest.approx(-0.7) and xs.max() == pytest.approx(0.7)
    path = plot.save_paths_by_parameter(runs, ["a", "b"], tmp_path / "p" / "paths.png")
    assert path.stat().st_size > 1000
    with pytest.raises(JvoError, match="one label per run"):
        plot.paths_by_parameter(runs, ["a"])
