"""``jvo study noise …`` (a Monte-Carlo closed-loop study) and ``jvo study summary DIR``."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from .common import SEED, UsageError, int_range, output_folder, setup_jax


def _floats(text: str) -> tuple[float, ...]:
    """``--noise``: comma-separated finite numbers > 0."""
    try:
        values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        values = ()
    if not values or not all(math.isfinite(v) and v > 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated finite numbers > 0, got {text!r}")
    return values


def _names(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def _split_top(text: str) -> list[str]:
    """``text`` split at the commas outside brackets (``[1,2],[3,4]`` is two values)."""
    parts, depth, start = [], 0, 0
    for i, c in enumerate(text):
        depth += (c == "[") - (c == "]")
        if c == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    return [*parts, text[start:]]


def parse_assignment(text: str, many: bool):
    """``--set NAME=VALUE`` / ``--param NAME=V1,V2``: values parsed with the types of the
    `jvo.Params` field (`jvo.Params.parse_field`), hashable.

    Args:
        text: the flag's value.
        many: ``--param``: a comma-separated list of distinct values (commas inside brackets
            belong to one value).

    Returns:
        ``(name, value)``, or ``(name, values)`` as a tuple when `many`.

    Raises:
        argparse.ArgumentTypeError: no ``=``, an unknown field, a bad or repeated value.
    """
    from .. import Params, ParamsError

    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE{'S' if many else ''}, got {text!r}")
    name, values = text.split("=", 1)
    name = name.strip().replace("-", "_")
    try:
        if many:
            parsed = tuple(Params.parse_field(name, v) for v in _split_top(values))
            if len(set(map(repr, parsed))) != len(parsed):
                raise ParamsError(f"{name}: repeated values in {values!r}")
            return name, parsed
        return name, Params.parse_field(name, values)
    except ParamsError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None


def register(subparsers) -> None:
    """Add ``study`` and its subcommands ``noise`` and ``summary`` to the ``jvo`` subcommands."""
    study = subparsers.add_parser("study", help="Monte-Carlo closed-loop studies (resumable)")
    sub = study.add_subparsers(dest="study_command", required=True)
    noise = sub.add_parser(
        "noise",
        help="a grid of noisy closed-loop runs: scenario x planner x noise x params x seeds",
        description="Runs that finished already (rows under OUT/parts) are skipped: rerun the same "
        "command to resume an interrupted study.",
    )
    noise.add_argument(
        "--scenario",
        action="append",
        required=True,
        help="scenario file (.toml), a name under scenarios/, or circleN; repeatable",
    )
    noise.add_argument(
        "--planners",
        type=_names,
        default=("ours",),
        help="comma-separated planner names (ours, paper, vo, pbmpc, orca)",
    )
    noise.add_argument(
        "--noise",
        type=_floats,
        default=(0.25, 1.0, 4.0),
        help="comma-separated scales of W, plant and planner (default 0.25,1,4)",
    )
    noise.add_argument("--runs", type=int_range(1, 10**6), default=100, help="runs per configuration")
    noise.add_argument("--seed", type=SEED, default=0, help="study seed (every run's noise derives from it)")
    noise.add_argument(
        "--steps", type=int_range(1), help="control steps per run (default: the scenario's duration)"
    )
    noise.add_argument("--horizon", type=int_range(1), help="prediction steps N (default: the scenario's)")
    noise.add_argument(
        "--param",
        action="append",
        default=[],
        type=lambda t: parse_assignment(t, True),
        metavar="NAME=V1,V2",
        help="sweep a jvo.Params field over values; repeatable",
    )
    noise.add_argument(
        "--set",
        action="append",
        default=[],
        type=lambda t: parse_assignment(t, False),
        metavar="NAME=VALUE",
        help="fix a jvo.Params field for every run; repeatable",
    )
    noise.add_argument("--out", type=Path, required=True, help="study directory")
    where = noise.add_mutually_exclusive_group()
    where.add_argument(
        "--workers", type=int_range(1), help="K worker processes (a Dask LocalCluster by default)"
    )
    where.add_argument(
        "--scheduler",
        help="address of an existing Dask scheduler, e.g. tls://host:8786. It must "
        "be trusted: Dask unpickles tasks and results, so it can run code here and on the workers. "
        "tcp:// has no encryption or authentication; for tls:// set Dask's configuration "
        "(distributed.comm.tls.ca-file, .client.cert, .client.key, distributed.comm.require-"
        "encryption; or jvo.study.run_study(security=distributed.security.Security(...)))",
    )
    noise.add_argument(
        "--dashboard-address",
        default="127.0.0.1:0",
        metavar="HOST:PORT",
        help="the local Dask cluster's dashboard (default 127.0.0.1:0: this machine "
        "only, a free port; :0 or 0.0.0.0:PORT exposes it on every interface)",
    )
    noise.add_argument(
        "--force",
        action="store_true",
        help="OUT holds another specification (seed, grid, scenario contents, "
        "parameters, code version): add this one as a new configuration beside it "
        "instead of refusing (rows of the two are never pooled)",
    )
    noise.add_argument(
        "--executor",
        choices=("inprocess", "processes", "dask"),
        help="default: dask with --workers/--scheduler, else inprocess",
    )
    noise.add_argument("--batch-size", type=int_range(1), default=4, help="runs per lockstep batch (task)")
    noise.add_argument("--trajectories", action="store_true", help="keep every run under OUT/trajectories")
    noise.add_argument("--retries", type=int_range(0), default=2, help="retries of a failed task")
    noise.add_argument("--no-progress", action="store_true")
    noise.set_defaults(func=cmd_noise)
    summary = sub.add_parser("summary", help="print a study's table (markdown) and draw its figures")
    summary.add_argument("out", type=Path, help="study directory")
    summary.add_argument("--no-figures", action="store_true")
    summary.set_defaults(func=cmd_summary)


def cmd_noise(args) -> int:
    """``jvo study noise``: run or resume a study and print its summary; returns the exit status."""
    setup_jax()
    from .. import study

    fixed = dict(args.set)
    if args.horizon is not None:
        fixed["horizon"] = args.horizon
    spec = study.StudySpec(
        scenarios=tuple(args.scenario),
        planners=args.planners,
        noise=args.noise,
        grid=tuple(args.param),
        fixed=tuple(sorted(fixed.items())),
        runs=args.runs,
        seed=args.seed,
        steps=args.steps,
        batch_size=args.batch_size,
    )
    executor = args.executor or ("dask" if (args.workers or args.scheduler) else "inprocess")
    _check_noise_args(args, spec, executor)
    try:
        result = study.run_study(
            spec,
            args.out,
            executor=executor,
            workers=args.workers,
            scheduler=args.scheduler,
            trajectories=args.trajectories,
            progress=not args.no_progress,
            retries=args.retries,
            force=args.force,
            dashboard_address=args.dashboard_address,
        )
    except KeyboardInterrupt:
        print(
            f"\ninterrupted; finished runs are saved in {args.out}/: rerun the same command to resume",
            file=sys.stderr,
        )
        return 130
    print(
        f"{result.n_new} runs done, {result.n_skipped} already finished, in {result.wall_s:.1f} s; "
        f"results in {args.out}/runs.parquet"
    )
    _print_summary(args.out, figures=False)
    return 0


def _check_noise_args(args, spec, executor: str) -> None:
    """What ``jvo study noise`` can refuse before the first run: the executor's workers, the
    output folder, and every configuration's parameters and memory estimate."""
    from .. import limits

    if executor == "processes" and args.workers is None:
        raise UsageError("--executor processes needs --workers K (an integer >= 1)")
    if args.out.exists() and not args.out.is_dir():
        output_folder(args.out)  # the message of a file given as a folder
    for config in spec.configs():
        scen, params, steps = config.build()
        limits.check_scenario(scen, params, steps, runs=min(spec.batch_size, spec.runs))


def _print_summary(out: Path, figures: bool) -> None:
    from .. import study

    table = study.load_table(out)
    if table is None or table.num_rows == 0:
        raise UsageError(
            f"{out} holds no finished runs (no rows under {out}/parts): run "
            "`jvo study noise --out` into it first"
        )
    summary = study.summarize_table(table)
    text = study.format_markdown(summary)
    print(text)
    (out / "summary.md").write_text(text + "\n")
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if figures and summary:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        for name, draw in (("success_rate", study.plot_success), ("min_distance", study.plot_min_distance)):
            fig, ax = plt.subplots(figsize=(5, 3.5))
            draw(summary, ax=ax)
            fig.tight_layout()
            fig.savefig(out / f"{name}.png", dpi=120)
            plt.close(fig)
            print(out / f"{name}.png")


def cmd_summary(args) -> int:
    """``jvo study summary``: print (and plot) the summary of a study folder; returns 0."""
    if not (args.out / "study.json").exists() and not (args.out / "runs.parquet").exists():
        raise UsageError(f"{args.out} is not a study directory (no study.json)")
    _print_summary(args.out, figures=not args.no_figures)
    return 0
