"""The scenario suite: every planner on every scene of ``scenarios/suite`` over a few seeds.

    python bench/suite.py                                   # all scenes, ours/orca/pbmpc, seeds 0-2
    python bench/suite.py --scenes door,bottleneck --seeds 0 --planners ours
    python bench/suite.py --small                           # CI smoke run: 2 small scenes, 40 steps

Per run: ``params = scen.params()`` (the file's ``[planner]`` overrides), the planner from
`jvo.registry.make_planner`, one warm-up step (JIT compilation is not timed), then
``jvo.simulate(scen, planner, steps, seed=seed, W=params.W)`` with ``steps = round(duration/tau)``
(``--steps`` caps it) and `jvo.metrics.summarize`; ``--set NAME=VALUE`` overrides a `jvo.Params`
field in every run (after the scene's own ``[planner]`` values), to compare formulations. One
row per scene and planner, aggregated over seeds, and one overall row per planner:

- runs: completed runs (seeds; over scenes in the overall row), "k/m" when some failed.
- safe: agents never in a collision (agent-agent overlap or obstacle penetration, continuous time)
  over all agents of all seeds; pairs / pen.: colliding agent pairs / (agent, obstacle) penetrations;
  collided runs: the runs with a colliding pair or a penetration, with the 95 % Wilson interval
  of that rate (a rare failure's rate over many seeds: ``--seeds`` 0,1,…,59).
- min gap: smallest ``distance - r_i - r_j`` [m]; min clear.: smallest obstacle clearance [m].
- reached: agents that came within 0.1 m of their goal; soft %: agent-steps on the soft fallback;
  brake %: agent-steps whose status names the last resorts ("brake", "penetration").
- ms per agent-step (mean / p99 / max of ``run.solve_time``, pooled over seeds); > budget %: the
  agent-steps whose solve overran ``Params.solver.time_budget`` (the real-time contract); wall ÷ sim: the
  closed loop's wall time over the simulated time; deadlocked: summed ``deadlocked_agents`` of the
  summary ("—" where `summarize` does not report it).

PB-MPC and VO have no obstacle support: their cells on maps read "n/a". A run that raises is
reported in its row (notes) and the bench goes on. Writes ``OUT/suite.md`` and ``OUT/suite.json``
(every run's summary) under ``--out`` (default bench/results/suite); ``--save-runs`` also writes
``OUT/runs/<scene>/<planner>-s<seed>.npz``, and ``--save-failing`` writes only the runs with a
colliding pair or an obstacle penetration (a rare failure can then be replayed: ``jvo.Run.load``).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import platform
import subprocess
import sys
import time
import traceback
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_platforms", "cpu")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import jvo  # noqa: E402
from bench._machine import cpu_name  # noqa: E402
from jvo import metrics  # noqa: E402
from jvo.cli.study import parse_assignment  # noqa: E402
from jvo.plans import PlanStatus  # noqa: E402
from jvo.rollouts import wilson_interval  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SUITE = ROOT / "scenarios" / "suite"
SMALL_SCENES = ("streams_perpendicular", "corner_starts")
NA = "n/a (no obstacles support)"
DASH = "—"


def _list(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def scene_files(names: list[str] | None) -> list[Path]:
    """The suite's files, all or those whose stem is in ``names`` (in that order)."""
    files = {p.stem: p for p in sorted(SUITE.glob("*.toml"))}
    if not names:
        return list(files.values())
    unknown = [n for n in names if n not in files]
    if unknown:
        raise SystemExit(f"unknown scene(s) {', '.join(unknown)}; the suite has: {', '.join(files)}")
    return [files[n] for n in names]


def _is_last_resort(status: np.ndarray) -> np.ndarray:
    """(T, n) bool: the agent-steps whose `jvo.plans.PlanStatus` is a last resort."""
    names, inverse = np.unique(np.asarray(status, dtype=str), return_inverse=True)
    last = np.array([PlanStatus(s).is_last_resort for s in names], dtype=bool)
    return last[inverse].reshape(np.shape(status))


def _levels(status: np.ndarray) -> dict:
    """How many agent-steps ended each way (`jvo.plans.PlanStatus` values)."""
    names, counts = np.unique(np.asarray(status, dtype=str), return_counts=True)
    return {str(k): int(v) for k, v in zip(names, counts, strict=True)}


