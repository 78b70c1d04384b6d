"""Animations of a closed-loop run: a GIF (Pillow) or an MP4 (imageio-ffmpeg, optional).

Each frame shows the run at one sample time ``t = k·tau``: every agent as a disc of its true
radius (data units, equal aspect; a red rim marks an agent-step that used the soft fallback),
its goal (a cross in the agent's colour), a trail of its last ``trail`` seconds that fades with
age, the static obstacles, and the plan the agent made at that step (the MPC's predicted
positions over the horizon, a faint line) when the run recorded plans
(``jvo.simulate(..., record_plans=True)``; ``Run.plans``). The title gives the time.

Rendering draws the static layer (axes, obstacles, goals) once; every frame restores it and
draws only the moving artists, whose data are updated in place (``set_offsets``,
``set_segments``, ``set_text``).

    >>> from jvo.animate import animate
    >>> animate(run, "run.gif")            # doctest: +SKIP
    >>> animate(run, "run.mp4", every=2)   # doctest: +SKIP  (pip install 'jvo[animate]')
"""

from __future__ import annotations

import logging
import math
import os
import uuid
from pathlib import Path

import numpy as np

from ._errors import JvoError, ResourceError

__all__ = ["FORMATS", "MAX_FPS", "AnimationError", "animate", "frame_indices", "output_format", "playback"]

logger = logging.getLogger(__name__)

MAX_FPS = 30.0
"""Highest default frame rate [1/s]: real-time playback of a finer run strides over samples
(GIF delays are whole hundredths of a second, and viewers slow down delays under 0.02 s)."""

FORMATS = (".gif", ".mp4")
_INSTALL = "pip install 'jvo[animate]' (or pip install imageio-ffmpeg)"


class AnimationError(JvoError, ValueError):
    """An animation that cannot be written as asked: an unknown format, a bad option, or MP4
    without its optional dependency (imageio-ffmpeg)."""


def playback(tau: float, fps: float | None = None, every: int = 1) -> tuple[int, float]:
    """The sample stride and frame rate of an animation.

    Args:
        tau: sampling time of the run [s].
        fps: frames per second [1/s]; None plays in real time, ``1 / (stride·tau)``, with the
            stride raised above ``every`` as far as needed to stay at or under `MAX_FPS`.
        every: the smallest stride K >= 1 (one frame every K samples).

    Returns:
        (stride, fps): samples per frame and frames per second.
    """
    if isinstance(every, bool) or not isinstance(every, int | np.integer) or every < 1:
        raise AnimationError(f"every must be an integer >= 1 (samples per frame), got {every!r}")
    if fps is not None:
        if not (math.isfinite(fps) and fps > 0):
            raise AnimationError(f"fps must be a finite number > 0 frames per second, got {fps!r}")
        return int(every), float(fps)
    stride = max(int(every), math.ceil(1.0 / (tau * MAX_FPS) - 1e-9))
    return stride, 1.0 / (stride * tau)


def frame_indices(n_steps: int, stride: int) -> np.ndarray:
    """(F,) int64 sample indices of the frames: ``0, K, 2K, …`` and the last sample ``T``.

    Args:
        n_steps: control steps T of the run (samples ``0 … T``).
        stride: K >= 1.

    Returns:
        ``F = ceil(T / K) + 1`` indices, increasing, the last one ``T``.
    """
    idx = np.arange(0, n_steps + 1, stride, dtype=np.int64)
    return idx if idx[-1] == n_steps else np.append(idx, np.int64(n_steps))


