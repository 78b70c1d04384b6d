"""Corridors that the uncertainty closes: the paper's open-loop propagation against the LQR
pre-stabilising feedback (`jvo.Params.feedback`).

    python bench/corridor.py            # margins, closed loop (3 maps x seeds 0-2), empirical risk
    python bench/corridor.py --small    # CI smoke run (corridor, seed 0, 10^4 samples)

1. Margins per prediction step k: the back-off of a polygon edge [m] (ε_on = ε / (n_o·O) of the
   corridor's 6-edge block, 2 polygons) and of a VO row [m/s] (δ_ij = δ / |B_i|, |B_i| = 1 and 5),
   and the feedback's input back-off [m/s²], at the default W; the width a corridor needs at
   step k for the agent's centre to fit (2 (r + g_edge)).
2. Closed loop (`jvo.simulate`): `scenarios/corridor.toml`, a 6 m long variant of it (the same
   1.3 m gap, `long_corridor`) and `scenarios/suite/door.toml`, both options, seeds 0-2: reached,
   safe, clearance to the walls, time to goal, soft steps.
3. Empirical risk (`jvo.rollouts.empirical_risk`, 10^5 samples) of the plans at states of the
   seed-0 run of each corridor: the active rows of hard plans against their allocation (Wilson
   intervals, 95 % jointly over each plan's rows by Bonferroni), the per-step joint risk, the
   policy's input leaving the box (against η), and the feedback plans rolled out *without*
   their feedback (what an open-loop check would say).

Writes bench/results/corridor/corridor.md and corridor.json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import multiprocessing
import os
import platform
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_platforms", "cpu")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import jvo  # noqa: E402
from jvo import rollouts  # noqa: E402
from jvo.metrics.summary import summarize  # noqa: E402
from jvo.prediction import covariances  # noqa: E402

OPTIONS = {"open loop (paper)": None, "lqr feedback": "lqr"}
STEPS_SHOWN = (1, 2, 5, 10, 15, 20)


def long_corridor() -> jvo.Scenario:
    """`scenarios/corridor.toml` with the 1.3 m corridor 6 m long instead of 2 m (goal 4 m further)."""
    left = [[-4.0, 3.5], [-1.55, 4.5], [-1.55, 10.5], [-4.0, 11.5]]
    right = [[1.5, 3.0], [3.0, 3.0], [3.0, 12.0], [1.5, 12.0], [-0.25, 10.5], [-0.25, 4.5]]
    return jvo.Scenario(
        starts=[[0.0, 0.0]],
        goals=[[0.0, 14.0]],
        radii=[0.2],
        obstacles=(np.array(left), np.array(right)),
        name="long_corridor",
        duration=10.0,
        planner={"horizon": 20},
        description="corridor.toml with a 6 m long, 1.3 m wide corridor",
    )


def scenarios(small: bool) -> dict:
    out = {"corridor": jvo.scenarios.load(ROOT / "scenarios" / "corridor.toml")}
    if not small:
        out["long_corridor"] = long_corridor()
        out["door"] = jvo.scenarios.load(ROOT / "scenarios" / "suite" / "door.toml")
    return out


def margins(params: jvo.Params) -> dict:
    """Back-offs per step k = 1..N for one option (see the module docstring)."""
    A = params.model.A
    Sigma = np.asarray(covariances(A, params.W, params.P, params.horizon, params.closed_loop))
    sd_p = np.sqrt(Sigma[:, 0, 0])  # along a unit normal (the covariances are isotropic)
    sd_v = np.sqrt(Sigma[:, 2, 2])
    q = lambda d: float(jvo.risk.quantile(d))  # noqa: E731
    edge = q(params.epsilon / (6 * 2)) * sd_p
    return {
        "sigma_p": sd_p.tolist(),
        "sigma_v": sd_v.tolist(),
        "edge": edge.tolist(),
        "vo_1": (q(params.delta / 1) * sd_v).tolist(),
        "vo_5": (q(params.delta / 5) * sd_v).tolist(),
        "input": [0.0, *params.feedback_input_backoff[1:, 0].tolist()],
        "width": (2 * (0.2 + edge)).tolist(),
    }


def run_one(job) -> dict:
    name, option, seed, small, budget = job
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    scen = scenarios(small)[name]
    extra = {} if budget is None else {"solver.time_budget": budget}
    params = scen.params(feedback=OPTIONS[option], **extra)
    planner = jvo.Planner(params, scen)
    steps = int(round(scen.duration / params.tau))
    t0 = time.perf_counter()
    run = jvo.simulate(scen, planner, steps, seed=seed)
    m = summarize(run, scen)
    ttg = [t for t in m["time_to_goal_s"] if t is not None]
    return {
        "scenario": name,
        "option": option,
        "seed": seed,
        "reached": m["reached"],
        "safe": m["safe"],
        "n_reached": sum(m["reached_agents"]),
        "n_agents": m["n_agents"],
        "clearance": m["min_obstacle_clearance"],
        "min_distance": m["min_distance"],
        "time_to_goal_mean": float(np.mean(ttg)) if ttg else None,
        "time_to_goal_max": float(np.max(ttg)) if len(ttg) == m["n_agents"] else None,
        "soft_steps": m["soft_steps"],
        "agent_steps": m["n_agents"] * m["n_steps"],
        "solve_ms_median": m["solve_time_ms"]["median"],
        "wall_s": time.perf_counter() - t0,
        "observed": run.observed.tolist() if seed == 0 and name != "door" else None,
    }


def _policy_inputs_out(params, x0, vs, n_samples, rng) -> float:
    """Largest per-step frequency (k ≥ 1) of the policy's input leaving the box (numpy MC)."""
    A, B, K = params.model.A, params.model.B, params.feedback_gain
    x = x0 + rng.multivariate_normal(np.zeros(4), params.P, size=n_samples)
    xbar, worst = np.array(x0), 0.0
    for k, v in enumerate(vs):
        u = v + (0.0 if k == 0 else (x - xbar) @ K.T)
        if k:
            worst = max(worst, float(np.mean(np.any(np.abs(u) > params.u_max, axis=-1))))
        x = x @ A.T + u @ B.T + rng.multivariate_normal(np.zeros(4), params.W, size=n_samples)
        xbar = A @ xbar + B @ v
    return worst


