"""`jvo.animate` (GIF/MP4 of a run), ``jvo animate``, ``jvo run --animate``, the recorded plans,
and `jvo.plot.interaction_times` (the snapshot times)."""

import dataclasses
import math
import sys

import numpy as np
import pytest
from PIL import Image, ImageChops

import jvo
import jvo.animate
from jvo import cli, plot
from jvo.animate import MAX_FPS, AnimationError, animate, playback

from .helpers import make_run

STEPS = 12
TAU = 0.05


def expected_frames(steps: int, stride: int) -> int:
    """Samples 0, K, 2K, … up to T, plus T itself when the stride does not land on it."""
    samples = list(range(0, steps + 1, stride))
    return len(samples) + (samples[-1] != steps)


@pytest.fixture(scope="module")
def run():
    """A real closed loop: 3 agents on a 1.5 m circle, horizon 5, 12 steps, plans recorded."""
    scen = jvo.scenarios.antipodal_circle(3, 1.5, 0.2, duration=STEPS * TAU)
    params = jvo.Params(horizon=5, tau=TAU)
    planner = jvo.registry.make_planner("ours", params, scen)
    return jvo.simulate(scen, planner, STEPS, seed=1, record_plans=True)


@pytest.fixture(scope="module")
def run_dir(run, tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    run.save(d / "run.npz")
    return d


def gif_frames(path) -> tuple[int, tuple[int, int], list[int]]:
    with Image.open(path) as im:
        durations = []
        for f in range(im.n_frames):
            im.seek(f)
            durations.append(im.info["duration"])
        return im.n_frames, im.size, durations


# ---------------------------------------------------------------------------- recorded plans
def test_plans_are_the_predictions_from_the_observed_states(run):
    assert run.plans.shape == (STEPS, 3, 5, 2)
    A, B = jvo.models.double_integrator(TAU).A, jvo.models.double_integrator(TAU).B
    # the first predicted position: one plant step from the observed state with the applied input
    x1 = np.einsum("xy,tny->tnx", A, run.observed) + np.einsum("xu,tnu->tnx", B, run.inputs)
    np.testing.assert_allclose(run.plans[:, :, 0], x1[..., :2], rtol=0, atol=1e-9)
    assert np.all(np.isfinite(run.plans))


def test_plans_survive_save_and_load_and_older_runs_have_none(run, run_dir, tmp_path):
    np.testing.assert_array_equal(jvo.Run.load(run_dir / "run.npz").plans, run.plans)
    old = make_run(np.zeros((4, 2, 2)) + np.arange(2)[None, :, None])
    old.save(tmp_path / "run.npz")
    assert jvo.Run.load(tmp_path / "run.npz").plans is None
    assert (
        jvo.simulate(
            jvo.scenarios.antipodal_circle(2, 1.0, 0.2),
            jvo.registry.make_planner(
                "ours", jvo.Params(horizon=5), jvo.scenarios.antipodal_circle(2, 1.0, 0.2)
            ),
            2,
        ).plans
        is None
    )


def test_a_run_file_with_plans_of_another_shape_is_refused(run, tmp_path):
    bad = dataclasses.replace(run, plans=run.plans[:-1])
    bad.save(tmp_path / "run.npz")
    with pytest.raises(jvo.DataFileError, match="plans must have shape"):
        jvo.Run.load(tmp_path / "run.npz")


# ---------------------------------------------------------------------------------- GIF
@pytest.mark.parametrize("every", [1, 5])
def test_gif_has_one_frame_per_stride_and_the_frame_size(run, tmp_path, every):
    path = animate(run, tmp_path / "a.gif", every=every, dpi=40, figsize=(4, 3), progress=False)
    n_frames, size, durations = gif_frames(path)
    assert n_frames == expected_frames(STEPS, every)
    assert size == (160, 120)
    # real time: a frame lasts `every` samples (GIF delays are whole hundredths of a second)
    assert all(abs(d - 1000 * TAU * every) <= 10 for d in durations)


def test_frames_show_the_motion_and_the_plans(run, tmp_path):
    with_plans = animate(run, tmp_path / "plans.gif", dpi=30, progress=False)
    without = animate(dataclasses.replace(run, plans=None), tmp_path / "none.gif", dpi=30, progress=False)
    with Image.open(with_plans) as a, Image.open(without) as b:
        a.seek(3)
        b.seek(3)
        assert ImageChops.difference(a.convert("RGB"), b.convert("RGB")).getbbox() is not None
        first = a.copy().convert("RGB")
        a.seek(a.n_frames - 1)
        assert ImageChops.difference(first, a.convert("RGB")).getbbox() is not None


def test_a_synthetic_run_with_obstacles_and_no_plans_animates(tmp_path):
    pos = np.stack([np.linspace(-1, 1, 8), np.zeros(8)], axis=1)[:, None, :]
    square = np.array([[-0.2, 0.5], [0.2, 0.5], [0.2, 0.9], [-0.2, 0.9]])
    old = make_run(pos, obstacles=[square], soft=np.eye(7, 1, dtype=bool))
    n_frames, size, _ = gif_frames(animate(old, tmp_path / "o.gif", dpi=20, every=3, progress=False))
    assert n_frames == expected_frames(7, 3) and size == (128, 128)


def test_playback_is_real_time_and_capped():
    assert playback(0.05) == (1, pytest.approx(20.0))
    stride, fps = playback(0.01)  # 100 samples per second: stride until at most MAX_FPS
    assert fps <= MAX_FPS and (stride - 1) * 0.01 * MAX_FPS < 1 and fps == pytest.approx(1 / (stride * 0.01))
    assert playback(0.05, every=3) == (3, pytest.approx(1 / 0.15))
    assert playback(0.05, fps=7.0, every=2) == (2, 7.0)
    for bad in ({"every": 0}, {"every": 1.5}, {"fps": 0.0}, {"fps": math.inf}):
        with pytest.raises(AnimationError):
            playback(0.05, **bad)


def test_bad_outputs_and_options_raise_animation_errors(run, tmp_path):
    with pytest.raises(AnimationError, match=r"\.gif or \.mp4"):
        animate(run, tmp_path / "a.avi", progress=False)
    with pytest.raises(AnimationError, match="dpi"):
        animate(run, tmp_path / "a.gif", dpi=0, progress=False)
    assert not (tmp_path / "a.gif").exists()


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_a_failed_animation_keeps_the_older_file_and_leaves_no_part(run, tmp_path, monkeypatch, suffix):
    if suffix == ".mp4":
        pytest.importorskip("imageio_ffmpeg")
    path = tmp_path / f"a{suffix}"
    path.write_bytes(b"older")
    real = jvo.animate._Scene.frame

    def fails_at_the_third(self, k):
        if k == 2:
            raise RuntimeError("drawing failed")
        return real(self, k)

    monkeypatch.setattr(jvo.animate._Scene, "frame", fails_at_the_third)
    with pytest.raises(RuntimeError, match="drawing failed"):
        animate(run, path, dpi=20, progress=False)
    assert path.read_bytes() == b"older"
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]