def output_format(path: str | Path) -> str:
    """The format of an animation file, ``".gif"`` or ``".mp4"``, from its suffix.

    Raises:
        AnimationError: another suffix, or ``.mp4`` while imageio-ffmpeg is not installed.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise AnimationError(
            f"cannot write an animation as {path.name!r}: the file name must end in .gif or .mp4"
        )
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise AnimationError(f"writing MP4 ({path.name}) needs imageio-ffmpeg: {_INSTALL}") from None
    return suffix


class _GifWriter:
    """Frames quantised to a palette as they come (one byte per pixel), saved by Pillow at the end."""

    def __init__(self, path: Path, fps: float):
        self.path, self.duration_ms, self.frames = path, 1000.0 / fps, []

    def append(self, rgb: np.ndarray) -> None:
        from PIL import Image

        image = Image.fromarray(np.ascontiguousarray(rgb))
        self.frames.append(image.quantize(256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE))

    def close(self) -> None:
        first, *rest = self.frames
        first.save(
            self.path,
            save_all=True,
            append_images=rest,
            duration=self.duration_ms,
            loop=0,
            disposal=1,
        )


class _Mp4Writer:
    """H.264 through the ffmpeg binary of imageio-ffmpeg, frames piped as raw RGB (sizes padded to
    even). ffmpeg is started without a ``preexec_fn``, so no ``fork`` runs in this (JAX-threaded)
    process."""

    def __init__(self, path: Path, fps: float, size: tuple[int, int]):
        import subprocess
        from fractions import Fraction

        import imageio_ffmpeg

        w, h = size
        self.path, self.pad = path, (h % 2, w % 2)
        cmd = [
            imageio_ffmpeg.get_ffmpeg_exe(),
            "-y",
            "-loglevel",
            "error",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-s",
            f"{w + w % 2}x{h + h % 2}",
            "-r",
            str(Fraction(fps).limit_denominator(1000)),
            "-i",
            "-",
            "-an",
            "-vcodec",
            "libx264",
            "-pix_fmt",
            "yuv420p",
            "-crf",
            "18",
            str(path),
        ]
        self.proc = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )

    def append(self, rgb: np.ndarray) -> None:
        if any(self.pad):
            rgb = np.pad(rgb, ((0, self.pad[0]), (0, self.pad[1]), (0, 0)), mode="edge")
        try:
            self.proc.stdin.write(np.ascontiguousarray(rgb).tobytes())
        except BrokenPipeError:
            self.close()

    def close(self) -> None:
        _, err = self.proc.communicate()
        if self.proc.returncode != 0:
            message = " ".join(err.decode(errors="replace").split())[-300:]
            raise AnimationError(
                f"ffmpeg could not write {self.path} (exit {self.proc.returncode}): {message}"
            )

    def abort(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


def _extent(run) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners [m] of everything that is drawn still: paths, goals, obstacles."""
    pos = np.asarray(run.states)[:, :, :2].reshape(-1, 2)
    pts = np.concatenate([pos, np.asarray(run.goals), *map(np.asarray, run.obstacles)])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    pad = float(np.max(run.radii))
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    margin = 0.03 * float(np.max(hi - lo)) + 1e-3
    return lo - margin, hi + margin


class _Scene:
    """The figure of an animation: the static layer drawn once, the moving artists drawn per frame.

    ``frame(k)`` updates the moving artists' data in place for sample ``k``, restores the saved
    static layer and draws only them; it returns the (H, W, 3) uint8 RGB view of the canvas.
    """

    def __init__(self, run, *, dpi: float, figsize: tuple[float, float], trail: float):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import EllipseCollection, LineCollection
        from matplotlib.figure import Figure

        from . import plot

        self.run, n = run, run.n_agents
        self.pos = np.asarray(run.states)[:, :, :2]  # shape: (T+1, n, 2)
        self.plans = None if run.plans is None else np.asarray(run.plans)  # shape: (T, n, N, 2)
        self.soft = np.asarray(run.soft, dtype=bool)  # shape: (T, n)
        self.colors = colors = plot.agent_colors(n)
        self.n_trail = max(1, round(trail / run.tau)) if trail > 0 else 0
        self.name = run.info.get("scenario", "run")
        radii = np.asarray(run.radii, dtype=np.float64)

        fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
        self.canvas = FigureCanvasAgg(fig)
        self.ax = ax = fig.add_subplot()
        plot.obstacles(run.obstacles, ax)
        ax.scatter(run.goals[:, 0], run.goals[:, 1], c=colors, marker="x", s=40, linewidths=1.5, zorder=2)
        lo, hi = _extent(run)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        self.trails = LineCollection([], linewidths=1.6, capstyle="butt", zorder=3, animated=True)
        self.planned = LineCollection(
            [], colors=colors * [1, 1, 1, 0.55], linewidths=1.0, linestyles=(0, (2, 1.5)), zorder=3
        )
        self.planned.set_animated(True)
        self.discs = EllipseCollection(
            2 * radii,
            2 * radii,
            np.zeros(n),
            units="xy",  # widths in data units: the true radius
            offsets=self.pos[0],
            offset_transform=ax.transData,
            facecolors=colors * [1, 1, 1, 0.9],
            edgecolors="k",
            linewidths=0.5,
            zorder=4,
            animated=True,
        )
        for artist in (self.trails, self.planned, self.discs):
            ax.add_collection(artist, autolim=False)
        self.title = ax.set_title(self._title(run.n_steps))  # the widest title sizes the layout
        self.title.set_animated(True)
        self.canvas.draw()  # the layout and the static layer, once
        fig.set_layout_engine("none")
        self.background = self.canvas.copy_from_bbox(fig.bbox)

    def _title(self, k: int) -> str:
        return f"{self.name}   t = {k * self.run.tau:.2f} s"

    def frame(self, k: int) -> np.ndarray:
        pos, n_trail, T = self.pos, self.n_trail, self.run.n_steps
        start = max(0, k - n_trail)
        m = k - start  # trail segments
        seg = np.stack([pos[start:k], pos[start + 1 : k + 1]], axis=2)  # shape: (m, n, 2, 2)
        self.trails.set_segments(seg.transpose(1, 0, 2, 3).reshape(-1, 2, 2))
        age = np.arange(m, 0, -1)  # shape: (m,), in samples, oldest first
        rgba = np.repeat(self.colors[:, None, :], m, axis=1)  # shape: (n, m, 4)
        rgba[..., 3] = 0.8 * (1.0 - (age - 1) / max(n_trail, 1))
        self.trails.set_color(rgba.reshape(-1, 4))
        if self.plans is not None and k < T:
            self.planned.set_segments(np.concatenate([pos[k][:, None, :], self.plans[k]], axis=1))
        else:
            self.planned.set_segments([])
        self.discs.set_offsets(pos[k])
        is_soft = self.soft[k] if k < T else np.zeros(pos.shape[1], bool)
        self.discs.set_edgecolors(np.where(is_soft[:, None], _SOFT_EDGE, _EDGE))
        self.discs.set_linewidths(np.where(is_soft, 1.5, 0.5))
        self.title.set_text(self._title(k))
        self.canvas.restore_region(self.background)
        for artist in (self.trails, self.planned, self.discs, self.title):
            self.ax.draw_artist(artist)
        return np.asarray(self.canvas.buffer_rgba())[..., :3]