def run_one(
    scen,
    planner_name: str,
    seed: int,
    steps: int | None,
    save_dir: Path | None,
    overrides: dict | None = None,
    save_failing: bool = False,
) -> dict:
    """One closed loop; returns its record (summary, per-agent safety, pooled arrays).

    The run is written to ``save_dir/<planner>-s<seed>.npz`` when ``save_dir`` is given, always,
    or (``save_failing``) only when a pair collided or an agent entered an obstacle.

    ``status`` is "ok", "n/a" (the planner rejects the scene's obstacles) or "error" (``error``
    holds the exception); the bench never stops on one run.
    """
    rec = {
        "scene": scen.name,
        "planner": planner_name,
        "seed": int(seed),
        "status": "ok",
        "error": None,
        "n_agents": scen.n_agents,
    }
    try:
        params = scen.params(**(overrides or {}))
        n_steps = max(1, round(scen.duration / params.tau))
        if steps is not None:
            n_steps = min(n_steps, steps)
        rec["steps"] = n_steps
        try:
            planner = jvo.registry.make_planner(planner_name, params, scen)
        except jvo.JvoError as exc:
            if scen.obstacles and "obstacle" in str(exc).lower():
                rec.update(status="n/a", error=str(exc))
                return rec
            raise
        planner.plan_all(scen.initial_states)  # warm-up: JIT compilation for this team size
        run = jvo.simulate(scen, planner, n_steps, seed=seed, W=params.W)
        summary = metrics.summarize(run, scen)
        pairs = metrics.pairwise_min_distance(run.states, run.radii, run.tau)
        unsafe = np.any(pairs.gaps < 0.0, axis=1)
        penetrations = 0
        if scen.obstacles:
            clear = metrics.obstacle_clearance(run.states, run.radii, scen.obstacles)
            unsafe |= np.any(clear < 0.0, axis=1)
            penetrations = int(np.sum(clear < 0.0))
        deadlocked = summary.get("deadlocked_agents")
        rec.update(
            summary=summary,
            unsafe_agents=[bool(x) for x in unsafe],
            colliding_pairs=int(pairs.collisions),
            penetrations=penetrations,
            min_gap=float(pairs.gap),
            min_clearance=summary.get("min_obstacle_clearance"),
            reached=int(np.sum(summary["reached_agents"])),
            soft_steps=int(np.sum(run.soft)),
            last_resort_steps=int(np.sum(_is_last_resort(run.status))),
            agent_steps=int(run.soft.size),
            wall_s=float(run.info["wall_time_s"]),
            sim_s=float(run.n_steps * run.tau),
            deadlocked=None if deadlocked is None else int(np.sum(deadlocked)),
            over_budget_steps=int(np.sum(run.solve_time > params.solver.time_budget)),
            fallback_levels=_levels(run.status),
        )
        rec["_solve_ms"] = 1e3 * np.asarray(run.solve_time, dtype=np.float64).ravel()
        failed = rec["colliding_pairs"] > 0 or penetrations > 0
        if save_dir is not None and (failed or not save_failing):
            save_dir.mkdir(parents=True, exist_ok=True)
            run.save(save_dir / f"{planner_name}-s{seed}.npz")
            rec["saved_run"] = str(save_dir / f"{planner_name}-s{seed}.npz")
    except Exception as exc:  # noqa: BLE001 - one failing run must not stop the bench
        rec.update(status="error", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
        print(f"\n{scen.name} / {planner_name} / seed {seed} failed:\n{rec['traceback']}", file=sys.stderr)
    return rec


def aggregate(recs: list[dict]) -> dict:
    """One row's numbers from the records of its runs (seeds; or scenes, for the overall row)."""
    ok = [r for r in recs if r["status"] == "ok"]
    row = {
        "runs": len(recs),
        "ok": len(ok),
        "na": sum(r["status"] == "n/a" for r in recs),
        "errors": [f"seed {r['seed']}: {r['error']}" for r in recs if r["status"] == "error"],
    }
    if not ok:
        return row
    times = np.concatenate([r["_solve_ms"] for r in ok])
    clears = [r["min_clearance"] for r in ok if r["min_clearance"] is not None]
    dead = [r["deadlocked"] for r in ok]
    agent_steps = sum(r["agent_steps"] for r in ok)
    row.update(
        agents=sum(r["n_agents"] for r in ok),
        safe_agents=sum(r["n_agents"] - sum(r["unsafe_agents"]) for r in ok),
        colliding_pairs=sum(r["colliding_pairs"] for r in ok),
        penetrations=sum(r["penetrations"] for r in ok),
        collided_runs=sum(r["colliding_pairs"] > 0 or r["penetrations"] > 0 for r in ok),
        has_obstacles=any(r["min_clearance"] is not None for r in ok),
        min_gap=min(r["min_gap"] for r in ok),
        min_clearance=min(clears) if clears else None,
        reached=sum(r["reached"] for r in ok),
        soft_pct=100.0 * sum(r["soft_steps"] for r in ok) / agent_steps,
        brake_pct=100.0 * sum(r["last_resort_steps"] for r in ok) / agent_steps,
        agent_steps=agent_steps,
        mean_ms=float(times.mean()),
        p99_ms=float(np.percentile(times, 99)),
        max_ms=float(times.max()),
        wall_over_sim=sum(r["wall_s"] for r in ok) / sum(r["sim_s"] for r in ok),
        over_budget_pct=100.0 * sum(r["over_budget_steps"] for r in ok) / agent_steps,
        deadlocked=None if any(d is None for d in dead) else int(sum(dead)),
    )
    return row


COLUMNS = (
    "scene",
    "planner",
    "n",
    "runs",
    "safe",
    "pairs / pen.",
    "collided runs (95 %)",
    "min gap [m]",
    "min clear. [m]",
    "reached",
    "soft %",
    "brake %",
    "ms / agent-step (mean / p99 / max)",
    "> budget %",
    "wall ÷ sim",
    "deadlocked",
    "notes",
)


def _cells(label: tuple[str, str], n: str, row: dict) -> list[str]:
    failed = len(row["errors"])
    runs = f"{row['ok']}/{row['ok'] + failed}" if failed else str(row["ok"])
    notes = "; ".join(e[:120].replace("|", "/").replace("\n", " ") for e in row["errors"])
    if not row["ok"]:
        first = NA if row["na"] else "error"
        return [*label, n, runs if failed else DASH, first] + [""] * (len(COLUMNS) - 6) + [notes]
    if row["na"]:
        notes = "; ".join(filter(None, [f"{row['na']} n/a (no obstacles support)", notes]))
    return [
        *label,
        n,
        runs,
        f"{row['safe_agents']}/{row['agents']}",
        f"{row['colliding_pairs']} / {row['penetrations']}",
        _rate(row["collided_runs"], row["ok"]),
        f"{row['min_gap']:.3f}",
        f"{row['min_clearance']:.3f}" if row["min_clearance"] is not None else DASH,
        f"{row['reached']}/{row['agents']}",
        f"{row['soft_pct']:.1f}",
        f"{row['brake_pct']:.2f}",
        f"{row['mean_ms']:.2f} / {row['p99_ms']:.1f} / {row['max_ms']:.1f}",
        f"{row['over_budget_pct']:.2f}",
        f"{row['wall_over_sim']:.2f}",
        str(row["deadlocked"]) if row["deadlocked"] is not None else DASH,
        notes,
    ]


def _rate(k: int, n: int) -> str:
    """``k/n (lo–hi %)``: a count of runs with its 95 % Wilson interval."""
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} ({100 * float(lo):.1f}–{100 * float(hi):.1f} %)"


