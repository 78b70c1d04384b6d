"""The paper's timing figures: computing time per agent per step against N and against n.

    python bench/timing.py                      # the paper's sweeps: N = 10..50 (20 agents) and
                                                # n = 4..20 (N = 10), 20 trials per point
    python bench/timing.py --trials 5 --duration 3
    python bench/timing.py --small              # CI smoke run (2 trials, short runs)

Every point runs ``--trials`` closed loops of the antipodal circle of the paper's 20-agent task
(R = 10 m, r = 0.1 m), trial t with noise seed t and a random phase of the circle (from seed t), for
every planner, and records each agent-step's solve time (`jvo.Run.solve_time`: the agent's solve
plus its share of the per-step assembly; ORCA's one RVO2 call over n). Per point the table gives
the median over trials of the per-trial mean time per agent-step (the paper's "average computing
time") and the range (min–max) of those means, then the median and p90 over all agent-steps (the
mean is set by the tail of soft steps). JIT compilation is warmed up before the trials.
Writes ``OUT/timing.json``, ``OUT/timing.md`` and the figures ``OUT/timing_horizon.png`` and
``OUT/timing_agents.png`` (median line, range shaded) under ``--out`` (default
bench/results/timing).
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_platforms", "cpu")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import jvo  # noqa: E402

RADIUS, AGENT_RADIUS = 10.0, 0.1  # the paper's 20-agent circle


def _ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def trial(planner_name: str, n: int, horizon: int, seed: int, steps: int) -> np.ndarray:
    """Solve times [s] (steps, n) of one closed loop with a random circle phase from ``seed``."""
    phase = float(np.random.default_rng(seed).uniform(0.0, 2.0 * np.pi))
    scen = jvo.scenarios.antipodal_circle(n, RADIUS, AGENT_RADIUS, phase=phase)
    params = jvo.Params(horizon=horizon)
    planner = jvo.registry.make_planner(planner_name, params, scen)
    planner.plan_all(scen.initial_states)  # warm-up: JIT compile for this (n, N)
    run = jvo.simulate(scen, planner, steps=steps, seed=seed)
    return np.asarray(run.solve_time)


def point(planner_name, n, horizon, trials, steps) -> dict:
    means, pooled = [], []
    for t in range(trials):
        times = trial(planner_name, n, horizon, t, steps)
        means.append(float(times.mean()))
        pooled.append(times.ravel())
    ms = 1e3 * np.asarray(means)
    allms = 1e3 * np.concatenate(pooled)
    return {
        "planner": planner_name,
        "agents": n,
        "horizon": horizon,
        "trials": trials,
        "steps": steps,
        "trial_means_ms": ms.tolist(),
        "median_ms": float(np.median(ms)),
        "min_ms": float(ms.min()),
        "max_ms": float(ms.max()),
        "median_agent_step_ms": float(np.median(allms)),
        "p90_agent_step_ms": float(np.percentile(allms, 90)),
    }


def _meta() -> dict:
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).parent,
            check=False,
        ).stdout.strip()
    except OSError:
        commit = ""
    return {
        "jvo": jvo.__version__,
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "cpu": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "commit": commit or "unknown",
    }


def table(rows, sweep: str, field: str = "trial") -> str:
    key = "horizon" if sweep == "horizon" else "agents"
    xs = sorted({r[key] for r in rows})
    planners = list(dict.fromkeys(r["planner"] for r in rows))
    name = "N" if key == "horizon" else "n"
    head = "| planner | " + " | ".join(f"{name} = {x}" for x in xs) + " |\n"
    head += "|---|" + "---|" * len(xs) + "\n"
    lines = []
    for p in planners:
        cells = []
        for x in xs:
            r = next((r for r in rows if r["planner"] == p and r[key] == x), None)
            if r is None:
                cells.append("")
            elif field == "trial":
                cells.append(f"{r['median_ms']:.3g} ({r['min_ms']:.3g}–{r['max_ms']:.3g})")
            else:
                cells.append(f"{r['median_agent_step_ms']:.3g} / {r['p90_agent_step_ms']:.3g}")
        lines.append(f"| {p} | " + " | ".join(cells) + " |")
    return head + "\n".join(lines) + "\n"


def figure(rows, sweep: str, path: Path) -> None:
    from matplotlib.figure import Figure

    key = "horizon" if sweep == "horizon" else "agents"
    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.add_subplot()
    for p in dict.fromkeys(r["planner"] for r in rows):
        pts = sorted((r for r in rows if r["planner"] == p), key=lambda r: r[key])
        x = [r[key] for r in pts]
        (line,) = ax.plot(x, [r["median_ms"] for r in pts], marker="o", label=p)
        ax.fill_between(
            x, [r["min_ms"] for r in pts], [r["max_ms"] for r in pts], alpha=0.25, color=line.get_color()
        )
    ax.set_yscale("log")
    ax.set_xlabel("prediction horizon N" if key == "horizon" else "number of agents")
    ax.set_ylabel("computing time per agent per step [ms]")
    ax.set_title("20-agent circle" if key == "horizon" else "circle, N = 10")
    ax.legend(fontsize="small")
    fig.savefig(path, dpi=120)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--small", action="store_true", help="CI smoke run")
    ap.add_argument("--planners", default="ours,vo,pbmpc,orca")
    ap.add_argument("--horizons", default="10,20,30,40,50", help="N of the horizon sweep")
    ap.add_argument("--horizon-agents", type=int, default=20, help="n of the horizon sweep")
    ap.add_argument("--agents", default="4,8,12,16,20", help="n of the agent sweep")
    ap.add_argument("--agents-horizon", type=int, default=10, help="N of the agent sweep")
    ap.add_argument("--trials", type=int, default=20, help="closed loops per point (paper: 20)")
    ap.add_argument(
        "--duration",
        type=float,
        default=3.0,
        help="simulated time per trial [s] (the crossing is over by ~3 s)",
    )
    ap.add_argument("--sweeps", default="horizon,agents")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "timing")
    args = ap.parse_args(argv)
    if args.small:
        args.horizons, args.agents, args.trials, args.duration = "10,20", "4,8", 2, 0.25
        args.horizon_agents = 8
    planners = [p for p in args.planners.split(",") if p]
    steps = max(1, round(args.duration / jvo.Params().tau))
    sweeps = [s for s in args.sweeps.split(",") if s]
    rows = {"horizon": [], "agents": []}
    t0 = time.perf_counter()
    for sweep in sweeps:
        if sweep == "horizon":
            grid = [(args.horizon_agents, N) for N in _ints(args.horizons)]
        else:
            grid = [(n, args.agents_horizon) for n in _ints(args.agents)]
        for n, N in grid:
            for p in planners:
                r = point(p, n, N, args.trials, steps)
                rows[sweep].append(r)
                print(
                    f"{sweep}: {p:6s} n = {n:2d} N = {N:2d}: mean per trial, median "
                    f"{r['median_ms']:.3f} ms ({r['min_ms']:.3f}–{r['max_ms']:.3f}); agent-steps "
                    f"median {r['median_agent_step_ms']:.3f}, p90 {r['p90_agent_step_ms']:.3f} ms",
                    flush=True,
                )
    meta = _meta()
    meta.update(
        trials=args.trials,
        duration_s=args.duration,
        steps=steps,
        wall_s=time.perf_counter() - t0,
        small=args.small,
    )
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "timing.json").write_text(json.dumps({"meta": meta, **rows}, indent=2))
    text = [
        f"Computing time per agent per step [ms]: the mean over each trial's agent-steps, median "
        f"over {args.trials} trials (min–max over trials); then the median / p90 over all "
        f"agent-steps. {steps} steps per trial; jvo {meta['jvo']}, {meta['date']}, "
        f"{meta['cpu']}, commit {meta['commit']}\n"
    ]
    titles = {
        "horizon": f"Against the horizon ({args.horizon_agents}-agent circle)",
        "agents": f"Against the number of agents (N = {args.agents_horizon})",
    }
    for sweep in ("horizon", "agents"):
        if rows[sweep]:
            text.append(
                f"\n### {titles[sweep]}: mean per trial\n\n"
                + table(rows[sweep], sweep)
                + f"\n### {titles[sweep]}: agent-step median / p90\n\n"
                + table(rows[sweep], sweep, "agent_step")
            )
            figure(rows[sweep], sweep, out / f"timing_{sweep}.png")
    (out / "timing.md").write_text("".join(text))
    print("".join(text))
    return 0


if __name__ == "__main__":
    sys.exit(main())
