"""Wall time of a control step's agent solves: serial against a `jvo.parallel.SolvePool`.

    python bench/parallel.py              # circle of 20 and scenarios/suite/swap50.toml, 2 workers, 8 steps
    python bench/parallel.py --small      # CI smoke run (circle of 6, 2 steps)
    python bench/parallel.py --workers 4 --steps 12

A noiseless closed loop from the scene's starts with the default `jvo.Params` (the real-time
budget on). At every step the same team arrays and the same planner memory are solved serially
(`jvo.Planner.plan_team`) and on the pool (`SolvePool.plan_team`), alternating, the least of
``--repeats`` each (the machine is shared); the loop then applies the serial plans. Reports the
median over steps of the solves' wall time, of the whole control step (the batched JAX team step
plus the solves), and the speed-up; writes ``bench/results/parallel/parallel.{md,json}``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results" / "parallel"


def _commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def measure(name, scen, pool, steps: int, repeats: int) -> dict:
    import numpy as np

    import jvo

    params = jvo.Params()
    planner = jvo.Planner(params, scen)
    n = scen.n_agents
    x = scen.initial_states.copy()
    planner.plan_all(x)  # compile the team step
    planner.reset()
    pool.plan_team(planner, planner.team(x), x)  # the workers import and copy the planner
    planner.reset()
    A, B = params.model.A, params.model.B
    t_team, t_serial, t_pool, nodes = [], [], [], []
    for _ in range(steps):
        t0 = time.perf_counter()
        team = planner.team(x)
        t_team.append(time.perf_counter() - t0)
        memory, step = planner.memory(range(n)), planner.step
        best_s = best_p = float("inf")
        for _ in range(repeats):
            for mode in ("serial", "pool"):
                planner.restore(memory)
                planner.step = step
                t0 = time.perf_counter()
                if mode == "serial":
                    plans = planner.plan_team(team, x)
                    best_s = min(best_s, time.perf_counter() - t0)
                    kept = plans, planner.memory(range(n))
                else:
                    pool.plan_team(planner, team, x)
                    best_p = min(best_p, time.perf_counter() - t0)
        plans, after = kept
        planner.restore(after)
        planner.step = step + 1
        t_serial.append(best_s)
        t_pool.append(best_p)
        nodes.append(sum(p.stats.nodes for p in plans))
        u0 = np.stack([p.u[0] for p in plans])
        x = x @ A.T + u0 @ B.T
    med = lambda v: float(np.median(v))  # noqa: E731
    return {
        "scene": name,
        "n_agents": n,
        "steps": steps,
        "team_step_ms": 1e3 * med(t_team),
        "solves_serial_ms": 1e3 * med(t_serial),
        "solves_pool_ms": 1e3 * med(t_pool),
        "speedup_solves": med(t_serial) / med(t_pool),
        "speedup_step": (med(t_team) + med(t_serial)) / (med(t_team) + med(t_pool)),
        "nodes_per_step": med(nodes),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", action="store_true", help="CI smoke run")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    import jax

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_platforms", "cpu")
    sys.path.insert(0, str(ROOT))
    import jvo

    if args.small:
        scenes = [("circle6", jvo.scenarios.antipodal_circle(6, 3.0, 0.2))]
        args.steps, args.repeats = 2, 1
    else:
        scenes = [
            ("circle20", jvo.scenarios.antipodal_circle(20, 10.0, 0.2)),
            ("swap50", jvo.scenarios.load(ROOT / "scenarios" / "suite" / "swap50.toml")),
        ]
    load_before = os.getloadavg()
    rows = []
    with jvo.parallel.SolvePool(args.workers) as pool:
        for name, scen in scenes:
            rows.append(measure(name, scen, pool, args.steps, args.repeats))
            print(json.dumps(rows[-1]))
    meta = {
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "version": jvo.__version__,
        "commit": _commit(),
        "command": "python bench/parallel.py " + " ".join(sys.argv[1:]),
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "workers": args.workers,
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
    }
    lines = [
        f"# Agent solves: serial vs {args.workers} worker processes",
        "",
        f"{meta['date']} · jvo {meta['version']} · commit {meta['commit']} · {meta['cores']} cores "
        f"({meta['cpu']}) · load average {load_before[0]:.1f} before, {meta['load_average_after'][0]:.1f} "
        "after (the machine is shared)",
        "",
        f"`{meta['command']}`: median over {args.steps} steps of the least of {args.repeats} "
        "alternating timings; default `jvo.Params` (0.02 s real-time budget per agent).",
        "",
        "| scene | agents | team step ms | solves serial ms | solves pool ms | speed-up solves "
        "| speed-up step | B&B nodes / step |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['scene']} | {r['n_agents']} | {r['team_step_ms']:.1f} | {r['solves_serial_ms']:.1f} "
            f"| {r['solves_pool_ms']:.1f} | {r['speedup_solves']:.2f}x | {r['speedup_step']:.2f}x "
            f"| {r['nodes_per_step']:.0f} |"
        )
    table = "\n".join(lines) + "\n"
    print(table)
    if not args.small:
        OUT.mkdir(parents=True, exist_ok=True)
        (OUT / "parallel.md").write_text(table)
        (OUT / "parallel.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
