"""Benchmark: bnb against SCIP, Gurobi and DAQP on the big-M MIQP of the same instances.

    python bench/bnb.py --small                 # CI smoke run (< 60 s)
    python bench/bnb.py                         # the full grid (N = 10…50, 3–19 neighbours)
    python bench/bnb.py --instances DIR         # replay DIR/**/*.npz (bnb.DisjunctiveQP.save format)
    python bench/bnb.py --instances RUN/problems --min-groups 1 --per-set 40   # a run's grouped problems
    python bench/bnb.py --instances out/bnb-dense --grid 20x5,30x9   # dumped and generated, one run

Prints Markdown tables, per problem set and over all of them (median / p90 time, shifted geometric
mean of times (shift 10 ms) and its ratio to the best solver, median / p90 nodes, correct rate =
objective within 1e-6 relative of the best known, and bnb's speed-up over each reference by median
and by shifted geometric mean), writes them to ``OUT/bnb-<tag>-<date>.md`` with the date, machine,
versions and command, and the per-instance records to the ``.json`` next to it. Every solver runs
on one thread, in an order that rotates from one instance to the next, after one untimed solve
of the first instance by each (first-call costs: imports, licence checks; ``--no-warmup`` times
it cold). With ``--repeat K`` every solver solves every instance K times, each time on fresh
objects (a new model for the references, a copy of the problem for bnb), back to back, and the
solve of median time is kept (bnb's factorisations of P are cached by its bytes, in every mode:
a planner's problems share one P, and so do the problems of one dumped scene). The garbage
collector is paused during every timed solve (as `timeit` does), for every solver. Times are the
solvers' own solve calls (model building excluded for SCIP, Gurobi and DAQP; everything included
for bnb). MIQP solvers' objectives are re-solved as a QP at the sides they chose, so their
tolerances do not count against them. A solve that is not correct counts as ``--time-limit`` in
the time statistics.

Problem sets: each folder holding ``.npz`` files under ``--instances`` is one set (named by its path
relative to DIR), the generated instances another ("mpc"). Replayed problems recorded by
`bnb.record` come with the planner's warm sides and branching priorities: "bnb+warm" solves them
with those (no node or time limit beyond ``--time-limit``); on generated instances it uses the
previous step's sides shifted, as the planner does.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import datetime  # noqa: E402
import gc  # noqa: E402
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
from bench._machine import cpu_name  # noqa: E402

SHIFT = 0.010  # s, shift of the geometric mean
REL = 1e-6


def shifted_sides(sides: np.ndarray, n_neighbours: int, N: int) -> np.ndarray:
    """The planner's warm start: the previous step's sides moved one step earlier, last repeated."""
    s = sides.reshape(n_neighbours, N)
    return np.concatenate([s[:, 1:], s[:, -1:]], axis=1).ravel()


def _problem_files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*.npz") if not p.name.endswith(".options.npz"))


def instances(args):
    """Yield (set, name, problem, structure, options) for every instance of the run."""
    if args.instances:
        root = Path(args.instances)
        files = _problem_files(root)
        if not files:
            raise SystemExit(f"--instances {root}: no .npz problem files there")
        if args.min_groups:  # e.g. a run's `--dump-problems`: most agent-steps have no group
            files = [f for f in files if bnb.DisjunctiveQP.load(f).n_groups >= args.min_groups]
        by_set: dict[str, list[Path]] = {}
        for path in files:
            rel = path.parent.relative_to(root)  # Path(".") for the files of DIR itself
            by_set.setdefault(root.name if rel == Path(".") else str(rel), []).append(path)
        for name, paths in by_set.items():
            if args.per_set and len(paths) > args.per_set:
                pick = np.unique(np.linspace(0, len(paths) - 1, args.per_set).round().astype(int))
                paths = [paths[i] for i in pick]
            for path in paths:
                opts = bnb.load_options(path)
                yield name, f"{name}/{path.stem}", bnb.DisjunctiveQP.load(path), None, opts
        if not args.grid:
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
            yield "mpc", f"mpc-N{N}-nb{nn}-s{seed}", prob, (nn, N), {}


def _record(sol, **extra) -> dict:
    return dict(
        time=sol.time,
        objective=sol.objective,
        nodes=sol.nodes,
        status=sol.status.name.lower(),
        qp_time=sol.stats.qp_time,
        **extra,
    )


def _fresh(prob: bnb.DisjunctiveQP) -> bnb.DisjunctiveQP:
    """A copy of ``prob`` with new vectors and rows (no cache keyed on those objects applies).
    P is the one checked matrix that bnb keeps per distinct P (`bnb.factors`, by its bytes), as
    for any problem with the same P; the read-only group index arrays are shared."""
    return bnb.DisjunctiveQP(
        *(np.array(a) for a in (prob.P, prob.q, prob.A, prob.l, prob.u)),
        prob.groups,
        np.array(prob.lb),
        np.array(prob.ub),
        prob.const,
    )


def _timed(run) -> dict:
    """``run()`` with the garbage collector paused (as `timeit` does; not collected before: a
    collection just before a sub-millisecond solve leaves the caches cold and doubled bnb's time
    on small problems)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        return run()
    finally:
        if enabled:
            gc.enable()


