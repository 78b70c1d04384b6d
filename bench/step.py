"""Time of the batched JAX team step against a per-agent numpy loop computing the same arrays.

    python bench/step.py            # n = 4, 20, 50 agents x N = 10, 25, 50, and a batch of 100 runs
    python bench/step.py --small    # CI smoke run

Also splits one closed-loop control step of the 20-agent circle into geometry (the JAX step),
hand-off, B&B and Python overhead. Prints markdown tables and writes bench/results/step.json.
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
from jvo.problem import qp_matrices, team_problems  # noqa: E402


def numpy_agent(states, refs, radii, deltas, params, mats, i):
    """Agent i's arrays with numpy, vectorised over neighbours and steps (the fair baseline)."""
    from scipy.special import erfinv

    N, tau = params.horizon, params.tau
    Sx, Su, Qbar = mats["Sx"], mats["Su"], mats["Qbar"]
    x0 = states[i]
    err = Sx @ x0 - refs[i]  # shape: (N, nx)
    q = 2.0 * np.einsum("kxu,kxy,ky->u", Su, Qbar, err)
    const = np.einsum("kx,kxy,ky->", err, Qbar, err)
    v_free = mats["LvSx"] @ x0
    upper = np.maximum(params.v_max, v_free - mats["reach"] + 1e-9) - v_free
    lower = np.minimum(-params.v_max, v_free + mats["reach"] - 1e-9) - v_free
    pos, vel = states[:, :2], states[:, 2:4]
    p0, w = pos[i] - pos, vel[i] - vel
    ww = np.maximum(np.sum(w * w, 1), 1e-18)
    t_star = np.clip(-np.sum(p0 * w, 1) / ww, 0, params.filter_window)
    d_min = np.linalg.norm(p0 + t_star[:, None] * w, axis=1)
    dist = np.linalg.norm(p0, axis=1)
    nb = params.neighbours
    mask = (d_min < radii[i] + radii + nb.margin) | (dist < nb.radius)
    mask[i] = False
    row_risk = deltas[i] / (2 * max(mask.sum(), 1))
    t = tau * np.arange(1, N + 1)
    p_rel = p0[:, None, :] + t[None, :, None] * w[:, None, :]  # shape: (n, N, 2)
    d = np.linalg.norm(p_rel, axis=-1)
    r = (radii[i] + radii + params.vo_inflation)[:, None]
    p_hat = p_rel / np.maximum(d, 1e-9)[..., None]
    s = np.minimum(r / np.maximum(d, 1e-9), 1 - 1e-9)
    c = np.sqrt(1 - s * s)
    px, py = p_hat[..., 0], p_hat[..., 1]
    normals = np.stack(
        [np.stack([s * px + c * py, -c * px + s * py], -1), np.stack([s * px - c * py, c * px + s * py], -1)],
        axis=2,
    )  # shape: (n, N, 2, 2)
    offsets = np.einsum("jkmd,jd->jkm", normals, vel)
    var = np.einsum("jkmd,kde,jkme->jkm", normals, mats["SigmaV"], normals)
    backoff = np.sqrt(2) * erfinv(1 - 2 * row_risk) * np.sqrt(var)
    vo_lower = offsets + backoff - np.einsum("jkmd,kd->jkm", normals, v_free)
    return q, const, lower, upper, normals, vo_lower, mask


def time_it(fn, repeats):
    fn()
    best = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best.append(time.perf_counter() - t0)
    return float(np.median(best))


def bench_step(sizes, horizons, batch, repeats):
    rows = []
    for n in sizes:
        for N in horizons:
            params = jvo.Params(horizon=N)
            scen = jvo.scenarios.antipodal_circle(n, 10.0, 0.1)
            rng = np.random.default_rng(0)
            states = scen.initial_states + np.concatenate([np.zeros((n, 2)), rng.normal(size=(n, 2))], 1)
            deltas = np.full(n, params.delta)
            mats = qp_matrices(params)
            np_mats = {k: np.asarray(v) for k, v in mats._asdict().items()}
            args = (states, scen.references, scen.radii, deltas)
            t_jax = time_it(lambda: jax.block_until_ready(team_problems(*args, mats, params)), repeats)
            t_np = time_it(lambda: [numpy_agent(*args, params, np_mats, i) for i in range(n)], repeats)
            b_args = tuple(np.broadcast_to(a, (batch,) + a.shape).copy() for a in args)
            b_args[0][..., 2:] += rng.normal(size=(batch, n, 2)) * 0.1
            t_jax_b = time_it(lambda: jax.block_until_ready(team_problems(*b_args, mats, params)), repeats)
            rows.append(
                dict(
                    n=n,
                    N=N,
                    jax_ms=1e3 * t_jax,
                    numpy_ms=1e3 * t_np,
                    speedup=t_np / t_jax,
                    batch=batch,
                    jax_batch_ms=1e3 * t_jax_b,
                    numpy_batch_ms=1e3 * t_np * batch,
                    batch_speedup=t_np * batch / t_jax_b,
                )
            )
            print(f"n={n} N={N}: jax {1e3 * t_jax:.2f} ms, numpy {1e3 * t_np:.2f} ms", file=sys.stderr)
    return rows


