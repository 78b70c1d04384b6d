"""Dump the disjunctive QPs the planner hands to bnb in dense scenes, for `bench/bnb.py --instances`.

    python bench/dump_problems.py                       # swap50, blocks_swap, door, circle20 → out/bnb-dense
    python bench/dump_problems.py --scenes door --steps 40 --max-per-scene 20 --out /tmp/dense

Runs the planner "ours" closed loop on each scene (seed ``--seed``; 120 control steps, 250 for the
circle, or ``--steps``) inside `bnb.record`, which saves every ``--every``-th problem given to
`bnb.solve` (the hard B&B and the fallback's feasibility checks alike), at most
``--max-per-scene`` per scene spread evenly over the run (``spread=True``), as
``OUT/<scene>/NNNNNN.npz`` plus its ``.options.npz`` (warm sides, priorities, limits). The
wall-clock limits of the planner (``solver.time_budget``, ``solver.time_limit``) are raised to
``--time-limit`` so that only node limits (``--node-limit``, ``--fallback-node-limit``, lowered to
keep the run short) stop a solve: the run, and so the dumped set, is the same on every machine (for one
version of bnb: its plans feed the closed loop). Writes ``OUT/stats.md`` (variables, rows,
groups, sides per scene) and ``OUT/stats.json``; ``--stats-only`` rewrites them from the files.

The circle is `jvo.scenarios.antipodal_circle` with 20 agents, R 10 m, agent radius 0.1 m and
N = 25 (the paper's task, as ``jvo run circle --agents 20`` builds it).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_platforms", "cpu")

ROOT = Path(__file__).resolve().parents[1]
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != ROOT / "bench"]
sys.path.insert(0, str(ROOT))
import bnb  # noqa: E402
import jvo  # noqa: E402

SCENES = ("swap50", "blocks_swap", "door", "circle20")
#: Control steps per scene unless --steps is given: the suite's scenes are dense from the start,
#: the circle's agents meet at its centre after about 6 s (120 steps of 0.05 s).
STEPS = {"circle20": 250}
DEFAULT_STEPS = 120


def scenario(name: str):
    """The named scene: a file of scenarios/suite, or "circle20" (the paper's 20-agent circle)."""
    if name == "circle20":
        scen = jvo.scenarios.antipodal_circle(20, 10.0, 0.1, duration=12.5)
        return scen.replace(planner={"horizon": 25})
    return jvo.scenarios.load(ROOT / "scenarios" / "suite" / f"{name}.toml")


def problem_stats(prob: bnb.DisjunctiveQP) -> dict:
    """Sizes of one problem: variables, rows (always-on and grouped), groups, sides (grouped rows)."""
    return dict(
        n=prob.n,
        m=prob.m,
        always_on=int(prob.always_on.size),
        groups=prob.n_groups,
        sides=int(prob.group_rows.size),
    )


def summarise(per_scene: dict[str, list[dict]]) -> str:
    """Markdown table: per scene the count and min / median / max of each size."""
    keys = ("n", "m", "groups", "sides")
    lines = [
        "| scene | problems | " + " | ".join(f"{k} (min / median / max)" for k in keys) + " |",
        "|---|---|" + "---|" * len(keys),
    ]
    everything = [s for stats in per_scene.values() for s in stats]
    for label, stats in [*per_scene.items(), ("all", everything)]:
        if not stats:
            lines.append(f"| {label} | 0 |" + " – |" * len(keys))
            continue
        cells = []
        for k in keys:
            v = np.array([s[k] for s in stats])
            cells.append(f"{v.min()} / {np.median(v):.0f} / {v.max()}")
        lines.append(f"| {label} | {len(stats)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def dump_scene(name: str, out: Path, args) -> list[dict]:
    """Run one scene with recording on; returns the statistics of the problems saved."""
    scen = scenario(name)
    params = scen.params(
        solver=dict(
            time_budget=args.time_limit,
            time_limit=args.time_limit,
            node_limit=args.node_limit,
            fallback_node_limit=args.fallback_node_limit,
        )
    )
    n_steps = max(1, round(scen.duration / params.tau))
    n_steps = min(n_steps, args.steps or STEPS.get(name, DEFAULT_STEPS))
    planner = jvo.registry.make_planner("ours", params, scen)
    planner.plan_all(scen.initial_states)  # warm-up (JIT); nothing recorded
    planner.reset()
    folder = out / name
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.npz"):
        old.unlink()
    t0 = time.perf_counter()
    with bnb.record(folder, max_problems=args.max_per_scene, every=args.every, spread=True) as rec:
        jvo.simulate(scen, planner, n_steps, seed=args.seed, W=params.W)
    print(
        f"{name}: {n_steps} steps, {rec.seen} bnb.solve calls, {rec.saved} saved "
        f"in {time.perf_counter() - t0:.0f} s",
        file=sys.stderr,
        flush=True,
    )
    return folder_stats(name, folder)


def folder_stats(name: str, folder: Path) -> list[dict]:
    """`problem_stats` of every problem file in `folder` (labelled ``name/FILE``)."""
    stats = []
    for path in sorted(folder.glob("[0-9]*[0-9].npz")):
        stats.append(dict(file=f"{name}/{path.name}", **problem_stats(bnb.DisjunctiveQP.load(path))))
    return stats


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--scenes", default=",".join(SCENES), help="comma-separated (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=None, help="steps per scene (default 120, circle 250)")
    ap.add_argument("--every", type=int, default=1, help="save one bnb.solve call in this many")
    ap.add_argument(
        "--max-per-scene",
        type=int,
        default=120,
        help="cap per scene; past it every other file is dropped and the stride doubled, so "
        "between half and all of it remain, spread over the run (default %(default)s)",
    )
    ap.add_argument("--node-limit", type=int, default=200, help="planner's B&B node limit")
    ap.add_argument("--fallback-node-limit", type=int, default=30, help="per feasibility check")
    ap.add_argument("--time-limit", type=float, default=60.0, help="planner's wall-clock limits [s]")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bnb-dense")
    ap.add_argument("--stats-only", action="store_true", help="only recompute OUT/stats.md from the files")
    args = ap.parse_args(argv)
    per_scene = {}
    for name in [s.strip() for s in args.scenes.split(",") if s.strip()]:
        if args.stats_only:
            per_scene[name] = folder_stats(name, args.out / name)
        else:
            per_scene[name] = dump_scene(name, args.out, args)
    table = summarise(per_scene)
    command = " ".join(["python bench/dump_problems.py", *(sys.argv[1:] if argv is None else argv)])
    (args.out / "stats.md").write_text(f"# Dumped problems\n\nCommand: `{command}`\n\n{table}")
    (args.out / "stats.json").write_text(json.dumps(dict(command=command, problems=per_scene), indent=1))
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
