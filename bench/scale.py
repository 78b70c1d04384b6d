"""Cost of one control step against the team size: the grid's (n, K) layout and the dense one.

    python bench/scale.py              # n = 10, 20, 50, 100, 250; 3 control steps each; both layouts
    python bench/scale.py --small      # CI smoke run (n = 10, 20; 1 step)
    python bench/scale.py --check      # also: the plans of both layouts agree (unlimited time budget)
    python bench/scale.py --circle-run 250   # one whole closed-loop run (12.5 s): peak memory, safety

Circle scenes at constant spacing (``jvo.scenarios.antipodal_circle(n, max(4, n / 2π) m)``: 1 m
between neighbours, agent radius 0.2 m; 250 agents is RVO2's Circle example). Every (n, layout)
runs in its own process, so that its peak resident memory is its own; ``grid`` uses the grid
layout at every n and ``dense`` the dense one (the planner itself picks by n,
`jvo.problem.DENSE_MAX_AGENTS`). It compiles the team step on the initial states, then runs
``--steps`` noiseless closed-loop control steps from rest and times the team step alone (the
geometry: `jvo.problem.team_problems` and the numpy hand-off, least of 3 calls) and the whole
control step (`jvo.Planner.plan_all`), in ms per agent-step (median over the steps). A second geometry
timing is taken on a crowded snapshot (every agent 5 m from the centre, heading to it at 3 m/s:
all meet within the 2 s look-ahead, so the ``"ttc"`` sets hold every other agent, |B_i| = n − 1,
and the step is quadratic in any layout). Prints a Markdown table with the log-log slopes of the
total cost (1: linear in n) fitted over n >= 50 and writes
``bench/results/scale/scale.{md,json,png}``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results" / "scale"


def _rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _scene(n: int):
    import numpy as np

    import jvo

    return jvo.scenarios.antipodal_circle(n, max(4.0, n / (2.0 * np.pi)), 0.2)


def worker(n: int, layout: str, steps: int) -> dict:
    """One (n, layout) measurement in this process (see the module docstring)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_platforms", "cpu")
    import numpy as np

    sys.path.insert(0, str(ROOT))
    import jvo
    from jvo import problem

    # The planner's own choice by n (`jvo.problem.DENSE_MAX_AGENTS`) is overridden: one layout at every n.
    problem.DENSE_MAX_AGENTS = 10**9 if layout == "dense" else 0
    rss_start = _rss_mib()
    params = jvo.Params()
    scen = _scene(n)
    planner = jvo.Planner(params, scen)
    A, B = params.model.A, params.model.B
    x = scen.initial_states.copy()
    planner.plan_all(x)  # compile
    planner.reset()
    rss_compiled = _rss_mib()
    t_geo, t_step, slots, team_mib = [], [], [], []
    for _ in range(steps):
        best = float("inf")
        for _ in range(3):  # the least of 3: the machine is shared
            t0 = time.perf_counter()
            team = planner.team(x)
            best = min(best, time.perf_counter() - t0)
        t_geo.append(best)
        slots.append(int(team.neighbours.shape[1]))
        team_mib.append(sum(np.asarray(a).nbytes for a in team) / 2**20)
        t0 = time.perf_counter()
        plans = planner.plan_all(x)
        t_step.append(time.perf_counter() - t0)
        x = x @ A.T + np.stack([p.u[0] for p in plans]) @ B.T
    rss_steps = _rss_mib()
    # Crowded snapshot: geometry only.
    unit = scen.starts / np.linalg.norm(scen.starts, axis=1, keepdims=True)
    crowd = np.concatenate([5.0 * unit, -3.0 * unit], axis=1)
    planner.team(crowd)  # compile its layout
    t_crowd = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        team = planner.team(crowd)
        t_crowd = min(t_crowd, time.perf_counter() - t0)
    team_bytes = sum(np.asarray(a).nbytes for a in team)
    return dict(
        n=n,
        layout=layout,
        steps=steps,
        geometry_ms=1e3 * float(np.median(t_geo)) / n,
        step_ms=1e3 * float(np.median(t_step)) / n,
        crowd_geometry_ms=1e3 * t_crowd / n,
        crowd_slots=int(team.neighbours.shape[1]),
        crowd_max_neighbours=int(team.mask.sum(axis=1).max()),
        slots=max(slots),
        team_mib=max(team_mib),
        rss_start_mib=rss_start,
        rss_compiled_mib=rss_compiled,
        rss_steps_mib=rss_steps,
        rss_peak_mib=_rss_mib(),
        crowd_team_mib=team_bytes / 2**20,
    )