def bench_split(steps):
    """Split the wall time of closed-loop control steps of the 20-agent circle (seed 0).

    Replays the observed states of a closed-loop run through the planner's own path (warm sides
    from the previous step, soft fallback), timing each stage.
    """
    from jvo import planner as planner_mod

    scen = jvo.scenarios.antipodal_circle(20, 10.0, 0.1, duration=12.5)
    params = jvo.Params(horizon=25)
    pl = jvo.Planner(params, scen)
    run = jvo.simulate(scen, pl, steps=steps, seed=0)  # realistic states
    pl.reset()
    split = {"geometry": 0.0, "handoff": 0.0, "assembly": 0.0, "bnb": 0.0, "total": 0.0}
    per_agent = []
    for t in range(steps):
        x = run.observed[t]
        t0 = time.perf_counter()
        out = jax.block_until_ready(team_problems(x, scen.references, scen.radii, pl.deltas, pl.mats, params))
        t1 = time.perf_counter()
        team = planner_mod.to_numpy(out)
        t2 = time.perf_counter()
        for i in range(scen.n_agents):
            ta = time.perf_counter()
            prob = pl.agent_problem(team, i)
            tb = time.perf_counter()
            pl._solve(prob, i, 0.0, x[i])
            tc = time.perf_counter()
            split["assembly"] += tb - ta
            split["bnb"] += tc - tb
            per_agent.append(tc - ta + (t2 - t0) / scen.n_agents)
        t3 = time.perf_counter()
        split["geometry"] += t1 - t0
        split["handoff"] += t2 - t1
        split["total"] += t3 - t0
    split["python"] = split["total"] - split["geometry"] - split["handoff"] - split["assembly"] - split["bnb"]
    per_step = {k: 1e3 * v / steps for k, v in split.items()}
    per_step["agent_median"] = 1e3 * float(np.median(per_agent))
    per_step["agent_p90"] = 1e3 * float(np.percentile(per_agent, 90))
    return per_step, run


def header():
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False
        ).stdout.strip()
    except OSError:
        commit = "?"
    return (
        f"jvo {jvo.__version__} (commit {commit}), jax {jax.__version__}, "
        f"{datetime.date.today()}, {platform.processor() or platform.machine()}, "
        f"{platform.python_version()}"
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--small", action="store_true", help="CI smoke run")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "step.json")
    args = ap.parse_args(argv)
    if args.small:
        rows = bench_step([4, 20], [10], batch=10, repeats=3)
        split, _ = bench_split(steps=5)
    else:
        rows = bench_step([4, 20, 50], [10, 25, 50], batch=100, repeats=10)
        split, _ = bench_split(steps=250)
    print(f"## Batched JAX team step vs per-agent numpy loop\n\n{header()}\n")
    print(
        "| n | N | JAX step [ms] | numpy loop [ms] | speed-up | batch | JAX batch [ms] "
        "| numpy batch [ms] | batch speed-up |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['n']} | {r['N']} | {r['jax_ms']:.3f} | {r['numpy_ms']:.3f} | "
            f"{r['speedup']:.1f}x | {r['batch']} | {r['jax_batch_ms']:.2f} | "
            f"{r['numpy_batch_ms']:.1f} | {r['batch_speedup']:.1f}x |"
        )
    print("\n## One control step of the 20-agent circle (N = 25), ms per step\n")
    print(
        "| geometry (JAX) | hand-off | assembly | B&B | Python | total | per agent (mean) "
        "| per agent-step median / p90 |"
    )
    print("|---|---|---|---|---|---|---|---|")
    print(
        f"| {split['geometry']:.2f} | {split['handoff']:.2f} | {split['assembly']:.2f} | "
        f"{split['bnb']:.2f} | {split['python']:.2f} | {split['total']:.2f} | "
        f"{split['total'] / 20:.2f} | {split['agent_median']:.2f} / {split['agent_p90']:.2f} |"
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"header": header(), "step": rows, "split_ms": split}, indent=2))


if __name__ == "__main__":
    main()