def _table(lines: list[list[str]]) -> str:
    out = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    out += ["| " + " | ".join(c) + " |" for c in lines]
    return "\n".join(out) + "\n"


def tables(recs: list[dict], scenes: list, planners: list[str]) -> tuple[str, str, dict]:
    """The per-scene table, the overall table (Markdown) and the rows as a dict."""
    rows, lines = {}, []
    for scen in scenes:
        for p in planners:
            group = [r for r in recs if r["scene"] == scen.name and r["planner"] == p]
            if group:
                rows[f"{scen.name}/{p}"] = row = aggregate(group)
                lines.append(_cells((scen.name, p), str(scen.n_agents), row))
    overall = []
    for p in planners:
        group = [r for r in recs if r["planner"] == p]
        if group:
            rows[f"overall/{p}"] = row = aggregate(group)
            n_scenes = len({r["scene"] for r in group if r["status"] == "ok"})
            label = f"all ({n_scenes} scene{'s' if n_scenes != 1 else ''})"
            overall.append(_cells((label, p), str(row.get("agents", "")), row))
    return _table(lines), _table(overall), rows


def _meta(argv: list[str]) -> dict:
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT, check=False
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            cwd=ROOT,
            check=False,
        ).stdout.strip()
    except OSError:
        commit, dirty = "", ""
    cpu = cpu_name()
    return {
        "jvo": jvo.__version__,
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "commit": (commit or "unknown") + (" (with local changes)" if dirty else ""),
        "cpu": cpu,
        "cores": _cores(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "command": " ".join(["python bench/suite.py", *argv]),
    }


def _cores() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seeds", default="0,1,2", help="comma-separated run seeds (default %(default)s)")
    ap.add_argument(
        "--planners",
        default="ours,orca,pbmpc",
        help=f"comma-separated, of {', '.join(jvo.registry.PLANNER_NAMES)}",
    )
    ap.add_argument("--scenes", default="", help="comma-separated file stems (default: all)")
    ap.add_argument("--steps", type=int, default=None, help="cap on control steps per run")
    ap.add_argument(
        "--small", action="store_true", help=f"CI smoke run: {', '.join(SMALL_SCENES)}, seed 0, 40 steps"
    )
    ap.add_argument("--save-runs", action="store_true", help="write OUT/runs/<scene>/<planner>-s<seed>.npz")
    ap.add_argument(
        "--save-failing",
        action="store_true",
        help="write a run to OUT/runs/ only when a pair collides or an agent enters an obstacle",
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        type=lambda text: parse_assignment(text, False),  # the parser of `jvo study --set`
        metavar="NAME=VALUE",
        help="override a jvo.Params field for every run (after the scene's own), e.g. responsibility=1.0",
    )
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "suite")
    ap.add_argument(
        "--dump-problems",
        type=Path,
        metavar="DIR",
        help="save the problems given to bnb.solve to DIR/<scene>/ (bnb.record; replay with bench/bnb.py)",
    )
    ap.add_argument("--dump-max", type=int, default=200, help="with --dump-problems: at most this many a run")
    argv = sys.argv[1:] if argv is None else list(argv)
    args = ap.parse_args(argv)
    if args.small:
        args.scenes = args.scenes or ",".join(SMALL_SCENES)
        args.seeds = "0"
        args.steps = 40 if args.steps is None else args.steps
    if args.steps is not None and args.steps < 1:
        raise SystemExit(f"--steps must be >= 1, got {args.steps}")
    seeds = [int(s) for s in _list(args.seeds)]
    overrides = dict(args.set)
    planners = _list(args.planners)
    unknown = [p for p in planners if p not in jvo.registry.PLANNER_NAMES]
    if unknown:
        raise SystemExit(
            f"unknown planner(s) {', '.join(unknown)}; choose from {', '.join(jvo.registry.PLANNER_NAMES)}"
        )
    scenes = [jvo.scenarios.load(p) for p in scene_files(_list(args.scenes))]

    from tqdm.auto import tqdm

    jobs = [(s, p, seed) for s in scenes for p in planners for seed in seeds]
    recs = []
    t0 = time.perf_counter()
    with tqdm(total=len(jobs), unit="run", desc="suite") as bar:
        for scen, p, seed in jobs:
            bar.set_postfix_str(f"{scen.name} {p} s{seed}")
            save_dir = args.out / "runs" / scen.name if args.save_runs or args.save_failing else None
            dump = contextlib.nullcontext()
            if args.dump_problems is not None:
                import bnb

                dump = bnb.record(args.dump_problems / scen.name, max_problems=args.dump_max, spread=True)
            only_failing = args.save_failing and not args.save_runs
            with dump:
                recs.append(run_one(scen, p, seed, args.steps, save_dir, overrides, only_failing))
            bar.update()
    total_s = time.perf_counter() - t0

    meta = _meta(argv)
    per_scene, overall, rows = tables(recs, scenes, planners)
    steps_note = f"at most {args.steps} steps per run" if args.steps else "steps = duration / tau"
    md = "\n".join(
        [
            "# Scenario suite",
            "",
            f"{meta['date']}, jvo {meta['jvo']} (commit {meta['commit']}), jax {meta['jax']}, "
            f"Python {meta['python']}, {meta['cpu']} ({meta['cores']} cores), one thread per solve.",
            "",
            f"Command: `{meta['command']}`",
            "",
            f"Seeds {', '.join(map(str, seeds))}; {steps_note}; {len(jobs)} runs in {total_s:.0f} s. "
            "Columns: see the docstring of bench/suite.py (safe and reached count agents over all "
            "seeds; times are per agent-step, pooled over seeds, JIT warm-up excluded; timings are "
            "noisy on a shared machine).",
            "",
            "## Per scene",
            "",
            per_scene,
            "## Overall",
            "",
            overall,
        ]
    )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "suite.md").write_text(md)
    public = [{k: v for k, v in r.items() if not k.startswith("_")} for r in recs]
    (args.out / "suite.json").write_text(
        json.dumps(
            {
                "meta": meta,
                "seeds": seeds,
                "planners": planners,
                "scenes": [s.name for s in scenes],
                "steps_cap": args.steps,
                "rows": rows,
                "runs": public,
            },
            indent=1,
            default=str,
        )
    )
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