def check_plans(n: int, steps: int) -> float:
    """Largest |u| difference [m/s²] between the layouts' plans over ``steps`` closed-loop steps
    of the n-agent circle, with an unlimited time budget (so that plans do not depend on time)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_platforms", "cpu")
    import numpy as np

    sys.path.insert(0, str(ROOT))
    import jvo
    from jvo.planner import to_numpy
    from jvo.problem import team_problems

    params = jvo.Params(solver=jvo.SolverOptions(time_budget=120.0, time_limit=60.0))
    scen = _scene(n)
    A, B = params.model.A, params.model.B
    runs = {}
    for layout in ("dense", "grid"):
        planner = jvo.Planner(params, scen)
        x = scen.initial_states.copy()
        us = []
        for _ in range(steps):
            cap = None if layout == "dense" else "auto"
            inputs = planner.team_inputs(x)
            team = to_numpy(team_problems(x, mats=planner.mats, params=params, capacity=cap, **inputs))
            plans = planner.plan_team(team, x)
            us.append(np.stack([p.u for p in plans]))
            x = x @ A.T + us[-1][:, 0] @ B.T
        runs[layout] = np.stack(us)
    return float(np.max(np.abs(runs["dense"] - runs["grid"])))


def circle_run(n: int) -> dict:
    """One whole `jvo.simulate` run of the n-agent circle (default duration, seed 0, the planner's
    own layout choice): wall time, peak resident memory, the memory estimate and the summary."""
    import jax

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_platforms", "cpu")
    sys.path.insert(0, str(ROOT))
    import jvo

    scen = _scene(n)
    params = jvo.Params()
    steps = round(scen.duration / params.tau)
    t0 = time.perf_counter()
    run = jvo.simulate(scen, jvo.Planner(params, scen), steps, seed=0)
    wall = time.perf_counter() - t0
    summary = jvo.metrics.summarize(run, scen)
    keep = ("safe", "collisions", "min_distance", "min_gap", "n_steps", "duration_s")
    return dict(
        n=n,
        steps=steps,
        wall_s=wall,
        peak_rss_mib=_rss_mib(),
        estimate_gib=jvo.limits.check_scenario(scen, params, steps) / 2**30,
        reached=int(sum(summary["reached_agents"])),
        **{k: summary[k] for k in keep},
    )


def _slope(rows, key, per_agent=True):
    """Log-log slope against n (n >= 50) of the total: ``key`` times n when it is per agent-step."""
    import numpy as np

    pts = [(r["n"], r[key] * (r["n"] if per_agent else 1)) for r in rows if r["n"] >= 50 and r[key] > 0]
    if len(pts) < 2:
        return float("nan")
    n, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(n, y, 1)[0])


def header() -> dict:
    import jax

    sys.path.insert(0, str(ROOT))
    import jvo

    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False, cwd=ROOT
    ).stdout.strip()
    return dict(
        date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        machine=f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, {platform.system()}",
        python=platform.python_version(),
        jvo=jvo.__version__,
        jax=jax.__version__,
        commit=commit,
        command="python " + " ".join(sys.argv),
    )


def plot(rows, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    styles = {"grid": "-", "dense": "--"}
    for layout in ("grid", "dense"):
        rs = sorted((r for r in rows if r["layout"] == layout), key=lambda r: r["n"])
        ns = [r["n"] for r in rs]
        for key, label, marker in (
            ("geometry_ms", "team step (geometry)", "o"),
            ("step_ms", "whole control step", "s"),
        ):
            ax.loglog(ns, [r[key] for r in rs], styles[layout], marker=marker, label=f"{layout}: {label}")
    ax.set_xlabel("agents n")
    ax.set_ylabel("ms per agent-step (flat: total cost linear in n)")
    ax.set_title("Circle scenes, first steps from rest")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def table(rows, meta) -> str:
    lines = [
        f"# Control-step cost against team size ({meta['date']})",
        "",
        f"{meta['machine']}; Python {meta['python']}, jvo {meta['jvo']} (commit {meta['commit']}), "
        f"jax {meta['jax']}. Command: `{meta['command']}`.",
        "",
        "Circle scenes at 1 m spacing, default `jvo.Params()` (rule `ttc`, N = 20), "
        f"{rows[0]['steps']} noiseless control steps from rest per n, median ms per agent-step. "
        "`crowd`: team step on a snapshot with every agent 5 m from the centre heading to it at "
        "3 m/s (every pair within the look-ahead, abs(B_i) = n - 1). Peak RSS: the whole process "
        "(JAX runtime included); `start`: before the planner was built, `steps`: after the steps "
        "from rest, `with crowd`: at the end; team arrays: the numpy "
        "`TeamProblems` of one step (largest over the steps from rest; and of the crowd).",
        "",
        "| n | layout | K (slots) | geometry ms/agent-step | control step ms/agent-step "
        "| crowd geometry ms | crowd K / max abs(B_i) | RSS start MiB | RSS peak MiB, steps "
        "| RSS peak MiB, with crowd | team arrays MiB | crowd team arrays MiB |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(rows, key=lambda r: (r["n"], r["layout"])):
        lines.append(
            f"| {r['n']} | {r['layout']} | {r['slots']} | {r['geometry_ms']:.3f} | {r['step_ms']:.3f} | "
            f"{r['crowd_geometry_ms']:.3f} | {r['crowd_slots']} / {r['crowd_max_neighbours']} | "
            f"{r['rss_start_mib']:.0f} | {r['rss_steps_mib']:.0f} | {r['rss_peak_mib']:.0f} | "
            f"{r['team_mib']:.2f} | "
            f"{r['crowd_team_mib']:.1f} |"
        )
    lines += [
        "",
        "Log-log slopes against n (n >= 50) of the total cost of a control step (1: linear, 2: "
        "quadratic) and of the memory:",
        "",
    ]
    lines += [
        "| layout | geometry | control step | crowd geometry | team arrays | peak RSS, steps |",
        "|---|---|---|---|---|---|",
    ]
    for layout in ("grid", "dense"):
        rs = [r for r in rows if r["layout"] == layout]
        lines.append(
            f"| {layout} | {_slope(rs, 'geometry_ms'):.2f} | {_slope(rs, 'step_ms'):.2f} | "
            f"{_slope(rs, 'crowd_geometry_ms'):.2f} | {_slope(rs, 'team_mib', False):.2f} | "
            f"{_slope(rs, 'rss_steps_mib', False):.2f} |"
        )
    if meta.get("check"):
        lines += ["", "Plans of both layouts (unlimited time budget), largest abs(u) difference [m/s²]:", ""]
        lines += [f"- circle {n}: {d:.3g} over {meta['check_steps']} steps" for n, d in meta["check"].items()]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ns", default="10,20,50,100,250", help="team sizes, comma separated")
    ap.add_argument("--steps", type=int, default=3, help="control steps timed per n")
    ap.add_argument("--small", action="store_true", help="smoke run: n = 10, 20; 1 step")
    ap.add_argument("--check", action="store_true", help="also compare the layouts' plans (n = 50, 100)")
    ap.add_argument("--circle-run", type=int, metavar="N", help="one whole run of the N-agent circle")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--worker", nargs=3, metavar=("N", "LAYOUT", "STEPS"), help=argparse.SUPPRESS)
    ap.add_argument("--check-worker", nargs=2, metavar=("N", "STEPS"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(int(args.worker[0]), args.worker[1], int(args.worker[2]))))
        return 0
    if args.check_worker:
        print(json.dumps(check_plans(int(args.check_worker[0]), int(args.check_worker[1]))))
        return 0
    if args.circle_run:
        res = dict(meta=header(), run=circle_run(args.circle_run))
        print(json.dumps(res, indent=1))
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / f"circle{args.circle_run}_run.json").write_text(json.dumps(res, indent=1) + "\n")
        return 0
    ns = [10, 20] if args.small else [int(v) for v in args.ns.split(",")]
    steps = 1 if args.small else args.steps
    rows = []
    for n in ns:
        for layout in ("grid", "dense"):
            cmd = [sys.executable, __file__, "--worker", str(n), layout, str(steps)]
            res = subprocess.run(cmd, capture_output=True, text=True, check=True)
            rows.append(json.loads(res.stdout.strip().splitlines()[-1]))
            r = rows[-1]
            print(
                f"n={n:4d} {layout:5s} K={r['slots']:4d} geometry {r['geometry_ms']:.3f} "
                f"step {r['step_ms']:.3f} ms/agent-step, crowd {r['crowd_geometry_ms']:.3f}, "
                f"peak RSS {r['rss_steps_mib']:.0f} / {r['rss_peak_mib']:.0f} MiB",
                flush=True,
            )
    meta = header()
    if args.check:
        meta["check_steps"] = 3
        meta["check"] = {}
        for n in (50, 100):
            cmd = [sys.executable, __file__, "--check-worker", str(n), "3"]
            res = subprocess.run(cmd, capture_output=True, text=True, check=True)
            meta["check"][n] = json.loads(res.stdout.strip().splitlines()[-1])
    text = table(rows, meta)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "scale.md").write_text(text)
    (args.out / "scale.json").write_text(json.dumps(dict(meta=meta, rows=rows), indent=1) + "\n")
    plot(rows, args.out / "scale.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