def _median_of(run, repeat: int) -> dict:
    """The record of median time of ``repeat`` calls of ``run`` (each `_timed`), with all the
    times in ``times``; a skipped solver's record as it is."""
    recs = [_timed(run) for _ in range(repeat)]
    if "time" not in recs[0] or repeat == 1:
        return recs[0]
    order = sorted(range(repeat), key=lambda i: recs[i]["time"])
    rec = dict(recs[order[repeat // 2]])
    rec["times"] = [r["time"] for r in recs]
    return rec


def run_bnb(name, prob, structure, options, args) -> dict:
    """bnb alone ("bnb") and with the planner's warm sides ("bnb+warm"), see module docstring;
    the median of ``args.repeat`` solves of fresh copies of ``prob``."""
    copy = (lambda: prob) if args.repeat == 1 else (lambda: _fresh(prob))
    return _median_of(lambda: _run_bnb(name, copy(), structure, options, args), args.repeat)


def _run_bnb(name, prob, structure, options, args) -> dict:
    if name == "bnb":
        return _record(bnb.solve(prob, time_limit=args.time_limit))
    warm, priorities = options.get("warm_sides"), options.get("priorities")
    if warm is None and structure is not None:
        first = bnb.solve(prob, time_limit=args.time_limit)
        if first.sides is not None and structure[0] * structure[1] == prob.n_groups:
            warm = shifted_sides(first.sides, *structure)
    if warm is None:
        return dict(skipped="no warm sides (not recorded, or no plan to shift)")
    ws = bnb.solve(prob, warm_sides=warm, priorities=priorities, time_limit=args.time_limit)
    return _record(ws, warm_optimal=ws.stats.warm_sides_optimal)


def run_reference(name, fn, prob, args):
    """A reference solver's record: the median of ``args.repeat`` solves, each of a new model."""
    n_bin = prob.group_rows.size
    if name == "daqp" and n_bin > args.daqp_max_binaries:
        return dict(skipped=f"{n_bin} binaries > --daqp-max-binaries (DAQP has no time limit)")
    return _median_of(lambda: _run_reference(name, fn, prob, args), args.repeat)


def _run_reference(name, fn, prob, args):
    try:
        ref = fn(prob) if name == "daqp" else fn(prob, time_limit=args.time_limit)
    except Exception as exc:  # licence refusals (Gurobi), missing packages
        return dict(skipped=f"{type(exc).__name__}: {str(exc).splitlines()[0][:80]}")
    return dict(time=ref.seconds, objective=ref.objective, nodes=ref.nodes, status=ref.status)


def _stats(rows: dict, best: dict, solver: str, time_limit: float) -> dict:
    times, nodes, correct, ran, skipped = [], [], 0, 0, 0
    for inst, res in rows.items():
        r = res.get(solver)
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
        return dict(ran=0, skipped=skipped)
    t = np.array(times)
    return dict(
        ran=ran,
        skipped=skipped,
        correct=correct / ran,
        median_ms=float(np.median(t) * 1e3),
        p90_ms=float(np.percentile(t, 90) * 1e3),
        sgm_ms=float((np.exp(np.mean(np.log(t + SHIFT))) - SHIFT) * 1e3),
        nodes=float(np.median(nodes)) if nodes else None,
        nodes_p90=float(np.percentile(nodes, 90)) if nodes else None,
    )


def summarise(rows, solvers, time_limit, sets=None):
    """Per solver: counts, correct rate, time statistics and nodes over `rows` ({instance: {solver:
    record}}). With `sets` ({instance: set name}) a dict {set: table} plus "all"."""
    if sets is not None:
        out = {}
        for name in dict.fromkeys(sets.values()):
            out[name] = summarise({k: v for k, v in rows.items() if sets[k] == name}, solvers, time_limit)
        out["all"] = summarise(rows, solvers, time_limit)
        return out
    best = {}
    for inst, res in rows.items():
        objs = [
            r["objective"]
            for r in res.values()
            if "objective" in r and r["objective"] is not None and math.isfinite(r["objective"])
        ]
        infeasible = any(r.get("status") == "infeasible" for r in res.values())
        best[inst] = min(objs) if objs else (math.inf if infeasible else math.nan)
    table = {s: _stats(rows, best, s, time_limit) for s in solvers}
    finite = [v["sgm_ms"] for v in table.values() if "sgm_ms" in v]
    for v in table.values():
        if "sgm_ms" in v:
            v["sgm_ratio"] = v["sgm_ms"] / min(finite)
    return table


def speedups(rows, sets, set_name, ref: str, time_limit: float, ours: str = "bnb") -> dict | None:
    """bnb's speed-up over `ref` on the instances of `set_name` ("all": every set) where both ran."""
    common = {
        k: v
        for k, v in rows.items()
        if (set_name == "all" or sets[k] == set_name)
        and "time" in v.get(ours, {})
        and "time" in v.get(ref, {})
    }
    if not common:
        return None
    table = summarise(common, [ours, ref], time_limit)
    a, b = table[ours], table[ref]
    return dict(
        instances=len(common),
        median=b["median_ms"] / a["median_ms"],
        sgm=b["sgm_ms"] / a["sgm_ms"],
        correct=(a["correct"], b["correct"]),
    )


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
    cpu = cpu_name()
    return dict(
        date=datetime.datetime.now().isoformat(timespec="seconds"),
        commit=commit,
        cpu=cpu,
        python=platform.python_version(),
        bnb=bnb.__version__,
        proxsuite=version("proxsuite"),
        numpy=version("numpy"),
        scipy=version("scipy"),
        cores=len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        pyscipopt=version("PySCIPOpt"),
        gurobipy=version("gurobipy"),
        daqp=version("daqp"),
    )


def markdown(head, tables, rows, sets, n_inst, command, time_limit, repeat: int = 1) -> str:
    lines = [
        f"# bnb against MIQP solvers — {head['date']}",
        "",
        f"Machine: {head['cpu']} ({head['cores']} cores, shared), one thread per solver; commit "
        f"{head['commit']}.",
        f"Versions: bnb {head['bnb']}, proxsuite {head['proxsuite']}, PySCIPOpt {head['pyscipopt']}, "
        f"gurobipy {head['gurobipy']}, daqp {head['daqp']}, numpy {head['numpy']}, scipy "
        f"{head['scipy']}, Python {head['python']}.",
        f"Command: `{command}`",
        *([f"Each time is the median of {repeat} solves of fresh objects."] if repeat > 1 else []),
        "",
        f"{n_inst} instances; time limit {time_limit:g} s per solve (a solve that is not correct "
        f"counts as {time_limit:g} s); shifted geometric mean with shift {SHIFT * 1e3:.0f} ms.",
    ]
    for set_name, table in tables.items():
        n = sum(1 for k in rows if set_name == "all" or sets[k] == set_name)
        lines += [
            "",
            f"## {set_name} ({n} instances)",
            "",
            "| solver | ran | skipped | correct | median [ms] | p90 [ms] | shifted GM [ms] | ratio | "
            "nodes median / p90 |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for s, v in table.items():
            if not v.get("ran"):
                lines.append(f"| {s} | 0 | {v['skipped']} | – | – | – | – | – | – |")
                continue
            nodes = "–" if v["nodes"] is None else f"{v['nodes']:.0f} / {v['nodes_p90']:.0f}"
            lines.append(
                f"| {s} | {v['ran']} | {v['skipped']} | {100 * v['correct']:.0f} % | "
                f"{v['median_ms']:.1f} | {v['p90_ms']:.1f} | {v['sgm_ms']:.1f} | "
                f"{v['sgm_ratio']:.2f} | {nodes} |"
            )
        for ref in ("gurobi", "scip"):
            sp = speedups(rows, sets, set_name, ref, time_limit)
            if sp is not None:
                lines.append(
                    f"\nbnb vs {ref} on the {sp['instances']} instances both ran: {sp['median']:.1f}× "
                    f"faster by median, {sp['sgm']:.1f}× by shifted geometric mean (correct "
                    f"{100 * sp['correct'][0]:.0f} % vs {100 * sp['correct'][1]:.0f} %)."
                )
    skipped = {}
    for inst, res in rows.items():
        for s, r in res.items():
            if "skipped" in r:
                skipped.setdefault(s, {}).setdefault(r["skipped"], []).append(inst)
    if skipped:
        lines += ["", "## Skipped", ""]
        for s, why in skipped.items():
            for reason, insts in why.items():
                shown = ", ".join(insts[:8]) + (f", … ({len(insts)} in all)" if len(insts) > 8 else "")
                lines.append(f"- {s}: {reason}: {shown}")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", action="store_true", help="a few instances, for CI (< 60 s)")
    ap.add_argument("--instances", help="replay DIR/**/*.npz; each folder is one problem set")
    ap.add_argument("--per-set", type=int, default=None, help="at most this many files per set (spread)")
    ap.add_argument(
        "--min-groups", type=int, default=0, help="replay only problems with at least this many groups"
    )
    ap.add_argument("--seeds", type=int, default=3, help="seeds per (N, neighbours) cell")
    ap.add_argument("--grid", help="cells NxNEIGHBOURS, e.g. 20x3,20x5 (adds to --instances)")
    ap.add_argument("--solvers", default="bnb,bnb+warm,scip,gurobi,daqp")
    ap.add_argument("--time-limit", type=float, default=None, help="seconds per solve")
    ap.add_argument(
        "--daqp-max-binaries",
        type=int,
        default=None,
        help="skip DAQP above this many binaries (default 120 small, 200 full)",
    )
    ap.add_argument(
        "--no-warmup",
        dest="warmup",
        action="store_false",
        help="time the first instance cold (default: every solver solves it once, untimed, first)",
    )
    ap.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="solves per solver and instance, each of fresh objects; the median time is kept",
    )
    ap.add_argument("--out", default=str(_HERE / "results" / "bnb"))
    argv = sys.argv[1:] if argv is None else list(argv)
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    if args.time_limit is None:
        args.time_limit = 5.0 if args.small else 120.0
    if args.daqp_max_binaries is None:
        args.daqp_max_binaries = 120 if args.small else 200
    wanted = args.solvers.split(",")
    refs = {"scip": scip_big_m, "gurobi": gurobi_big_m, "daqp": daqp_big_m}
    rows, sets = {}, {}
    for i, (set_name, name, prob, structure, options) in enumerate(instances(args)):
        if i == 0 and args.warmup:  # first-call costs (imports, licence check, caches), untimed
            twin = _fresh(prob)  # a copy: the timed solve finds nothing of this one cached
            for s in wanted:
                if s in ("bnb", "bnb+warm"):
                    run_bnb(s, twin, structure, options, args)
                elif s in refs:
                    run_reference(s, refs[s], prob, args)
        order = wanted[i % len(wanted) :] + wanted[: i % len(wanted)]  # rotate: spread the noise
        res = {}
        for s in order:
            if s in ("bnb", "bnb+warm"):
                res[s] = run_bnb(s, prob, structure, options, args)
            elif s in refs:
                res[s] = run_reference(s, refs[s], prob, args)
        rows[name], sets[name] = {s: res[s] for s in wanted if s in res}, set_name
        print(
            f"{name}: n={prob.n} groups={prob.n_groups} sides={prob.group_rows.size} "
            + ", ".join(
                f"{s} {r['time'] * 1e3:.1f} ms ({r.get('nodes')} nodes)" if "time" in r else f"{s} skipped"
                for s, r in rows[name].items()
            ),
            file=sys.stderr,
            flush=True,
        )
    solvers = [s for s in wanted if any(s in r for r in rows.values())]
    head = header()
    tables = summarise(rows, solvers, args.time_limit, sets)
    command = " ".join(["python bench/bnb.py", *argv])
    md = markdown(head, tables, rows, sets, len(rows), command, args.time_limit, args.repeat)
    print(md)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tag = "small" if args.small else ("replay" if args.instances else "full")
    stem = f"bnb-{tag}-{head['date'].replace(':', '')}"
    (out / f"{stem}.md").write_text(md)
    record = dict(header=head, command=command, tables=tables, sets=sets, instances=rows)
    (out / f"{stem}.json").write_text(json.dumps(record, indent=1, default=float))
    print(f"\nwrote {out / stem}.md and .json", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
