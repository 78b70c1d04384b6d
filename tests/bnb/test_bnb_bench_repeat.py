"""`bench/bnb.py --repeat`: every solver's time is the median of repeated solves of fresh copies."""

import importlib.util
import json
from pathlib import Path

import numpy as np

_ROOT = Path(__file__).resolve().parents[2]


def _bench():
    spec = importlib.util.spec_from_file_location("bench_bnb", _ROOT / "bench" / "bnb.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_repeat_keeps_the_solve_of_median_time(tmp_path):
    bench = _bench()
    dumps = _ROOT / "tests" / "bnb" / "data" / "dense"
    argv = ["--instances", str(dumps), "--per-set", "2", "--solvers", "bnb", "--repeat", "3"]
    assert bench.main([*argv, "--time-limit", "30", "--out", str(tmp_path)]) == 0
    (record,) = tmp_path.glob("*.json")
    rows = json.loads(record.read_text())["instances"]
    assert len(rows) == 2
    for res in rows.values():
        rec = res["bnb"]
        assert len(rec["times"]) == 3
        assert rec["time"] == sorted(rec["times"])[1]
        assert rec["status"] == "optimal"
    (table,) = tmp_path.glob("*.md")
    assert "median of 3 solves of fresh objects" in table.read_text()


def test_a_fresh_copy_shares_no_vector_and_solves_the_same():
    """Only P is shared: bnb keeps one checked P per distinct matrix (`bnb.factors`), as for any
    problem with those values."""
    import bnb

    bench = _bench()
    prob = bnb.DisjunctiveQP.load(_ROOT / "tests" / "bnb" / "data" / "dense" / "blocks_swap-000000.npz")
    copy = bench._fresh(prob)
    assert np.array_equal(prob.P, copy.P)
    for name in ("q", "A", "l", "u", "lb", "ub"):
        a, b = getattr(prob, name), getattr(copy, name)
        assert not np.shares_memory(a, b) and np.array_equal(a, b)
    one, two = bnb.solve(prob), bnb.solve(copy)
    assert one.objective == two.objective and np.array_equal(one.x, two.x)


def test_min_groups_replays_only_the_problems_with_groups(tmp_path):
    import shutil

    import bnb

    bench = _bench()
    src = _ROOT / "tests" / "bnb" / "data" / "dense" / "blocks_swap-000000.npz"
    runs = tmp_path / "run" / "problems"
    runs.mkdir(parents=True)
    shutil.copy(src, runs / "t00000_a000.npz")
    grouped = bnb.DisjunctiveQP.load(src)
    open_space = bnb.DisjunctiveQP(grouped.P, grouped.q, np.zeros((0, grouped.n)), [], [], [])
    open_space.save(runs / "t00000_a001.npz")
    out = tmp_path / "out"
    argv = ["--instances", str(runs), "--min-groups", "1", "--solvers", "bnb"]
    assert bench.main([*argv, "--time-limit", "30", "--out", str(out)]) == 0
    (record,) = out.glob("*.json")
    data = json.loads(record.read_text())
    # the files of DIR itself are the set named after DIR
    assert list(data["instances"]) == ["problems/t00000_a000"]
    assert data["sets"] == {"problems/t00000_a000": "problems"}
