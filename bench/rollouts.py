"""Throughput of open-loop Monte-Carlo rollouts: `jvo.rollouts` (JAX, vmap over draws) vs numpy.

    python bench/rollouts.py            # 6 agents x N = 20, 10^5 samples
    python bench/rollouts.py --small    # CI smoke run

Work unit: one agent-step (x_{k+1} = A x_k + B u_k + w_k for one agent and sample, including its
noise draw). Baselines in the same process: the numpy loop (a Python loop over samples and steps,
numpy over the agents: how a rollout is written without vmap) and fully vectorised numpy (no
Python loop; bound by the random-number generator like JAX), and three floors, drawing unit
normals alone into one array: with `jax.random.normal`, the S·n·(N+1)·nx normals of a rollout that
draws x_0 and w_0..w_{N-1} separately (the floor the target was set against) and the S·n·N·nx
that `jvo.rollouts` draws (x_1's deviation takes one normal vector, `_noise_map`), and those
S·n·N·nx with the rollout's own generator (two normals per 64-bit threefry word). The JAX
rollout and the floors are timed alternately, best of ``--repeat`` rounds. Prints a markdown
table (speed-ups against the numpy loop, rollout / floor ratios) and writes
bench/results/study/rollouts.json and rollouts.md.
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
from jvo import rollouts  # noqa: E402


def numpy_loop(x0, us, A, B, Ph, Wh, S, rng):
    """Python loop over samples and steps, numpy over agents: (S, n, N, nx)."""
    n, N, nx = us.shape[0], us.shape[1], A.shape[0]
    out = np.empty((S, n, N, nx))
    for s in range(S):
        x = x0 + rng.standard_normal((n, nx)) @ Ph.T
        w = rng.standard_normal((N, n, nx)) @ Wh.T
        for k in range(N):
            x = x @ A.T + us[:, k] @ B.T + w[k]
            out[s, :, k] = x
    return out


def numpy_vectorised(x0, us, A, B, Ph, Wh, S, rng):
    n, N, nx = us.shape[0], us.shape[1], A.shape[0]
    x = x0 + rng.standard_normal((S, n, nx)) @ Ph.T
    w = rng.standard_normal((N, S, n, nx)) @ Wh.T
    out = np.empty((S, n, N, nx))
    for k in range(N):
        x = x @ A.T + us[:, k] @ B.T + w[k]
        out[:, :, k] = x
    return out


def best_of(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", action="store_true")
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--loop-samples", type=int, default=2_000, help="samples timed for the numpy loop")
    ap.add_argument("--repeat", type=int, default=5, help="alternating rounds of the JAX timings")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "study")
    args = ap.parse_args()
    S = 2_000 if args.small else args.samples
    S_loop = 200 if args.small else args.loop_samples
    scen = jvo.scenarios.antipodal_circle(6, 4.0, 0.2)
    params = jvo.Params(horizon=20)
    planner = jvo.Planner(params, scen)
    x0 = scen.initial_states
    us = np.stack([p.u for p in planner.plan_all(x0)])
    n, N = us.shape[:2]
    A, B = params.model.A, params.model.B
    Ph, Wh = rollouts.sampling._sqrt_psd(params.P), rollouts.sampling._sqrt_psd(params.W)
    key = jax.random.key(0)

    def jax_fn():
        return rollouts.rollout(x0, us, params, key, S).block_until_ready()

    nx = A.shape[0]
    n_old, n_new = S * n * (N + 1) * nx, S * n * N * nx
    normal = jax.jit(lambda k, m: jax.random.normal(k, (m,), dtype=jax.numpy.float32), static_argnums=1)
    own = jax.jit(lambda k: rollouts.sampling._unit_normals(k, (S * n, N * nx)))
    timed = {  # label -> callable; timed alternately, best of the rounds
        "rollout": jax_fn,
        "old": lambda: normal(key, n_old).block_until_ready(),
        "new": lambda: normal(key, n_new).block_until_ready(),
        "own": lambda: own(key).block_until_ready(),
    }
    best = {name: float("inf") for name in timed}
    for f in timed.values():
        f()  # compile and warm up
    for _ in range(args.repeat):
        for name, f in timed.items():
            t = time.perf_counter()
            f()
            best[name] = min(best[name], time.perf_counter() - t)
    t_jax = best["rollout"]
    rng = np.random.default_rng(0)
    t_loop = best_of(lambda: numpy_loop(x0, us, A, B, Ph, Wh, S_loop, rng), 2) * S / S_loop
    t_vec = best_of(lambda: numpy_vectorised(x0, us, A, B, Ph, Wh, S, rng), 2)
    # with the row counting of empirical_risk (the whole Monte-Carlo risk estimate)
    team = planner.team(x0)
    plans = planner.plan_team(team, x0)

    def risk_fn():
        return rollouts.empirical_risk(planner, x0, plans, team, n_samples=S)

    risk_fn()
    t_risk = best_of(risk_fn, 2)
    work = S * n * N
    floors = {
        f"jax.random.normal: the {n_old:,} normals of N+1 draws per path (the old floor)": best["old"],
        f"jax.random.normal: the {n_new:,} normals the rollout draws (the floor)": best["new"],
        f"the rollout's generator: its {n_new:,} normals alone (64-bit words)": best["own"],
    }
    rows = [
        ("jvo.rollouts.rollout (JAX, vmap)", t_jax),
        ("numpy loop (samples x steps)", t_loop),
        ("numpy vectorised over samples", t_vec),
        ("jvo.rollouts.empirical_risk (rows counted)", t_risk),
        *floors.items(),
    ]
    ratios = {name: t_jax / t for name, t in floors.items()}
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"],
        capture_output=True,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
    ).stdout.strip()
    lines = [
        f"rollouts: {n} agents x N = {N}, {S:,} samples ({work:,} agent-steps); jvo "
        f"{jvo.__version__} {commit}, {platform.processor() or platform.machine()}, "
        f"{datetime.date.today()}; numpy loop timed on {S_loop:,} samples and scaled; "
        f"JAX rows best of {args.repeat} alternating rounds",
        "",
        "| method | time [s] | agent-steps / s | vs the numpy loop |",
        "|---|---|---|---|",
        *(f"| {name} | {t:.3f} | {work / t:,.0f} | {t_loop / t:.1f}× |" for name, t in rows),
        "",
        "| rollout / floor | ratio |",
        "|---|---|",
        *(f"| {name} | {r:.2f} |" for name, r in ratios.items()),
    ]
    print("\n".join(lines))
    args.out.mkdir(parents=True, exist_ok=True)
    stem = "rollouts-small" if args.small else "rollouts"
    out = args.out / f"{stem}.json"
    out.write_text(
        json.dumps(
            {
                "date": datetime.datetime.now().isoformat(timespec="seconds"),
                "commit": commit,
                "agents": n,
                "horizon": N,
                "samples": S,
                "loop_samples": S_loop,
                "repeat": args.repeat,
                "seconds": {name: t for name, t in rows},
                "rollout_over_floor": ratios,
                "speedup_vs_numpy_loop": t_loop / t_jax,
                "speedup_vs_numpy_vectorised": t_vec / t_jax,
                "draw_floor_vs_numpy_loop": t_loop / best["new"],
            },
            indent=2,
        )
    )
    (args.out / f"{stem}.md").write_text("\n".join(lines) + "\n")
    print(f"\nwrote {out} and {stem}.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
