"""The ``jvo`` command line: ``jvo run …``, ``jvo plot RUN_DIR`` and the subcommands of ``jvo._cli_*``.

Further subcommands live in modules ``jvo/_cli_<name>.py`` that define ``register(subparsers)``
(argparse only at import; heavy imports inside the command functions); `main` finds them.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import sys
from pathlib import Path

from .registry import PLANNER_NAMES as PLANNERS

log = logging.getLogger("jvo")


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
    p.add_argument("--planner", default="ours", choices=PLANNERS,
                   help="'ours' (the project's defaults), 'paper' (the literal formulation), or a "
                   "baseline: 'vo' (pure velocity obstacle), 'pbmpc' (position-based MPC), 'orca'")
    p.add_argument("--horizon", type=int, help="prediction steps N")
    p.add_argument("--duration", type=float, help="simulated time [s]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--delta", type=float, help="VO risk bound δ_i (default 0.1)")
    p.add_argument("--epsilon", type=float, help="obstacle risk bound ε_i (default 0.01)")
    p.add_argument("--noise", type=float, default=1.0,
                   help="scale of the process noise W (plant and planner), default 1")
    p.add_argument("--neighbours", choices=("all", "radius", "knn", "ttc"),
                   help="neighbour set B_i (default: ttc filter)")
    p.add_argument("--vo-horizon", type=float, help="time-truncated VO T [s] (default: off)")
    p.add_argument("--vo-inflation", type=float, help="VO disc inflation [m] (default 0.1)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/NAME)")
    p.add_argument("--dump-problems", action="store_true",
                   help="also save every agent-step problem in bnb's npz form under OUT/problems")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")


def _params(args, horizon):
    import numpy as np

    import jvo

    base = jvo.Params.paper if args.planner == "paper" else jvo.Params
    changes = {"horizon": horizon}
    for name in ("delta", "epsilon", "neighbours", "vo_horizon", "vo_inflation"):
        value = getattr(args, name)
        if value is not None:
            changes[name] = value
    params = base(**changes)
    if args.noise != 1.0:
        if not args.noise > 0:
            raise SystemExit(f"--noise must be > 0, got {args.noise}")
        params = params.replace(W=np.asarray(params.W) * args.noise)
    return params


def cmd_run(args) -> int:
    _setup_jax()
    import jvo
    from jvo import metrics, plot

    if args.scenario != "circle":
        raise SystemExit(f"unknown scenario {args.scenario!r}: use 'circle'")
    d = _circle_defaults(args.agents)
    radius = args.radius if args.radius is not None else d["radius"]
    agent_radius = args.agent_radius if args.agent_radius is not None else d["agent_radius"]
    horizon = args.horizon if args.horizon is not None else d["horizon"]
    duration = args.duration if args.duration is not None else d["duration"]
    scen = jvo.scenarios.antipodal_circle(args.agents, radius, agent_radius, duration=duration)
    params = _params(args, horizon)
    out = args.out or Path("runs") / f"{scen.name}_{args.planner}_seed{args.seed}"
    out.mkdir(parents=True, exist_ok=True)
    planner = jvo.registry.make_planner(args.planner, params, scen)
    if args.dump_problems:
        planner.dump_dir = out / "problems"
    steps = max(1, round(duration / params.tau))
    run = jvo.simulate(scen, planner, steps=steps, seed=args.seed, progress=True)
    run.save(out / "run.npz")
    summary = metrics.summarize(run, scen)
    (out / "metrics.json").write_text(json.dumps(summary, indent=2))
    print(metrics.format_summary(summary))
    if not args.no_figures:
        for path in plot.save_figures(run, out):
            log.info("wrote %s", path)
    print(f"outputs in {out}/")
    return 0


def cmd_plot(args) -> int:
    import jvo
    from jvo import plot

    run = jvo.Run.load(args.run_dir / "run.npz")
    for path in plot.save_figures(run, args.run_dir, agent=args.agent):
        print(path)
    return 0


def _subcommand_modules():
    import pkgutil

    import jvo

    names = sorted(m.name for m in pkgutil.iter_modules(jvo.__path__) if m.name.startswith("_cli_"))
    return [importlib.import_module(f"jvo.{name}") for name in names]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="jvo", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="closed-loop run of a scenario")
    run.add_argument("scenario", help="'circle' (antipodal circle)")
    run.add_argument("--agents", type=int, default=4)
    run.add_argument("--radius", type=float, help="circle radius R [m]")
    run.add_argument("--agent-radius", type=float, help="agent radius r_i [m]")
    _add_run_options(run)
    run.set_defaults(func=cmd_run)
    plot_p = sub.add_parser("plot", help="redraw the figures of a saved run")
    plot_p.add_argument("run_dir", type=Path)
    plot_p.add_argument("--agent", type=int, default=0, help="agent of the profile figures")
    plot_p.set_defaults(func=cmd_plot)
    for module in _subcommand_modules():
        module.register(sub)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except Exception as exc:  # noqa: BLE001 - the CLI reports library errors in one line
        from jvo import JvoError

        if isinstance(exc, JvoError):
            print(f"jvo: error: {exc}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
