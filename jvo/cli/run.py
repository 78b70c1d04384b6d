"""``jvo run SCENARIO``: one closed loop (or one per ``--epsilon``), its metrics and figures."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

from ..registry import PLANNER_NAMES as PLANNERS
from .common import (
    POSITIVE,
    SEED,
    UsageError,
    float_list,
    int_range,
    output_folder,
    real_range,
    run_params,
    setup_jax,
)

log = logging.getLogger("jvo")

HELP = "plan and simulate a scenario in closed loop; write its metrics, figures and run.npz"

DESCRIPTION = """Plan every agent of a scenario with the chance-constrained MPC (or a baseline),
simulate the closed loop with process noise, print the metrics and write OUT/run.npz,
OUT/metrics.json and the figures (trajectories, snapshots, speeds, inputs, solve times).

examples:
  jvo run circle --agents 20                    the paper's 20-agent circle
  jvo run scenarios/suite/door.toml --seed 3    a scenario file
  jvo run scenarios/corridor.toml --epsilon 0.1,0.01,0.001
  jvo run circle --agents 6 --planner orca --animate"""


def register(subparsers) -> None:
    """Add ``run`` to the ``jvo`` subcommands."""
    run = subparsers.add_parser(
        "run", help=HELP, description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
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


def _scenario(args):
    """The scenario of ``jvo run``: the antipodal circle, or a scenario file (TOML)."""
    import jvo

    if args.agents is not None:
        jvo.limits.check_run(args.agents, 1)  # before any (n,)-sized array, let alone (n, n)
    if args.scenario == "circle":
        n = args.agents if args.agents is not None else 4
        d = jvo.scenarios.circle_task(n)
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
    """``jvo run``: check every run's size, simulate, write the outputs; returns the exit status."""
    setup_jax()
    from jvo import limits, metrics

    scen = _scenario(args)
    epsilons = float_list(args.epsilon, "--epsilon")
    # Every run's parameters and size are checked before the first run starts.
    sweep = []
    for eps in epsilons or [None]:
        args.epsilon = eps
        params = run_params(args, args.horizon, scen)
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
