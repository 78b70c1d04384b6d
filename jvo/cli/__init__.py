"""The ``jvo`` command line: ``jvo run …``, ``jvo plot RUN_DIR`` and the subcommands of ``jvo._cli_*``.

Further subcommands live in modules ``jvo/_cli_<name>.py`` that define ``register(subparsers)``
(argparse only at import; heavy imports inside the command functions); `main` finds them.

Every bad input ends the same way: exit status 2 and one line on stderr, ``jvo …: error: …``,
naming the flag or key and what it accepts; ``-v`` adds the traceback. Inputs are checked
before any planning starts (flags by their argparse types, parameters by `jvo.Params`, sizes by
`jvo.limits`). Errors the library raises on purpose (`bnb.InputError`, the base of `jvo.JvoError`
and `bnb.BnBError`), `UsageError` and file-system errors are reported so; anything else is a bug,
reported in one line with exit status 1 (and its traceback under ``-v``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import math
import sys
import traceback
from pathlib import Path

from .registry import PLANNER_NAMES as PLANNERS

log = logging.getLogger("jvo")

MAX_SEED = 2**63 - 1


class UsageError(Exception):
    """A bad command line found by a command (not by argparse): `main` prints it in one line
    and exits with status 2. The message names the flag and what it accepts."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``PROG: error: MESSAGE (see PROG --help)``, exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {_one_line(message)} (see {self.prog} --help)\n")


def _one_line(text) -> str:
    return " ".join(part.strip() for part in str(text).splitlines() if part.strip())


