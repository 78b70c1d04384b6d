"""Benchmark: the time per branch-and-bound node on dumped problems, this tree against another revision.

    python bench/nodes.py --dumps /tmp/dumps                      # this checkout alone
    python bench/nodes.py --dumps /tmp/dumps --compare main       # against main, interleaved
    python bench/nodes.py --small --dumps tests/bnb/data/dense    # CI smoke run (a few problems)

Replays every ``DIR/**/NNNNNN.npz`` recorded by `bnb.record` (the planner's problems) with the
planner's warm sides and branching priorities but generous limits (``--time-limit``,
``--node-limit``; no incumbent node limit, not first-feasible), so every run goes to the optimum
(or to the limit) and the two revisions do the same search: the comparison is of the work per
node and of the total time to the optimum, not of how far each gets in a budget.

``--compare REV`` extracts ``bnb/`` at REV (``git archive``) into a temporary folder and imports
it as a second package (``bnb_base``; the package uses relative imports only), so both revisions
run in the same process, alternating per problem (which goes first alternates too): on a shared,
noisy machine the ratio of their times is then far steadier than two separate runs.

Per revision it reports: problems, nodes, ProxQP solves (`Solution.qp_solves`), nodes settled by
the active set without ProxQP (`Tree.node_polishes`), HiGHS LP checks, time per node (total time
÷ total nodes), median / p90 / total time of a problem, and, with ``--compare``, new ÷ baseline of
each and whether statuses and objectives (1e-6 relative) agree on every problem; then the same
table over the problems both revisions finished (a revision that hits the time limit on a problem
the other solves does a different amount of work there). Prints a Markdown
table with date, CPU and commits; ``--out FILE`` also writes it there.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import datetime  # noqa: E402
import functools  # noqa: E402
import importlib  # noqa: E402
import importlib.util  # noqa: E402
import io  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tarfile  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

_HERE = Path(__file__).resolve().parent
_ROOT = _HERE.parent
# bench/bnb.py sits next to this file: never let it shadow the package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_ROOT))

import numpy as np  # noqa: E402

import bnb  # noqa: E402
from bench._machine import cpu_name  # noqa: E402

REL = 1e-6
_FINISHED = ("OPTIMAL", "INFEASIBLE", "UNBOUNDED")


def _git(*args: str) -> str:
    return subprocess.run(
        ["git", *args], cwd=_ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()


def load_revision(rev: str, into: Path):
    """The package ``bnb/`` at git revision `rev`, imported as ``bnb_base`` from a copy in `into`."""
    data = subprocess.run(["git", "archive", rev, "bnb"], cwd=_ROOT, capture_output=True, check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(into, filter="data")
    spec = importlib.util.spec_from_file_location(
        "bnb_base", into / "bnb" / "__init__.py", submodule_search_locations=[str(into / "bnb")]
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules["bnb_base"] = module
    spec.loader.exec_module(module)
    return module


def _count_settled(package) -> dict:
    """Wrap the package's `Tree.solution` so the last solve's active-set count can be read."""
    tree_mod = importlib.import_module(package.__name__ + ".tree")
    seen = {"settled": 0}
    original = tree_mod.Tree.solution

    @functools.wraps(original)  # keeps the method's name and docstring (tests read them)
    def solution(self, *args, **kwargs):
        seen["settled"] = self.node_polishes
        return original(self, *args, **kwargs)

    tree_mod.Tree.solution = solution
    return seen


def problem_files(root: Path, small: bool) -> list[Path]:
    files = sorted(p for p in root.rglob("*.npz") if not p.name.endswith(".options.npz"))
    if not files:
        raise SystemExit(f"--dumps {root}: no .npz problem files there")
    return files[:6] if small else files


def run_one(package, seen, path: Path, args) -> dict:
    prob = package.DisjunctiveQP.load(path)
    opts = package.load_options(path)
    sol = package.solve(
        prob,
        warm_sides=opts.get("warm_sides"),
        priorities=opts.get("priorities"),
        time_limit=args.time_limit,
        node_limit=args.node_limit,
    )
    return dict(
        time=sol.time,
        nodes=sol.nodes,
        qp=sol.qp_solves,
        settled=seen["settled"],
        lp=sol.stats.lp_checks,
        status=sol.status.name,
        objective=sol.objective,
    )


def summary(rows: list[dict]) -> dict:
    times = np.array([r["time"] for r in rows])
    nodes = sum(r["nodes"] for r in rows)
    return dict(
        problems=len(rows),
        nodes=nodes,
        qp=sum(r["qp"] for r in rows),
        settled=sum(r["settled"] for r in rows),
        lp=sum(r["lp"] for r in rows),
        per_node=1e3 * times.sum() / max(nodes, 1),
        median=1e3 * float(np.median(times)),
        p90=1e3 * float(np.percentile(times, 90)),
        total=float(times.sum()),
    )


_COLUMNS = (
    ("problems", "problems", "{:d}"),
    ("nodes", "nodes", "{:d}"),
    ("qp", "ProxQP solves", "{:d}"),
    ("settled", "settled by active set", "{:d}"),
    ("lp", "LP checks", "{:d}"),
    ("per_node", "ms / node", "{:.3f}"),
    ("median", "median [ms]", "{:.1f}"),
    ("p90", "p90 [ms]", "{:.1f}"),
    ("total", "total [s]", "{:.2f}"),
)


def table(results: dict[str, dict]) -> str:
    lines = [
        "| revision | " + " | ".join(c[1] for c in _COLUMNS) + " |",
        "|---|" + "---|" * len(_COLUMNS),
    ]
    for name, s in results.items():
        lines.append(f"| {name} | " + " | ".join(fmt.format(s[key]) for key, _, fmt in _COLUMNS) + " |")
    if len(results) == 2:
        new, base = results.values()
        ratio = [
            f"{new[key] / base[key]:.2f}" if base[key] else "—" for key, _, _ in _COLUMNS if key != "problems"
        ]
        lines.append("| new ÷ baseline | — | " + " | ".join(ratio) + " |")
    return "\n".join(lines)


def per_set(rows: dict[str, list[dict]], names: list[str], keep: list[int]) -> str:
    """Per problem set (first folder of a name), over the problems in `keep`: new against baseline."""
    sets = sorted({names[i].split("/")[0] if "/" in names[i] else "." for i in keep})
    lines = [
        "| set | problems | nodes (new / baseline) | ms / node (new / baseline) | ratio "
        "| total [s] (new / baseline) |",
        "|---|---|---|---|---|---|",
    ]
    for name in sets:
        idx = [i for i in keep if (names[i].split("/")[0] if "/" in names[i] else ".") == name]
        a = summary([rows["new"][i] for i in idx])
        b = summary([rows["baseline"][i] for i in idx])
        lines.append(
            f"| {name} | {len(idx)} | {a['nodes']} / {b['nodes']} "
            f"| {a['per_node']:.3f} / {b['per_node']:.3f} | {a['per_node'] / b['per_node']:.2f} "
            f"| {a['total']:.2f} / {b['total']:.2f} |"
        )
    return "\n".join(lines)


def agreement(new: list[dict], base: list[dict], names: list[str]) -> list[str]:
    """Problems whose statuses differ or whose objectives differ by more than REL (relative)."""
    out = []
    for name, a, b in zip(names, new, base, strict=True):
        oa, ob = a["objective"], b["objective"]
        same = (math.isinf(oa) and math.isinf(ob)) or abs(oa - ob) <= REL * max(1.0, abs(ob))
        if a["status"] != b["status"] or not same:
            out.append(f"{name}: {a['status']} {oa:.10g} vs {b['status']} {ob:.10g}")
    return out


def header(base_rev: str | None) -> str:
    cpu = cpu_name()
    dirty = " (uncommitted changes)" if _git("status", "--porcelain", "bnb") else ""
    text = f"{datetime.date.today().isoformat()}, {cpu}, {os.cpu_count()} cores, one BLAS thread. "
    text += f"new: this tree at {_git('rev-parse', '--short', 'HEAD')}{dirty}"
    if base_rev:
        text += f"; baseline: `bnb/` at {base_rev} ({_git('rev-parse', '--short', base_rev)})"
    return text + "."


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--dumps", type=Path, required=True, help="folder of recorded problems (searched recursively)"
    )
    ap.add_argument("--compare", metavar="REV", help="git revision whose bnb/ is the baseline")
    ap.add_argument("--time-limit", type=float, default=5.0, help="seconds per solve (default 5)")
    ap.add_argument("--node-limit", type=int, default=20_000, help="nodes per solve (default 20000)")
    ap.add_argument("--small", action="store_true", help="the first 6 problems only (CI smoke run)")
    ap.add_argument("--out", type=Path, help="also write the Markdown report to this file")
    args = ap.parse_args(argv)
    files = problem_files(args.dumps, args.small)
    names = [str(p.relative_to(args.dumps).with_suffix("")) for p in files]
    with tempfile.TemporaryDirectory() as tmp:
        packages = {"new": bnb}
        if args.compare:
            packages["baseline"] = load_revision(args.compare, Path(tmp))
        seen = {name: _count_settled(pkg) for name, pkg in packages.items()}
        rows: dict[str, list[dict]] = {name: [] for name in packages}
        order = list(packages)
        for i, path in enumerate(files):
            for name in order if i % 2 == 0 else order[::-1]:
                rows[name].append(run_one(packages[name], seen[name], path, args))
    results = {name: summary(r) for name, r in rows.items()}
    both = [i for i in range(len(files)) if all(rows[name][i]["status"] in _FINISHED for name in rows)]
    report = [
        f"# bnb time per node: {args.dumps} ({len(files)} problems)",
        "",
        header(args.compare),
        f"`bnb.solve(prob, warm_sides, priorities, time_limit={args.time_limit:g}, "
        f"node_limit={args.node_limit})` per recorded problem"
        + (", revisions alternating." if args.compare else "."),
        "",
        table(results),
    ]
    if args.compare:
        report += [
            "",
            f"The {len(both)} problems both revisions finished (optimal or infeasible, no limit hit): "
            "the same searches, so nodes should match and times compare directly.",
            "",
            table({name: summary([r[i] for i in both]) for name, r in rows.items()}),
            "",
            per_set(rows, names, both),
        ]
    if args.compare:
        bad = agreement(rows["new"], rows["baseline"], names)
        report += [
            "",
            f"Statuses and objectives (1e-6 relative) agree on {len(files) - len(bad)}/{len(files)}.",
        ]
        report += [f"- differs: {b}" for b in bad]
    text = "\n".join(report) + "\n"
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
