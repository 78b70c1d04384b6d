"""Which formulation makes the paper's circles safe? Closed-loop runs of named planner options.

    python bench/formulations.py --out bench/results/formulations      # all options, 3 seeds
    python bench/formulations.py --small                                # CI smoke run
    python bench/formulations.py --options ttc,ttc-trunc --tasks circle20 --seeds 0,1,2,3

For each option x task x seed: safe / reached / success, minimum distance (continuous check),
soft steps, last-second goal error, solve time per agent-step. Results are appended to
OUT/runs.jsonl (finished runs are skipped on a rerun) and summarised as a markdown table.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

TASKS = {
    # name: (n agents, R [m], r [m], N, duration [s])
    "circle4": (4, 4.0, 0.2, 20, 5.0),
    "circle6": (6, 4.0, 0.2, 20, 5.0),
    "circle20": (20, 10.0, 0.1, 25, 12.5),
}


def options(horizon: int) -> dict:
    """Named planner options (keyword changes to `jvo.Params.paper`)."""
    import jvo

    T = horizon * 0.05

    def ttc(margin: float, window: float) -> jvo.Neighbours:
        return jvo.Neighbours(rule="ttc", margin=margin, window=window)

    lead = dict(neighbours=ttc(0.1, horizon * 0.05), vo_inflation=0.1)
    early = ttc(0.3, 2.0)
    return {
        "paper": {},
        "radius-1m": dict(neighbours=jvo.Neighbours(rule="radius", radius=1.0)),
        "radius-4m": dict(neighbours=jvo.Neighbours(rule="radius", radius=4.0)),
        "knn-4": dict(neighbours=jvo.Neighbours(rule="knn", k=4)),
        "ttc": lead,
        "ttc-trunc": dict(lead, vo_horizon=T, neighbours=ttc(0.1, horizon * 0.05 + T)),
        "ttc-trunc-nrisk": dict(
            lead, vo_horizon=T, neighbours=ttc(0.1, horizon * 0.05 + T), risk_allocation="neighbour"
        ),
        "ttc-nrisk": dict(lead, risk_allocation="neighbour"),
        "ttc-early": dict(lead, neighbours=early),
        "ttc-early-nrisk": dict(lead, neighbours=early, risk_allocation="neighbour"),
        "ttc-early-nrisk-trunc": dict(
            lead, neighbours=ttc(0.3, 2.0 + T), risk_allocation="neighbour", vo_horizon=T
        ),
        "default": None,  # jvo.Params() as shipped
    }


def _one_thread():
    os.environ.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")


def run_one(job):
    import jax

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_platforms", "cpu")
    sys.path.insert(0, str(ROOT))
    import numpy as np

    import jvo
    from jvo import metrics

    option, task, seed, extra = job
    n, R, r, N, duration = TASKS[task]
    if extra.get("duration"):
        duration = extra["duration"]
    scen = jvo.scenarios.antipodal_circle(n, R, r, duration=duration)
    changes = options(N)[option]
    params = jvo.Params(horizon=N) if changes is None else jvo.Params.paper(horizon=N, **changes)
    planner = jvo.Planner(params, scen)
    steps = round(duration / params.tau)
    run = jvo.simulate(scen, planner, steps=steps, seed=seed)
    m = metrics.summarize(run, scen)
    times = run.solve_time.ravel() * 1e3
    return dict(
        option=option,
        task=task,
        seed=seed,
        duration=duration,
        safe=m["safe"],
        reached=m["reached"],
        success=m["success"],
        min_distance=m["min_distance"],
        soft_steps=m["soft_steps"],
        soft_fraction=m["soft_fraction"],
        max_slack=m["max_slack"],
        settle_error=float(np.nanmax(m["settle_error_m"])),
        time_to_goal=float(np.nanmax(np.array(m["time_to_goal_s"], dtype=float))),
        solve_ms_median=float(np.median(times)),
        solve_ms_p90=float(np.percentile(times, 90)),
        solve_ms_max=float(times.max()),
        nodes_mean=float(run.nodes.mean()),
    )


def table(rows) -> str:
    from collections import defaultdict

    import numpy as np

    groups = defaultdict(list)
    for r in rows:
        groups[(r["task"], r["option"])].append(r)
    lines = [
        "| task | option | runs | safe | reached | min distance [m] (worst) | soft steps (mean) "
        "| settle error [m] (worst) | solve ms median / p90 |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (task, option), rs in sorted(groups.items()):
        md = [x["min_distance"] for x in rs]
        lines.append(
            f"| {task} | {option} | {len(rs)} | {sum(x['safe'] for x in rs)}/{len(rs)} | "
            f"{sum(x['reached'] for x in rs)}/{len(rs)} | {min(md):.3f} | "
            f"{np.mean([x['soft_steps'] for x in rs]):.1f} | "
            f"{max(x['settle_error'] for x in rs):.3f} | "
            f"{np.median([x['solve_ms_median'] for x in rs]):.2f} / "
            f"{np.median([x['solve_ms_p90'] for x in rs]):.2f} |"
        )
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "formulations")
    ap.add_argument("--options", default=",".join(options(20)))
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--duration", type=float, default=None, help="override every task's duration")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--small", action="store_true", help="CI smoke: one short 4-agent run")
    args = ap.parse_args(argv)
    if args.small:
        args.options, args.tasks, args.seeds, args.duration = "default", "circle4", "0", 1.0
    args.out.mkdir(parents=True, exist_ok=True)
    store = args.out / "runs.jsonl"
    done = []
    if store.exists():
        done = [json.loads(line) for line in store.read_text().splitlines() if line.strip()]
    keys = {(d["option"], d["task"], d["seed"], d["duration"]) for d in done}
    jobs = []
    for task in args.tasks.split(","):
        for option in args.options.split(","):
            for seed in map(int, args.seeds.split(",")):
                duration = args.duration or TASKS[task][4]
                if (option, task, seed, duration) not in keys:
                    jobs.append((option, task, seed, {"duration": duration}))
    from tqdm import tqdm

    ctx = mp.get_context("spawn")
    with ctx.Pool(args.workers, initializer=_one_thread) as pool:
        for row in tqdm(pool.imap_unordered(run_one, jobs), total=len(jobs), desc="runs"):
            with store.open("a") as f:
                f.write(json.dumps(row) + "\n")
            done.append(row)
    wanted = {(o, t) for o in args.options.split(",") for t in args.tasks.split(",")}
    print(table([d for d in done if (d["option"], d["task"]) in wanted]))


if __name__ == "__main__":
    main()