def risk_rows(name, option, observed, ts, n_samples) -> dict:
    """Empirical risk of the plans at the observed states ``observed[t]``, t in ts."""
    scen = scenarios(False)[name] if name != "corridor" else scenarios(True)[name]
    params = scen.params(feedback=OPTIONS[option], **{"solver.time_budget": 60.0})
    planner = jvo.Planner(params, scen)
    out = {"rows": 0, "above": 0, "max_ratio": 0.0, "joint_max": 0.0, "hard_plans": 0, "input_out": None}
    if params.feedback is not None:
        out.update(open_loop_rows=0, open_loop_above=0, open_loop_max_ratio=0.0)
    rng = np.random.default_rng(0)
    for t in ts:
        states = np.asarray(observed[t])
        team = planner.team(states)
        plans = planner.plan_team(team, states)
        if plans[0].stats.soft:
            continue
        out["hard_plans"] += 1
        rep = rollouts.empirical_risk(planner, states, plans, team, n_samples=n_samples, seed=int(t))
        r = rep.rows
        act = r["active"] & ~r["soft"]
        out["rows"] += int(act.sum())
        # Bonferroni over the plan's active rows: 95 % for all of them together
        low, _ = rollouts.wilson_interval(r["violations"][act], rep.n_samples, 1 - 0.05 / max(act.sum(), 1))
        out["above"] += int(np.sum(low > r["allocated"][act]))
        if act.any():
            out["max_ratio"] = max(out["max_ratio"], float(np.max(r["frequency"][act] / r["allocated"][act])))
        out["joint_max"] = max(out["joint_max"], float(np.max(rep.joint["frequency"])))
        if params.feedback is not None:
            us = np.stack([p.u for p in plans])
            worst = _policy_inputs_out(params, states[0], us[0], n_samples, rng)
            out["input_out"] = max(out["input_out"] or 0.0, worst)
            # the same rows, sampled without the feedback (the plan's v applied open loop)
            plain = params.replace(feedback=None)
            key = jax.random.key(int(t))
            for block in rollouts.team_rows(planner, team, states, plans):
                c = rollouts.violation_counts(block, states, us, plain, key, n_samples)
                freq = c["rows"][block.active] / c["n_samples"]
                n_act = max(int(block.active.sum()), 1)
                low, _ = rollouts.wilson_interval(c["rows"][block.active], c["n_samples"], 1 - 0.05 / n_act)
                out["open_loop_rows"] += int(block.active.sum())
                out["open_loop_above"] += int(np.sum(low > block.risk[block.active]))
                if freq.size:
                    ratio = float(np.max(freq / block.risk[block.active]))
                    out["open_loop_max_ratio"] = max(out["open_loop_max_ratio"], ratio)
    return out


def _fmt(x, spec=".3f"):
    return "–" if x is None else f"{x:{spec}}"


