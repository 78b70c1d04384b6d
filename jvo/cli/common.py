"""What the subcommands of `jvo.cli` share: argument types with one-line errors, `UsageError`,
output folders, the JAX set-up and the `jvo.Params` of a run from its flags."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

__all__ = [
    "MAX_SEED",
    "POSITIVE",
    "SEED",
    "OneLineParser",
    "UsageError",
    "float_list",
    "int_range",
    "one_line",
    "output_folder",
    "real_range",
    "run_params",
    "setup_jax",
]

MAX_SEED = 2**63 - 1


class UsageError(Exception):
    """A bad command line found by a command (not by argparse): `jvo.cli.main` prints it in one
    line and exits with status 2. The message names the flag and what it accepts."""


class OneLineParser(argparse.ArgumentParser):
    """argparse with one-line errors: ``PROG: error: MESSAGE (see PROG --help)``, exit status 2."""

    def error(self, message):
        """Print ``message`` in one line with the usage hint and exit with status 2."""
        self.exit(2, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")


def one_line(text) -> str:
    """``text`` with its lines joined by single spaces."""
    return " ".join(part.strip() for part in str(text).splitlines() if part.strip())


def int_range(lo: int, hi: int | None = None):
    """An argparse ``type``: an integer in ``[lo, hi]`` (``true``, ``2.5`` and ``x`` are refused)."""
    words = f"an integer >= {lo}" if hi is None else f"an integer in [{lo}, {hi}]"

    def parse(text: str) -> int:
        """``text`` as an integer in the range, else an `argparse.ArgumentTypeError`."""
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {words}, got {text!r}") from None
        if value < lo or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"expected {words}, got {text!r}")
        return value

    parse.__name__ = words
    return parse


def real_range(lo: float = -math.inf, hi: float = math.inf, *, low_open: bool = False, unit: str = ""):
    """An argparse ``type``: a finite number in ``[lo, hi]`` (``(lo, hi]`` with ``low_open``)."""
    if lo == 0 and low_open and hi == math.inf:
        words = "a finite number > 0"
    elif hi == math.inf:
        words = f"a finite number >= {lo:g}"
    else:
        words = f"a number in {'(' if low_open else '['}{lo:g}, {hi:g}]"
    words += f" {unit}" if unit else ""

    def parse(text: str) -> float:
        """``text`` as a finite number in the range, else an `argparse.ArgumentTypeError`."""
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {words}, got {text!r}") from None
        if not (math.isfinite(value) and (value > lo if low_open else value >= lo) and value <= hi):
            raise argparse.ArgumentTypeError(f"expected {words}, got {text!r}")
        return value

    parse.__name__ = words
    return parse


POSITIVE = real_range(0.0, low_open=True)
SEED = int_range(0, MAX_SEED)


def output_folder(path: Path, flag: str = "--out") -> Path:
    """``path`` as an output folder, created if missing. Call it before any run starts.

    Args:
        path: the folder.
        flag: the option that gave it, for the message.

    Raises:
        UsageError: ``path`` is a file or cannot be created.
    """
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag} {path} is a file, not a folder: give a folder path")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{flag} {path}: cannot create the folder ({exc.strerror or exc})") from None
    return path


def setup_jax() -> None:
    """float64 on the CPU, as every solver-facing array of jvo needs (call before any JAX work)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_platforms", "cpu")


def run_params(args, horizon, scenario=None):
    """`jvo.Params` of a run: ``ours`` or ``paper`` defaults, then the scenario's own planner
    settings and noise, then the command-line overrides (``--horizon`` wins over the file).

    Args:
        args: the parsed flags (``planner``, ``noise`` and the optional ``delta``, ``epsilon``,
            ``neighbours``, ``vo_horizon``, ``vo_inflation``).
        horizon: the prediction steps N, or None for the scenario's or the default.
        scenario: the `jvo.Scenario`, or None.

    Raises:
        UsageError: a flag's value is refused by `jvo.Params`, named with its flag.
    """
    import numpy as np

    import jvo
    from jvo import ParamsError

    base = jvo.Params.paper() if args.planner == "paper" else jvo.Params()
    if scenario is not None:
        base = scenario.params(base)
    changes = {"horizon": horizon} if horizon is not None else {}
    for name in ("delta", "epsilon", "neighbours", "vo_horizon", "vo_inflation"):
        value = getattr(args, name, None)
        if value is not None:
            changes[name] = value
    for name, value in changes.items():  # an invalid value is reported with its flag
        try:
            base.replace(**{name: value})
        except ParamsError as exc:
            raise UsageError(f"--{name.replace('_', '-')} {value}: {exc}") from None
    params = base.replace(**changes)
    if args.noise != 1.0:
        if not (math.isfinite(args.noise) and args.noise > 0):
            raise UsageError(f"--noise must be a finite number > 0, got {args.noise!r}")
        params = params.replace(W=np.asarray(params.W) * args.noise)
    return params


def float_list(text: str | None, option: str) -> list[float] | None:
    """A comma-separated list of numbers given to ``option`` (None when ``text`` is None).

    Args:
        text: the flag's value, e.g. ``"0.01,0.05"``.
        option: the flag, for the message.

    Raises:
        UsageError: not a number or a list of numbers.
    """
    if text is None:
        return None
    try:
        values = [float(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"{option} expects a number or a comma-separated list, got {text!r}") from None
    if not values:
        raise UsageError(f"{option} expects at least one number, got {text!r}")
    return values