def int_range(lo: int, hi: int | None = None):
    """An argparse ``type``: an integer in ``[lo, hi]`` (``true``, ``2.5`` and ``x`` are refused)."""
    words = f"an integer >= {lo}" if hi is None else f"an integer in [{lo}, {hi}]"

    def parse(text: str) -> int:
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
    """``path`` as an output folder, created if missing; a `UsageError` when it is a file or
    cannot be created. Call it before any run starts."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag} {path} is a file, not a folder: give a folder path")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{flag} {path}: cannot create the folder ({exc.strerror or exc})") from None
    return path


def _setup_jax():
    import jax

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_platforms", "cpu")


def _circle_defaults(n: int) -> dict:
    """The paper's task for n agents: 20-agent circle (R 10 m, r 0.1 m, N 25, 12.5 s) for n >= 10,
    else the 4/6-agent comparison task (R 4 m, r 0.2 m, N 20, 5 s)."""
    if n >= 10:
        return dict(radius=10.0, agent_radius=0.1, horizon=25, duration=12.5)
    return dict(radius=4.0, agent_radius=0.2, horizon=20, duration=5.0)


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--planner",
        default="ours",
        choices=PLANNERS,
        help="'ours' (the project's defaults), 'paper' (the literal formulation), or a "
        "baseline: 'vo' (pure velocity obstacle), 'pbmpc' (position-based MPC), 'orca'",
    )
    p.add_argument("--horizon", type=int_range(1), help="prediction steps N")
    p.add_argument("--duration", type=POSITIVE, help="simulated time [s]")
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--delta", type=float, help="VO risk bound δ_i (default 0.1)")
    p.add_argument(
        "--epsilon",
        help="obstacle risk bound ε_i (default 0.01); a comma-separated list "
        "runs one closed loop per value and draws their paths on one map",
    )
    p.add_argument(
        "--noise",
        type=POSITIVE,
        default=1.0,
        help="scale of the process noise W (plant and planner), default 1",
    )
    p.add_argument(
        "--neighbours",
        choices=("all", "radius", "knn", "ttc"),
        help="neighbour set B_i (default: ttc filter)",
    )
    p.add_argument("--vo-horizon", type=POSITIVE, help="time-truncated VO T [s] (default: off)")
    p.add_argument("--vo-inflation", type=real_range(0.0), help="VO disc inflation [m] (default 0.1)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/NAME)")
    p.add_argument(
        "--dump-problems",
        action="store_true",
        help="also save every agent-step problem in bnb's npz form under OUT/problems",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument(
        "--animate",
        action="store_true",
        help="also record the plans and write OUT/run.gif, an animation of the run (see jvo animate)",
    )


def _params(args, horizon, scenario=None):
    """`jvo.Params` of a run: ``ours`` or ``paper`` defaults, then the scenario's own planner
    settings and noise, then the command-line overrides (``--horizon`` wins over the file)."""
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


def _float_list(text: str | None, option: str) -> list[float] | None:
    if text is None:
        return None
    try:
        values = [float(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"{option} expects a number or a comma-separated list, got {text!r}") from None
    if not values:
        raise UsageError(f"{option} expects at least one number, got {text!r}")
    return values


def _scenario(args):
    """The scenario of ``jvo run``: the antipodal circle, or a scenario file (TOML)."""
    import jvo

    if args.agents is not None:
        jvo.limits.check_run(args.agents, 1)  # before any (n,)-sized array, let alone (n, n)
    if args.scenario == "circle":
        n = args.agents if args.agents is not None else 4
        d = _circle_defaults(n)
        radius = args.radius if args.radius is not None else d["radius"]
        agent_radius = args.agent_radius if args.agent_radius is not None else d["agent_radius"]
        duration = args.duration if args.duration is not None else d["duration"]
        scen = jvo.scenarios.antipodal_circle(n, radius, agent_radius, duration=duration)
        return scen.replace(planner={"horizon": d["horizon"]})
    if args.scenario == "random":
        n = args.agents if args.agents is not None else 6
        scen = jvo.scenarios.random_team(
            n,
            seed=args.seed,
            extent=args.radius if args.radius is not None else 5.0,
            agent_radius=args.agent_radius if args.agent_radius is not None else 0.2,
        )
        return scen.replace(duration=args.duration) if args.duration is not None else scen
    if args.scenario == "corridor":
        scen = jvo.scenarios.corridor()
        return scen.replace(duration=args.duration) if args.duration is not None else scen
    path = Path(args.scenario)
    if path.suffix != ".toml":
        raise UsageError(
            f"unknown scenario {args.scenario!r}: use 'circle', 'corridor', 'random' or "
            "a scenario file (.toml)"
        )
    for flag in ("agents", "radius", "agent_radius"):
        if getattr(args, flag) is not None:
            raise UsageError(
                f"--{flag.replace('_', '-')} applies to 'circle' and 'random' only; edit {path} instead"
            )
    scen = jvo.scenarios.load(path)
    return scen.replace(duration=args.duration) if args.duration is not None else scen


def _steps(scen, params) -> int:
    """Control steps of a run: the scenario's duration over the sampling time."""
    return max(1, round(scen.duration / params.tau))


def _run_one(args, scen, params, out: Path, figures: bool = True):
    import jvo
    from jvo import metrics, plot

    out.mkdir(parents=True, exist_ok=True)
    planner = jvo.registry.make_planner(args.planner, params, scen)
    if args.dump_problems:
        planner.dump_dir = out / "problems"
    animate = getattr(args, "animate", False)
    run = jvo.simulate(
        scen, planner, steps=_steps(scen, params), seed=args.seed, progress=True, record_plans=animate
    )
    run.save(out / "run.npz")
    summary = metrics.summarize(run, scen)
    (out / "metrics.json").write_text(json.dumps(summary, indent=2))
    if figures:
        for path in plot.save_figures(run, out):
            log.info("wrote %s", path)
    if animate:
        from jvo.animate import animate as write_animation

        log.info("wrote %s", write_animation(run, out / "run.gif"))
    return run, summary


