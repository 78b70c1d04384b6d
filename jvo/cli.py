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
    p.add_argument("--epsilon", help="obstacle risk bound ε_i (default 0.01); a comma-separated list "
                   "runs one closed loop per value and draws their paths on one map")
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


def _params(args, horizon, scenario=None):
    """`jvo.Params` of a run: ``ours`` or ``paper`` defaults, then the scenario's own planner
    settings and noise, then the command-line overrides (``--horizon`` wins over the file)."""
    import numpy as np

    import jvo

    base = jvo.Params.paper() if args.planner == "paper" else jvo.Params()
    if scenario is not None:
        base = scenario.params(base)
    changes = {"horizon": horizon} if horizon is not None else {}
    for name in ("delta", "epsilon", "neighbours", "vo_horizon", "vo_inflation"):
        value = getattr(args, name, None)
        if value is not None:
            changes[name] = value
    params = base.replace(**changes)
    if args.noise != 1.0:
        if not args.noise > 0:
            raise SystemExit(f"--noise must be > 0, got {args.noise}")
        params = params.replace(W=np.asarray(params.W) * args.noise)
    return params


def _float_list(text: str | None, option: str) -> list[float] | None:
    if text is None:
        return None
    try:
        values = [float(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise SystemExit(f"{option} expects a number or a comma-separated list, got {text!r}") from None
    if not values:
        raise SystemExit(f"{option} expects at least one number, got {text!r}")
    return values


def _scenario(args):
    """The scenario of ``jvo run``: the antipodal circle, or a scenario file (TOML)."""
    import jvo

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
            n, seed=args.seed, extent=args.radius if args.radius is not None else 5.0,
            agent_radius=args.agent_radius if args.agent_radius is not None else 0.2,
        )
        return scen.replace(duration=args.duration) if args.duration is not None else scen
    if args.scenario == "corridor":
        scen = jvo.scenarios.corridor()
        return scen.replace(duration=args.duration) if args.duration is not None else scen
    path = Path(args.scenario)
    if path.suffix != ".toml":
        raise SystemExit(f"unknown scenario {args.scenario!r}: use 'circle', 'corridor', 'random' or "
                         "a scenario file (.toml)")
    for flag in ("agents", "radius", "agent_radius"):
        if getattr(args, flag) is not None:
            raise SystemExit(f"--{flag.replace('_', '-')} applies to 'circle' only; edit {path} instead")
    scen = jvo.scenarios.load(path)
    return scen.replace(duration=args.duration) if args.duration is not None else scen


def _run_one(args, scen, params, out: Path, figures: bool = True):
    import jvo
    from jvo import metrics, plot

    out.mkdir(parents=True, exist_ok=True)
    planner = jvo.registry.make_planner(args.planner, params, scen)
    if args.dump_problems:
        planner.dump_dir = out / "problems"
    steps = max(1, round(scen.duration / params.tau))
    run = jvo.simulate(scen, planner, steps=steps, seed=args.seed, progress=True)
    run.save(out / "run.npz")
    summary = metrics.summarize(run, scen)
    (out / "metrics.json").write_text(json.dumps(summary, indent=2))
    if figures:
        for path in plot.save_figures(run, out):
            log.info("wrote %s", path)
    return run, summary


def cmd_run(args) -> int:
    _setup_jax()
    from jvo import metrics

    scen = _scenario(args)
    epsilons = _float_list(args.epsilon, "--epsilon")
    out = args.out or Path("runs") / f"{scen.name}_{args.planner}_seed{args.seed}"
    if epsilons is None or len(epsilons) == 1:
        args.epsilon = epsilons[0] if epsilons else None
        params = _params(args, args.horizon, scen)
        _, summary = _run_one(args, scen, params, out, figures=not args.no_figures)
        print(metrics.format_summary(summary))
        print(f"outputs in {out}/")
        return 0
    return _epsilon_sweep(args, scen, epsilons, out)


def _epsilon_sweep(args, scen, epsilons, out: Path) -> int:
    """``--epsilon a,b,c``: one run per obstacle risk bound (same seed), a table and the paper's
    corridor figure (every run's path on the map)."""
    from jvo import plot

    runs, rows = [], []
    for eps in epsilons:
        args.epsilon = eps
        params = _params(args, args.horizon, scen)
        run, summary = _run_one(args, scen, params, out / f"epsilon_{eps:g}", figures=False)
        runs.append(run)
        rows.append((eps, summary))
    table = _sweep_table(rows)
    (out / "epsilon_sweep.md").write_text(table + "\n")
    print(table)
    if not args.no_figures:
        path = plot.save_paths_by_parameter(runs, [f"ε = {e:g}" for e in epsilons], out / "paths.png",
                                            title=f"{scen.name}: paths by obstacle risk bound ε")
        log.info("wrote %s", path)
    print(f"outputs in {out}/")
    return 0


def _sweep_table(rows) -> str:
    def fmt(value, spec=".3f"):
        return "–" if value is None else format(value, spec)

    lines = ["| ε | safe | reached | min obstacle clearance [m] | per obstacle [m] | path length [m] "
             "| soft steps | median solve [ms] |", "|---|---|---|---|---|---|---|---|"]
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
    run.add_argument("scenario", help="'circle' (antipodal circle), 'corridor' (the narrow corridor), "
                     "'random' (random starts and goals; --radius is the half-width of the square) or "
                     "a scenario file, e.g. scenarios/corridor.toml")
    run.add_argument("--agents", type=int, help="circle: number of agents (default 4)")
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