def markdown(meta, margin, runs, risk) -> str:
    lines = [
        "# Corridors that the uncertainty closes",
        "",
        f"{meta['date']} · jvo {meta['version']} · commit {meta['commit']} · {meta['cpu']}",
        "",
        f"Command: `{meta['command']}`",
        "",
        "## 1. Margins per prediction step (default W, ε = 0.01, δ = 0.1)",
        "",
        "| k | option | σ_p [m] | edge back-off [m] | width needed [m] "
        "| VO back-off, 1 / 5 neighbours [m/s] | input back-off [m/s²] |",
        "|---|---|---|---|---|---|---|",
    ]
    for k in STEPS_SHOWN:
        for option, m in margin.items():
            i = k - 1
            lines.append(
                f"| {k} | {option} | {m['sigma_p'][i]:.3f} | {m['edge'][i]:.3f} | {m['width'][i]:.2f} | "
                f"{m['vo_1'][i]:.3f} / {m['vo_5'][i]:.3f} | {m['input'][i]:.2f} |"
            )
    lines += [
        "",
        "Edge: ε_on = ε / (6 edges · 2 polygons) of the corridor's funnel block; width needed: "
        "2 (r + edge back-off), r = 0.2 m, the narrowest gap a predicted position at step k fits.",
        "",
        "## 2. Closed loop (`jvo.simulate`, seeds 0–2)",
        "",
        "| scenario | option | seeds reached | safe | min wall clearance [m] "
        "| time to goal, mean / max [s] | soft agent-steps | median solve [ms] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (scen, option), rs in _grouped(runs).items():
        clear = min(r["clearance"] for r in rs)
        ttg = [r["time_to_goal_mean"] for r in rs if r["time_to_goal_mean"] is not None]
        tmax = [r["time_to_goal_max"] for r in rs if r["time_to_goal_max"] is not None]
        soft = sum(r["soft_steps"] for r in rs)
        total = sum(r["agent_steps"] for r in rs)
        lines.append(
            f"| {scen} | {option} | {sum(r['reached'] for r in rs)}/{len(rs)} | "
            f"{sum(r['safe'] for r in rs)}/{len(rs)} | {clear:.3f} | "
            f"{_fmt(np.mean(ttg) if ttg else None, '.2f')} / {_fmt(max(tmax) if tmax else None, '.2f')} | "
            f"{soft} / {total} | {np.median([r['solve_ms_median'] for r in rs]):.1f} |"
        )
    lines += [
        "",
        "## 3. Empirical risk of the plans (seed-0 states, `jvo.rollouts`)",
        "",
        "| scenario | option | hard plans | active rows | rows above allocated (Wilson, Bonferroni 95 %) "
        "| max empirical / allocated | max per-step joint "
        "| policy input outside the box (max per step, η = 0.01) "
        "| same plans rolled out without feedback: rows above / max ratio |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (scen, option), r in risk.items():
        ol = f"{r['open_loop_above']} / {r['open_loop_max_ratio']:.2f}" if "open_loop_rows" in r else "–"
        lines.append(
            f"| {scen} | {option} | {r['hard_plans']} | {r['rows']} | {r['above']} | {r['max_ratio']:.2f} | "
            f"{r['joint_max']:.4f} | {_fmt(r['input_out'], '.4f')} | {ol} |"
        )
    return "\n".join(lines) + "\n"


def _grouped(runs):
    out = {}
    for r in runs:
        out.setdefault((r["scenario"], r["option"]), []).append(r)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", action="store_true", help="CI smoke: corridor, seed 0, 10^4 samples")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument(
        "--time-budget",
        type=float,
        default=None,
        help="Params.solver.time_budget of the closed-loop runs [s] (default: the real-time 0.02 s, whose "
        "outcome depends on the machine's load; a large one makes the runs reproducible)",
    )
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "corridor")
    args = ap.parse_args(argv)
    seeds = [0] if args.small else [int(s) for s in args.seeds.split(",")]
    n_samples = 10_000 if args.small else args.samples
    base = jvo.Params()
    margin = {option: margins(base.replace(feedback=fb)) for option, fb in OPTIONS.items()}
    jobs = [
        (name, option, seed, args.small, args.time_budget)
        for name in scenarios(args.small)
        for option in OPTIONS
        for seed in seeds
    ]
    with ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        runs = list(pool.map(run_one, jobs))
    risk = {}
    for r in runs:
        if r["observed"] is not None:
            T = len(r["observed"])
            ts = [20, 40, 60] if not args.small else [20]
            risk[(r["scenario"], r["option"])] = risk_rows(
                r["scenario"], r["option"], r["observed"], [t for t in ts if t < T], n_samples
            )
    try:
        commit = subprocess.check_output(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True).strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    meta = {
        "date": datetime.date.today().isoformat(),
        "version": jvo.__version__,
        "commit": commit,
        "cpu": platform.processor() or platform.machine(),
        "command": "python bench/corridor.py"
        + (" --small" if args.small else "")
        + ("" if args.time_budget is None else f" --time-budget {args.time_budget:g}"),
    }
    text = markdown(meta, margin, runs, risk)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    name = "corridor_small" if args.small else "corridor"
    if args.time_budget is not None:
        name += f"_budget{args.time_budget:g}"
    (args.out / f"{name}.md").write_text(text)
    for r in runs:
        r.pop("observed")
    data = {
        "meta": meta,
        "margins": margin,
        "runs": runs,
        "risk": [{"scenario": s, "option": o, **v} for (s, o), v in risk.items()],
    }
    (args.out / f"{name}.json").write_text(json.dumps(data, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