def cmd_run(args) -> int:
    _setup_jax()
    from jvo import limits, metrics

    scen = _scenario(args)
    epsilons = _float_list(args.epsilon, "--epsilon")
    # Every run's parameters and size are checked before the first run starts.
    sweep = []
    for eps in epsilons or [None]:
        args.epsilon = eps
        params = _params(args, args.horizon, scen)
        limits.check_scenario(scen, params, _steps(scen, params))
        sweep.append((eps, params))
    out = output_folder(args.out or Path("runs") / f"{scen.name}_{args.planner}_seed{args.seed}")
    if len(sweep) == 1:
        _, summary = _run_one(args, scen, sweep[0][1], out, figures=not args.no_figures)
        print(metrics.format_summary(summary))
        print(f"outputs in {out}/")
        return 0
    return _epsilon_sweep(args, scen, sweep, out)


def _epsilon_sweep(args, scen, sweep, out: Path) -> int:
    """``--epsilon a,b,c``: one run per obstacle risk bound (same seed), a table and the paper's
    corridor figure (every run's path on the map). ``sweep``: (ε, `jvo.Params`) pairs."""
    from jvo import plot

    runs, rows = [], []
    for eps, params in sweep:
        run, summary = _run_one(args, scen, params, out / f"epsilon_{eps:g}", figures=False)
        runs.append(run)
        rows.append((eps, summary))
    table = _sweep_table(rows)
    (out / "epsilon_sweep.md").write_text(table + "\n")
    print(table)
    if not args.no_figures:
        epsilons = [eps for eps, _ in sweep]
        path = plot.save_paths_by_parameter(
            runs,
            [f"ε = {e:g}" for e in epsilons],
            out / "paths.png",
            title=f"{scen.name}: paths by obstacle risk bound ε",
        )
        log.info("wrote %s", path)
    print(f"outputs in {out}/")
    return 0


def _sweep_table(rows) -> str:
    def fmt(value, spec=".3f"):
        return "–" if value is None else format(value, spec)

    lines = [
        "| ε | safe | reached | min obstacle clearance [m] | per obstacle [m] | path length [m] "
        "| soft steps | median solve [ms] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for eps, m in rows:
        per = ", ".join(fmt(c) for c in m.get("obstacle_clearances") or [])
        length = m.get("path_length_m")
        lines.append(
            f"| {eps:g} | {m['safe']} | {m['reached']} | {fmt(m['min_obstacle_clearance'])} | {per or '–'} "
            f"| {fmt(None if length is None else max(length), '.2f')} | {m['soft_steps']} "
            f"| {fmt(m['solve_time_ms']['median'], '.2f')} |"
        )
    return "\n".join(lines)


def cmd_plot(args) -> int:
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


def _subcommand_modules():
    import pkgutil

    import jvo

    names = sorted(m.name for m in pkgutil.iter_modules(jvo.__path__) if m.name.startswith("_cli_"))
    return [importlib.import_module(f"jvo.{name}") for name in names]


def main(argv=None) -> int:
    """Run the ``jvo`` command line on ``argv`` (default ``sys.argv[1:]``); returns the exit status:
    0 on success, 2 for a bad input (one line on stderr), 1 for an unexpected error."""
    parser = _Parser(prog="jvo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "-v", "--verbose", action="store_true", help="log progress, and print the traceback of an error"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="closed-loop run of a scenario")
    run.add_argument(
        "scenario",
        help="'circle' (antipodal circle), 'corridor' (the narrow corridor), "
        "'random' (random starts and goals; --radius is the half-width of the square) or "
        "a scenario file, e.g. scenarios/corridor.toml",
    )
    run.add_argument("--agents", type=int_range(1), help="circle: number of agents (default 4)")
    run.add_argument("--radius", type=POSITIVE, help="circle radius R [m]")
    run.add_argument("--agent-radius", type=POSITIVE, help="agent radius r_i [m]")
    _add_run_options(run)
    run.set_defaults(func=cmd_run)
    plot_p = sub.add_parser("plot", help="redraw the figures of a saved run")
    plot_p.add_argument("run_dir", type=Path)
    plot_p.add_argument("--agent", type=int_range(0), default=0, help="agent of the profile figures")
    plot_p.set_defaults(func=cmd_plot)
    for module in _subcommand_modules():
        module.register(sub)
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
    print(f"{prog}: error: {_one_line(message)}", file=sys.stderr)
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
