"""``jvo compare``: several planners on the same scenario and seeds, one table and the figures."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .common import POSITIVE, SEED, UsageError, int_range, output_folder, run_params, setup_jax


def register(subparsers) -> None:
    """Add ``compare`` to the ``jvo`` subcommands."""
    p = subparsers.add_parser(
        "compare",
        help="run several planners on one scenario and seed; table and figures",
        description="Run planners on the same antipodal circle and seeds (same noise), write "
        "OUT/table.md, OUT/table.json, every run under OUT/<planner>/seed<S>/, and the "
        "comparison figures of the first seed (trajectories side by side, velocity and input "
        "of one agent, computing time per agent-step).",
    )
    p.add_argument("scenario", help="'circle' (antipodal circle)")
    p.add_argument("--agents", type=int_range(1), default=4)
    p.add_argument("--radius", type=POSITIVE, help="circle radius R [m]")
    p.add_argument("--agent-radius", type=POSITIVE, help="agent radius r_i [m]")
    p.add_argument(
        "--planners",
        default="ours,vo,pbmpc,orca",
        help="comma-separated planner specs NAME[:key=value;key=value], e.g. "
        "'ours,vo,pbmpc,pbmpc:d_safe=0.5,orca:perturb=0.01' (default: %(default)s)",
    )
    p.add_argument(
        "--seeds", type=_seeds, default=(0,), help="comma-separated run seeds, integers >= 0 (default 0)"
    )
    p.add_argument("--horizon", type=int_range(1), help="prediction steps N")
    p.add_argument("--duration", type=POSITIVE, help="simulated time [s]")
    p.add_argument("--delta", type=float, help="VO risk bound δ_i (default 0.1)")
    p.add_argument("--noise", type=POSITIVE, default=1.0, help="scale of the process noise W")
    p.add_argument("--agent", type=int_range(0), default=0, help="agent of the profile figures")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/compare_*)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=cmd_compare)


def _spec_name(spec: str) -> str:
    return spec.partition(":")[0].strip()


def _seeds(text: str) -> tuple[int, ...]:
    """``--seeds``: comma-separated distinct integers >= 0."""
    parts = [t.strip() for t in text.split(",") if t.strip()]
    try:
        seeds = tuple(SEED(t) for t in parts)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers >= 0, e.g. 0,1,2, got {text!r}"
        ) from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"expected at least one seed and no repeats, got {text!r}")
    return seeds


def cmd_compare(args) -> int:
    """``jvo compare``: run the planners on one scenario and seeds; write runs, table and figures."""
    setup_jax()
    import jvo
    from jvo import plot
    from jvo.baselines import comparison

    if args.scenario != "circle":
        raise UsageError(f"unknown scenario {args.scenario!r}: use 'circle'")
    if not args.agent < args.agents:
        raise UsageError(
            f"--agent must be in [0, {args.agents - 1}] (--agents {args.agents}), got {args.agent}"
        )
    jvo.limits.check_run(args.agents, 1)
    d = jvo.scenarios.circle_task(args.agents)
    radius = args.radius if args.radius is not None else d["radius"]
    agent_radius = args.agent_radius if args.agent_radius is not None else d["agent_radius"]
    horizon = args.horizon if args.horizon is not None else d["horizon"]
    duration = args.duration if args.duration is not None else d["duration"]
    scen = jvo.scenarios.antipodal_circle(args.agents, radius, agent_radius, duration=duration)
    specs = [s.strip() for s in args.planners.split(",") if s.strip()]
    if not specs:
        raise UsageError(f"--planners expects comma-separated planner specs, got {args.planners!r}")
    for spec in specs:
        comparison.parse_spec(spec)  # an unknown planner or a malformed option, before any run
    seeds = list(args.seeds)
    params = {}
    for spec in specs:
        name = _spec_name(spec)
        ns = argparse.Namespace(
            planner=name,
            delta=args.delta,
            epsilon=None,
            neighbours=None,
            vo_horizon=None,
            vo_inflation=None,
            noise=args.noise,
        )
        params[name] = run_params(ns, horizon)
        steps = max(1, round(duration / params[name].tau))
        jvo.limits.check_scenario(scen, params[name], steps)
    out = output_folder(args.out or Path("runs") / f"compare_{scen.name}_seed{seeds[0]}")
    result = comparison.compare(scen, specs, params, seeds, progress=True)
    for label in result.labels:
        folder = out / label.replace(":", "_").replace(";", "_").replace("=", "-")
        for seed, run, metrics in zip(result.seeds, result.runs[label], result.metrics[label], strict=True):
            run_dir = folder / f"seed{seed}"
            run_dir.mkdir(parents=True, exist_ok=True)
            run.save(run_dir / "run.npz")
            (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    table = comparison.table_markdown(result)
    header = (
        f"{scen.name}: {args.agents} agents, R = {radius} m, r = {agent_radius} m, "
        f"N = {horizon}, {duration} s, seeds {', '.join(map(str, seeds))}\n\n"
    )
    (out / "table.md").write_text(header + table)
    (out / "table.json").write_text(
        json.dumps(
            {
                "scenario": scen.name,
                "agents": args.agents,
                "radius": radius,
                "agent_radius": agent_radius,
                "horizon": horizon,
                "duration": duration,
                "seeds": seeds,
                "rows": comparison.table_rows(result),
            },
            indent=2,
        )
    )
    print(header + table)
    if not args.no_figures:
        plot.save_comparison(result.first_runs(), out, agent=args.agent)
    print(f"outputs in {out}/")
    return 0