def test_a_gif_too_large_for_the_memory_limit_is_refused(run, tmp_path, monkeypatch):
    monkeypatch.setenv("JVO_MEMORY_LIMIT_GB", "0.001")
    with pytest.raises(jvo.ResourceError, match="raise every, lower dpi"):
        animate(run, tmp_path / "a.gif", progress=False)


def test_mp4_without_imageio_ffmpeg_is_a_clear_error(run, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # `import imageio_ffmpeg` fails
    with pytest.raises(AnimationError, match=r"pip install 'jvo\[animate\]'") as info:
        animate(run, tmp_path / "a.mp4", progress=False)
    assert isinstance(info.value, jvo.JvoError)
    assert not (tmp_path / "a.mp4").exists()


def test_mp4_has_one_frame_per_stride(run, tmp_path, monkeypatch):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    monkeypatch.setenv("IMAGEIO_FFMPEG_NO_PREVENT_SIGINT", "1")  # its readers: no fork under JAX
    path = animate(run, tmp_path / "a.mp4", every=2, dpi=25, figsize=(4, 3), progress=False)
    n_frames, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    assert n_frames == expected_frames(STEPS, 2)
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    reader.close()
    assert tuple(meta["size"]) == (100, 76)  # 100 x 75 padded to even for H.264


# ---------------------------------------------------------------------------------- CLI
def test_cli_animate_writes_the_gif(run_dir, tmp_path, capsys):
    out = tmp_path / "sub" / "x.gif"
    argv = ["animate", str(run_dir), "--out", str(out), "--every", "4", "--dpi", "20", "--no-progress"]
    assert cli.main(argv) == 0
    assert capsys.readouterr().out.strip() == str(out)
    n_frames, size, _ = gif_frames(out)
    assert n_frames == expected_frames(STEPS, 4) and size == (128, 128)
    assert cli.main(["animate", str(run_dir), "--dpi", "10", "--every", "6", "--no-progress"]) == 0
    assert gif_frames(run_dir / "run.gif")[0] == expected_frames(STEPS, 6)


def test_cli_run_animate_records_plans_and_writes_run_gif(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["run", "circle", "--agents", "2", "--duration", "0.25", "--horizon", "4"]
    assert cli.main([*argv, "--out", str(out), "--no-figures", "--animate"]) == 0
    run = jvo.Run.load(out / "run.npz")
    assert run.plans is not None and run.plans.shape[:3] == (run.n_steps, 2, 4)
    assert gif_frames(out / "run.gif")[0] == expected_frames(run.n_steps, 1)


@pytest.mark.parametrize(
    "argv, names",
    [
        (["animate", "{D}/no_such_dir"], "not a folder"),
        (["animate", "{D}/empty"], "no such run file"),
        (["animate", "{D}/run", "--out", "{D}/x.avi"], ".gif or .mp4"),
        (["animate", "{D}/run", "--out", "{D}/run"], "is a folder"),
        (["animate", "{D}/run", "--every", "0"], "--every"),
        (["animate", "{D}/run", "--fps", "-1"], "--fps"),
        (["animate", "{D}/run", "--dpi", "x"], "--dpi"),
    ],
)
def test_cli_bad_input_gives_one_line_and_exit_2(argv, names, run, tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "run").mkdir()
    make_run(np.zeros((3, 2, 2)) + np.arange(2)[None, :, None]).save(tmp_path / "run" / "run.npz")
    assert cli.main([a.format(D=tmp_path) for a in argv]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("jvo animate") and ": error: " in lines[0]
    assert names in lines[0], lines[0]
    assert not (tmp_path / "run" / "run.gif").exists()


def test_cli_mp4_without_imageio_ffmpeg_is_one_line_and_exit_2(run_dir, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    assert cli.main(["animate", str(run_dir), "--out", str(tmp_path / "a.mp4")]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and "imageio-ffmpeg" in lines[0] and "pip install" in lines[0], lines


def test_cli_animate_help_explains_the_command(capsys):
    assert cli.main(["animate", "--help"]) == 0
    text = capsys.readouterr().out
    for word in ("RUN_DIR", "--out", "--fps", "--every", "--dpi", ".mp4", "imageio-ffmpeg", "example"):
        assert word in text, word


# ------------------------------------------------------------------------- snapshot times
def passing_run(steps: int = 80, tau: float = 0.05):
    """Agent 0 crosses x = -2 → 2 m at 1 m/s; agent 1 stands at (0.5, 1). Their gap is smallest
    when agent 0 is right below agent 1: at x = 0.5, i.e. t = 2.5 s (not in linspace(0, 4, 6))."""
    t = tau * np.arange(steps + 1)
    p0 = np.stack([-2.0 + t, np.zeros_like(t)], axis=1)
    p1 = np.broadcast_to([0.5, 1.0], p0.shape)
    return make_run(np.stack([p0, p1], axis=1), tau=tau, radii=0.1)


def test_interaction_times_include_the_closest_approach():
    run = passing_run()
    times = plot.interaction_times(run, 6)
    assert len(times) == 6 and np.all(np.diff(times) > 0)
    assert times[0] == 0.0 and times[-1] == pytest.approx(4.0)
    assert np.any(np.isclose(times, 2.5))
    assert not np.any(np.isclose(np.linspace(0.0, 4.0, 6), 2.5))  # evenly spaced times miss it
    inner = times[1:-1]
    assert np.all(np.abs(inner - 2.5) < 1.0)  # in the window: gap below (0.8 + 1.6) / 2 m, |t - 2.5| < 0.98 s


def test_interaction_times_of_short_and_single_agent_runs():
    short = passing_run(steps=3)
    np.testing.assert_allclose(plot.interaction_times(short, 6), 0.05 * np.arange(4))
    alone = make_run(np.linspace(0, 1, 11)[:, None, None] * np.ones((1, 1, 2)))
    np.testing.assert_allclose(plot.interaction_times(alone, 3), [0.0, 0.25, 0.5])
    with pytest.raises(jvo.JvoError, match="k >= 3"):
        plot.interaction_times(alone, 2)


def test_save_figures_puts_the_snapshots_around_the_closest_approach(tmp_path, monkeypatch):
    seen = []

    def spy(run, times, axes=None, **kw):
        seen.append(list(times))
        return axes

    monkeypatch.setattr(plot.figures, "snapshots", spy)  # where save_figures looks it up
    plot.save_figures(passing_run(), tmp_path)
    assert len(seen) == 1 and np.any(np.isclose(seen[0], 2.5))
