"""The ``jvo`` command line.

``jvo run`` plans and simulates a scenario, ``jvo plot`` and ``jvo animate`` show a saved run,
``jvo compare`` runs several planners on one scenario, ``jvo study`` runs resumable Monte-Carlo
studies. Each subcommand is a module of this package with a ``register(subparsers)`` function,
listed in `COMMANDS` (argparse only at import; heavy imports inside the command functions).

Every bad input ends the same way: exit status 2 and one line on stderr, ``jvo …: error: …``,
naming the flag or key and what it accepts; ``-v`` adds the traceback. Inputs are checked
before any planning starts (flags by their argparse types, parameters by `jvo.Params`, sizes by
`jvo.limits`). Errors the library raises on purpose (`bnb.InputError`, the base of `jvo.JvoError`
and `bnb.BnBError`), `UsageError` and file-system errors are reported so; anything else is a bug,
reported in one line with exit status 1 (and its traceback under ``-v``).
"""

from __future__ import annotations

import argparse
import logging
import sys
import traceback

from . import animate, compare, plot, run, study
from .common import OneLineParser, UsageError, one_line

__all__ = ["COMMANDS", "UsageError", "main"]

COMMANDS = (run, plot, animate, compare, study)
"""The subcommands, in the order ``jvo --help`` lists them."""

DESCRIPTION = """Risk-bounded motion planning of stochastic multi-agent systems with velocity obstacles.

Every agent plans with a chance-constrained MPC whose collision-avoidance rows are velocity
obstacles tightened to a risk bound; the disjunctions are solved by jvo's own branch-and-bound.

examples:
  jvo run circle --agents 20               the paper's 20-agent circle; figures under runs/
  jvo animate runs/circle20_ours_seed0     an animation of that run
  jvo compare circle --agents 6            jvo against the baselines on one scenario
  jvo study noise --scenario circle6 --runs 100 --out OUT
                                           a Monte-Carlo study (resumable)

Run "jvo command --help" for its options."""


def main(argv=None) -> int:
    """Run the ``jvo`` command line on ``argv`` (default ``sys.argv[1:]``); returns the exit status:
    0 on success, 2 for a bad input (one line on stderr), 1 for an unexpected error."""
    parser = OneLineParser(
        prog="jvo", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "-v", "--verbose", action="store_true", help="log progress, and print the traceback of an error"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="command")
    for command in COMMANDS:
        command.register(sub)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a one-line error (2, see `_Parser`)
        return exc.code if isinstance(exc.code, int) else 2
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
    return _run_command(args)


def _run_command(args) -> int:
    prog = " ".join(
        [
            "jvo",
            args.command,
            *(v for k, v in vars(args).items() if k.endswith("_command") and isinstance(v, str)),
        ]
    )
    try:
        return args.func(args)
    except SystemExit as exc:
        if not isinstance(exc.code, str):
            raise
        error, message, status = exc, exc.code, 2
    except Exception as exc:  # noqa: BLE001 - every error ends in one line (see the module docstring)
        error, (message, status) = exc, _describe(exc)
    if args.verbose:
        traceback.print_exception(error)
    print(f"{prog}: error: {one_line(message)}", file=sys.stderr)
    return status


def _describe(exc: Exception) -> tuple[str, int]:
    """(message, exit status) of an error a command raised."""
    import bnb

    if isinstance(exc, UsageError | bnb.InputError):
        return str(exc), 2
    if isinstance(exc, OSError):  # a path that cannot be read or written
        return (f"{exc.filename}: " if exc.filename else "") + str(exc.strerror or exc), 2
    if isinstance(exc, MemoryError):
        return (
            "out of memory: lower the horizon, the agents or the duration (and "
            "JVO_MEMORY_LIMIT_GB, the limit of the memory estimate)"
        ), 2
    return (
        f"internal error {type(exc).__name__}: {exc} (a bug; rerun with -v for the traceback and report it)"
    ), 1
