"""Benchmark: bnb against SCIP, Gurobi and DAQP on the big-M MIQP of the same instances.

    python bench/bnb.py --small                 # CI smoke run (< 60 s)
    python bench/bnb.py                         # the full grid (N = 10…50, 3–19 neighbours)
    python bench/bnb.py --instances DIR         # replay DIR/*.npz (bnb.DisjunctiveQP.save format)

Prints a Markdown table (median / p90 time, shifted geometric mean of times normalised to the best
solver, nodes, correct rate = objective within 1e-6 relative of the best known) and writes JSON
under bench/results/. Every solver runs on one thread. Times are the solvers' own solve calls (model
building excluded for SCIP, Gurobi and DAQP; everything included for bnb). MIQP solvers' objectives
are re-solved as a QP at the sides they chose, so their tolerances do not count against them.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from importlib import metadata  # noqa: E402
from pathlib import Path  # noqa: E402

_HERE = Path(__file__).resolve().parent
_ROOT = _HERE.parent
# this file is called bnb.py: never let it shadow the package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path[:0] = [str(_ROOT), str(_ROOT / "tests" / "bnb")]

import numpy as np  # noqa: E402
from bnb_instances import mpc_instance  # noqa: E402
from bnb_references import daqp_big_m, gurobi_big_m, scip_big_m  # noqa: E402

import bnb  # noqa: E402

SHIFT = 0.010  # s, shift of the geometric mean
REL = 1e-6


def shifted_sides(sides: np.ndarray, n_neighbours: int, N: int) -> np.ndarray:
    """The planner's warm start: the previous step's sides moved one step earlier, last repeated."""
    s = sides.reshape(n_neighbours, N)
    return np.concatenate([s[:, 1:], s[:, -1:]], axis=1).ravel()


def instances(args):
    if args.instances:
        for path in sorted(Path(args.instances).glob("*.npz")):
            yield path.stem, bnb.DisjunctiveQP.load(path), None
        return
    if args.grid:
        grid = [tuple(int(v) for v in cell.split("x")) for cell in args.grid.split(",")]
        seeds = range(args.seeds)
    elif args.small:
        grid = [(10, 3), (20, 3), (20, 4)]
        seeds = range(2)
    else:
        grid = [(N, nn) for N in (10, 20, 30, 50) for nn in (3, 5, 9, 19)]
        seeds = range(args.seeds)
    for N, nn in grid:
        for seed in seeds:
            prob = mpc_instance(N, nn, seed=1000 * N + 10 * nn + seed)
            yield f"mpc-N{N}-nb{nn}-s{seed}", prob, (nn, N)


def run_bnb(prob, structure, args):
    sol = bnb.solve(prob, time_limit=args.time_limit)
    out = {
        "bnb": dict(
            time=sol.time,
            objective=sol.objective,
            nodes=sol.nodes,
            status=sol.status.name.lower(),
            qp_time=sol.stats.qp_time,
        )
    }
    if sol.sides is not None and structure is not None and structure[0] * structure[1] == (prob.n_groups):
        warm = shifted_sides(sol.sides, *structure)
        ws = bnb.solve(prob, warm_sides=warm, time_limit=args.time_limit)
        out["bnb+warm"] = dict(
            time=ws.time,
            objective=ws.objective,
            nodes=ws.nodes,
            status=ws.status.name.lower(),
            qp_time=ws.stats.qp_time,
            warm_optimal=ws.stats.warm_sides_optimal,
        )
    return out


def run_reference(name, fn, prob, args):
    n_bin = prob.group_rows.size
    if name == "daqp" and n_bin > args.daqp_max_binaries:
        return dict(skipped=f"{n_bin} binaries > --daqp-max-binaries (DAQP has no time limit)")
    try:
        ref = fn(prob) if name == "daqp" else fn(prob, time_limit=args.time_limit)
    except Exception as exc:  # licence refusals (Gurobi), missing packages
        return dict(skipped=f"{type(exc).__name__}: {str(exc).splitlines()[0][:80]}")
    return dict(time=ref.seconds, objective=ref.objective, nodes=ref.nodes, status=ref.status)


def summarise(rows, solvers, time_limit):
    best = {}
    for inst, res in rows.items():
        objs = [
            r["objective"]
            for r in res.values()
            if "objective" in r and r["objective"] is not None and math.isfinite(r["objective"])
        ]
        best[inst] = min(objs) if objs else math.inf
    table = {}
    for s in solvers:
        times, nodes, correct, ran, skipped = [], [], 0, 0, 0
        for inst, res in rows.items():
            r = res.get(s)
            if r is None or "skipped" in r:
                skipped += 1
                continue
            ran += 1
            ok = (math.isinf(best[inst]) and math.isinf(r["objective"])) or (
                math.isfinite(r["objective"])
                and abs(r["objective"] - best[inst]) <= REL * max(1.0, abs(best[inst]))
            )
            correct += ok
            times.append(r["time"] if ok else max(r["time"], time_limit))
            if r.get("nodes") is not None:
                nodes.append(r["nodes"])
        if not ran:
            table[s] = dict(ran=0, skipped=skipped)
            continue
        t = np.array(times)
        table[s] = dict(
            ran=ran,
            skipped=skipped,
            correct=correct / ran,
            median_ms=float(np.median(t) * 1e3),
            p90_ms=float(np.percentile(t, 90) * 1e3),
            sgm=float(np.exp(np.mean(np.log(t + SHIFT))) - SHIFT),
            nodes=float(np.median(nodes)) if nodes else None,
        )
    finite = [v["sgm"] for v in table.values() if "sgm" in v]
    for v in table.values():
        if "sgm" in v:
            v["sgm_ratio"] = v["sgm"] / min(finite)
    return table


def header() -> dict:
    def version(dist):
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return "not installed"

    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=_ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return dict(
        date=datetime.datetime.now().isoformat(timespec="seconds"),
        commit=commit,
        cpu=cpu,
        python=platform.python_version(),
        bnb=bnb.__version__,
        proxsuite=version("proxsuite"),
        numpy=version("numpy"),
        pyscipopt=version("PySCIPOpt"),
        gurobipy=version("gurobipy"),
        daqp=version("daqp"),
    )


def markdown(head, table, n_inst) -> str:
    lines = [
        f"bnb benchmark — {head['date']}, commit {head['commit']}, {head['cpu']}, one thread",
        f"versions: bnb {head['bnb']}, proxsuite {head['proxsuite']}, PySCIPOpt "
        f"{head['pyscipopt']}, gurobipy {head['gurobipy']}, daqp {head['daqp']}, "
        f"numpy {head['numpy']}; {n_inst} instances",
        "",
        "| solver | ran | skipped | correct | median [ms] | p90 [ms] | shifted GM ratio | nodes |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s, v in table.items():
        if not v.get("ran"):
            lines.append(f"| {s} | 0 | {v['skipped']} | – | – | – | – | – |")
            continue
        nodes = "–" if v["nodes"] is None else f"{v['nodes']:.0f}"
        lines.append(
            f"| {s} | {v['ran']} | {v['skipped']} | {100 * v['correct']:.0f} % | "
            f"{v['median_ms']:.2f} | {v['p90_ms']:.2f} | {v['sgm_ratio']:.2f} | {nodes} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", action="store_true", help="a few instances, for CI (< 60 s)")
    ap.add_argument("--instances", help="replay DIR/*.npz instead of generated instances")
    ap.add_argument("--seeds", type=int, default=3, help="seeds per (N, neighbours) cell")
    ap.add_argument("--grid", help="cells NxNEIGHBOURS, comma separated, e.g. 20x3,20x5")
    ap.add_argument("--solvers", default="bnb,scip,gurobi,daqp")
    ap.add_argument("--time-limit", type=float, default=None, help="seconds per solve")
    ap.add_argument(
        "--daqp-max-binaries",
        type=int,
        default=None,
        help="skip DAQP above this many binaries (default 120 small, 200 full)",
    )
    ap.add_argument("--out", default=str(_HERE / "results"))
    args = ap.parse_args(argv)
    if args.time_limit is None:
        args.time_limit = 5.0 if args.small else 120.0
    if args.daqp_max_binaries is None:
        args.daqp_max_binaries = 120 if args.small else 200
    wanted = args.solvers.split(",")
    refs = {"scip": scip_big_m, "gurobi": gurobi_big_m, "daqp": daqp_big_m}
    rows, solvers = {}, []
    for name, prob, structure in instances(args):
        res = run_bnb(prob, structure, args) if "bnb" in wanted else {}
        for s in wanted:
            if s in refs:
                res[s] = run_reference(s, refs[s], prob, args)
        for s in res:
            if s not in solvers:
                solvers.append(s)
        rows[name] = res
        print(
            f"{name}: n={prob.n} groups={prob.n_groups} "
            + ", ".join(
                f"{s} {r['time'] * 1e3:.1f} ms" if "time" in r else f"{s} skipped" for s, r in res.items()
            ),
            file=sys.stderr,
            flush=True,
        )
    head = header()
    table = summarise(rows, solvers, args.time_limit)
    print(markdown(head, table, len(rows)))
    skipped = {
        s: sorted({r[s]["skipped"] for r in rows.values() if "skipped" in r.get(s, {})}) for s in solvers
    }
    for s, why in skipped.items():
        if why:
            print(f"\n{s} skipped some instances: {'; '.join(why)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tag = "small" if args.small else ("replay" if args.instances else "full")
    path = out / f"bnb-{tag}-{head['date'].replace(':', '')}.json"
    path.write_text(json.dumps(dict(header=head, table=table, instances=rows), indent=1, default=float))
    print(f"\nwrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
