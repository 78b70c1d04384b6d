"""``jvo plot RUN_DIR``: redraw the figures of a saved run."""

from __future__ import annotations

from pathlib import Path

from .common import UsageError, int_range


def register(subparsers) -> None:
    """Add ``plot`` to the ``jvo`` subcommands."""
    p = subparsers.add_parser(
        "plot",
        help="redraw the figures of a saved run (a folder written by jvo run)",
        description="Redraw the PNG figures of RUN_DIR/run.npz into RUN_DIR.",
    )
    p.add_argument("run_dir", type=Path, help="a folder written by jvo run (holding run.npz)")
    p.add_argument("--agent", type=int_range(0), default=0, help="agent of the profile figures")
    p.set_defaults(func=cmd_plot)


def cmd_plot(args) -> int:
    """``jvo plot``: write the figures of a saved run next to it and print their paths; returns 0."""
    import jvo
    from jvo import plot

    if not args.run_dir.is_dir():
        raise UsageError(f"RUN_DIR {args.run_dir} is not a folder: give the folder holding run.npz")
    run = jvo.Run.load(args.run_dir / "run.npz")
    if not args.agent < run.n_agents:
        raise UsageError(
            f"--agent must be in [0, {run.n_agents - 1}] for this run of {run.n_agents} "
            f"agents, got {args.agent}"
        )
    for path in plot.save_figures(run, args.run_dir, agent=args.agent):
        print(path)
    return 0
