"""Closed-loop study throughput: runs per minute, serial and with 1 and 2 Dask workers.

    python bench/study.py                 # 6-agent circle (5 s, N = 20), 8 runs per executor
    python bench/study.py --small         # CI smoke run (2 agents, short runs)

Each executor runs the same runs (same seeds) in a fresh study directory; the times include
worker start-up (Dask LocalCluster and per-process JIT compilation), as a user sees them. Prints
a markdown table, the projected wall time of a 1,000-run study, and writes
bench/results/study/bench.json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_platforms", "cpu")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jvo import study  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", action="store_true")
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument(
        "--executors",
        default="serial-batch1,serial,dask-1,dask-2",
        help="comma-separated: serial (lockstep batches), serial-batch1, processes-2, dask-1, dask-2",
    )
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "study")
    args = ap.parse_args()
    if args.small:
        base = dict(scenarios=("circle2",), steps=20, fixed=(("horizon", 8),), runs=4)
    else:
        base = dict(scenarios=("circle6",), runs=args.runs)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.executors.split(","):
            kind, _, k = name.partition("-")
            batch = 1 if name == "serial-batch1" else 4
            spec = study.StudySpec(planners=("ours",), noise=(1.0,), seed=0, batch_size=batch, **base)
            kw = (
                {"executor": "inprocess"}
                if kind == "serial"
                else {"executor": "dask" if kind == "dask" else "processes", "workers": int(k)}
            )
            t = time.perf_counter()
            res = study.run_study(spec, Path(tmp) / name, progress=False, **kw)
            wall = time.perf_counter() - t
            rows.append(
                {
                    "executor": name,
                    "runs": res.n_new,
                    "wall_s": wall,
                    "runs_per_minute": 60 * res.n_new / wall,
                    "success": sum(res.table.column("success").to_pylist()),
                }
            )
    load = os.getloadavg()[0]
    print(
        f"study throughput: {base['scenarios'][0]}, {rows[0]['runs']} runs per executor; "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average "
        f"{load:.1f} (shared machine), {datetime.date.today()}\n"
    )
    print("| executor | runs | wall [s] | runs / minute | 1,000 runs [min] |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['executor']} | {r['runs']} | {r['wall_s']:.1f} | {r['runs_per_minute']:.2f} | "
            f"{1000 / r['runs_per_minute']:.0f} |"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / ("bench-small.json" if args.small else "bench.json")
    path.write_text(
        json.dumps(
            {
                "date": datetime.datetime.now().isoformat(timespec="seconds"),
                "load_average": load,
                "spec": base,
                "rows": rows,
            },
            indent=2,
            default=str,
        )
    )
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
