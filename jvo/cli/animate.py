"""``jvo animate RUN_DIR``: an animation (GIF or MP4) of a saved run."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import POSITIVE, UsageError, int_range

_DESCRIPTION = """\
Animate a run saved by `jvo run ... --out RUN_DIR` (its RUN_DIR/run.npz).

Every frame shows the agents as discs of their true radius (a red rim: that step used the
soft fallback), their goals (crosses), a fading trail of the last second, the static
obstacles, and each agent's predicted plan over the MPC horizon (dashed) when the run
recorded plans (`jvo run ... --animate` does). The title gives the simulated time.

The format follows the suffix of --out: .gif (Pillow, always available) or .mp4 (needs
imageio-ffmpeg: pip install 'jvo[animate]'). By default playback is real time: one frame
per sample (1/tau frames per second), striding over samples to stay at or under 30 fps."""

_EXAMPLES = """\
examples:
  jvo run circle --agents 6 --out runs/six
  jvo animate runs/six                        # writes runs/six/run.gif
  jvo animate runs/six --out six.mp4 --every 2 --dpi 150
  jvo run circle --agents 6 --out runs/six --animate   # run, record plans, animate"""


def register(subparsers) -> None:
    """Add ``animate`` to the ``jvo`` subcommands."""
    p = subparsers.add_parser(
        "animate",
        help="animate a saved run (GIF, or MP4 with imageio-ffmpeg)",
        description=_DESCRIPTION,
        epilog=_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "run_dir", type=Path, metavar="RUN_DIR", help="folder holding run.npz (from jvo run --out)"
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="FILE",
        help="output file, .gif or .mp4 (default RUN_DIR/run.gif)",
    )
    p.add_argument(
        "--fps",
        type=POSITIVE,
        default=None,
        help="frames per second (default: real time, 1/(tau*stride), at most 30)",
    )
    p.add_argument(
        "--every",
        type=int_range(1),
        default=1,
        metavar="K",
        help="draw every K-th sample (default 1; without --fps, raised as far as real-time "
        "playback at <= 30 fps needs)",
    )
    p.add_argument(
        "--dpi",
        type=int_range(10, 600),
        default=100,
        help="pixels per inch of the 6.4 x 6.4 in frame (default 100: 640 x 640 pixels)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_animate)


def cmd_animate(args) -> int:
    """``jvo animate``: write the animation of a saved run and print its path; returns 0."""
    import jvo
    from jvo.animate import animate, output_format

    if not args.run_dir.is_dir():
        raise UsageError(f"RUN_DIR {args.run_dir} is not a folder: give the folder holding run.npz")
    out = args.out if args.out is not None else args.run_dir / "run.gif"
    if out.is_dir():
        raise UsageError(f"--out {out} is a folder: give a file name ending in .gif or .mp4")
    output_format(out)  # the format and its dependency, before the run is read
    run = jvo.Run.load(args.run_dir / "run.npz")
    path = animate(run, out, fps=args.fps, every=args.every, dpi=args.dpi, progress=not args.no_progress)
    print(path)
    return 0