_EDGE = np.array([0.0, 0.0, 0.0, 1.0])
_SOFT_EDGE = np.array([0.85, 0.1, 0.1, 1.0])


def animate(
    run,
    path: str | Path,
    *,
    fps: float | None = None,
    every: int = 1,
    dpi: float = 100,
    figsize: tuple[float, float] = (6.4, 6.4),
    trail: float = 1.0,
    progress: bool = True,
) -> Path:
    """Write an animation of ``run`` to ``path``: GIF or MP4, by the suffix of ``path``.

    Frames are the samples ``0, K, 2K, …, T`` of the run (`frame_indices`), K the stride of
    `playback`; see the module docstring for what a frame shows.

    Args:
        run: a `jvo.Run` (``states`` (T+1, n, 4) [m, m, m/s, m/s], ``radii`` (n,) [m], ``goals``
            (n, 2) [m], optional ``plans`` (T, n, N, 2) [m]).
        path: output file, ``.gif`` (Pillow) or ``.mp4`` (needs imageio-ffmpeg); parent folders
            are created.
        fps: frames per second; None plays in real time (at most `MAX_FPS`, striding samples).
            GIF frame delays are whole hundredths of a second.
        every: stride K >= 1: one frame every K samples (at least, with ``fps=None``; see
            `playback`).
        dpi: pixels per inch; the frames are ``round(figsize · dpi)`` pixels (MP4: rounded up
            to even sizes).
        figsize: (width, height) of a frame [in].
        trail: length of the fading trail [s].
        progress: a progress bar over frames on stderr (tqdm), shown only when stderr is a
            terminal.

    Returns:
        The path written.

    Raises:
        AnimationError: another suffix, MP4 without imageio-ffmpeg, a bad ``fps``/``every``/
            ``dpi``/``figsize``/``trail``, or an ffmpeg failure.
        ResourceError: a GIF whose frames (one byte per pixel, held until the file is written)
            would exceed the memory limit of `jvo.limits`.
    """
    from tqdm import tqdm

    from . import limits

    path = Path(path)
    suffix = output_format(path)
    for label, value in (("dpi", dpi), ("figsize width", figsize[0]), ("figsize height", figsize[1])):
        if not (math.isfinite(value) and value > 0):
            raise AnimationError(f"{label} must be a finite number > 0, got {value!r}")
    if not (math.isfinite(trail) and trail >= 0):
        raise AnimationError(f"trail must be a finite number >= 0 seconds, got {trail!r}")
    stride, fps = playback(run.tau, fps, every)
    frames = frame_indices(run.n_steps, stride)
    size = (round(figsize[0] * dpi), round(figsize[1] * dpi))
    if suffix == ".gif" and frames.size * size[0] * size[1] > limits.memory_limit():
        raise ResourceError(
            f"a GIF of {frames.size} frames of {size[0]}x{size[1]} pixels needs "
            f"{frames.size * size[0] * size[1] / 2**30:.1f} GiB: raise every, lower dpi, or write .mp4"
        )

    scene = _Scene(run, dpi=dpi, figsize=figsize, trail=trail)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Written under a temporary name, then renamed: an interrupted animation leaves no partial
    # file and keeps an older one.
    tmp = path.with_name(f".{path.stem}.{uuid.uuid4().hex[:12]}{suffix}")
    writer = _GifWriter(tmp, fps) if suffix == ".gif" else _Mp4Writer(tmp, fps, size)
    bar = tqdm(frames, desc=f"animate {path.name}", unit="frame", disable=None if progress else True)
    try:
        for k in bar:
            writer.append(scene.frame(int(k)))
        writer.close()
        os.replace(tmp, path)
    except BaseException:
        if isinstance(writer, _Mp4Writer):
            writer.abort()
        raise
    finally:
        bar.close()
        tmp.unlink(missing_ok=True)
    logger.info("wrote %s: %d frames at %.3g fps", path, frames.size, fps)
    return path
