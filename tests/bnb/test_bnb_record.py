"""`bnb.record` and ``BNB_DUMP_DIR``: the problems given to `bnb.solve` are saved with their
options, and replaying a saved file gives the same optimum."""

import numpy as np
import pytest
from bnb_instances import mpc_instance

import bnb
from bnb import recording


def _problem_files(folder):
    return sorted(p for p in folder.glob("*.npz") if not p.name.endswith(".options.npz"))


def test_record_saves_problems_and_options_and_replays(tmp_path):
    probs = [mpc_instance(6, 2, seed=s) for s in range(3)]
    warm = np.zeros(probs[0].n_groups, np.int64)
    prio = np.arange(probs[0].n_groups, dtype=np.int64)
    with bnb.record(tmp_path / "dump") as rec:
        first = bnb.solve(probs[0], warm_sides=warm, priorities=prio, node_limit=777, time_limit=3.0)
        others = [bnb.solve(p) for p in probs[1:]]
    assert rec.saved == 3 and rec.seen == 3
    bnb.solve(probs[0])  # outside the block: not recorded
    files = _problem_files(tmp_path / "dump")
    assert [f.name for f in files] == ["000000.npz", "000001.npz", "000002.npz"]
    opts = bnb.load_options(files[0])
    np.testing.assert_array_equal(opts["warm_sides"], warm)
    np.testing.assert_array_equal(opts["priorities"], prio)
    assert opts["node_limit"] == 777 and opts["time_limit"] == 3.0
    assert opts["first_feasible"] is False and opts["incumbent_node_limit"] is None
    assert "warm_sides" not in bnb.load_options(files[1])
    for path, sol in zip(files, [first, *others], strict=True):
        again = bnb.solve(bnb.DisjunctiveQP.load(path), **bnb.load_options(path))
        assert again.objective == pytest.approx(sol.objective, rel=1e-9)
    # a second recording into the same folder continues the numbering
    with bnb.record(tmp_path / "dump"):
        bnb.solve(probs[1])
    assert _problem_files(tmp_path / "dump")[-1].name == "000003.npz"


def test_cap_stride_and_spread(tmp_path):
    prob = mpc_instance(4, 1, seed=0)
    with bnb.record(tmp_path / "cap", max_problems=2) as rec:
        for _ in range(5):
            bnb.solve(prob)
    assert rec.saved == 2 and len(_problem_files(tmp_path / "cap")) == 2
    with bnb.record(tmp_path / "every", every=3) as rec:
        for _ in range(7):
            bnb.solve(prob)
    assert rec.saved == 3  # calls 1, 4, 7
    with bnb.record(tmp_path / "spread", max_problems=4, spread=True) as rec:
        for _ in range(16):
            bnb.solve(prob)
    names = [int(p.stem) for p in _problem_files(tmp_path / "spread")]
    assert 2 <= len(names) <= 4
    assert names == rec.kept
    # evenly spread: the kept files come from calls 0, k, 2k, ... (k doubles at each thinning)
    assert rec.every >= 4 and len(set(np.diff(names))) == 1


def test_environment_variable(tmp_path, monkeypatch):
    monkeypatch.setattr(recording, "_env_recorder", None)
    monkeypatch.setenv(recording.ENV_DIR, str(tmp_path / "env"))
    monkeypatch.setenv(recording.ENV_MAX, "1")
    prob = mpc_instance(4, 1, seed=1)
    bnb.solve(prob)
    bnb.solve(prob)
    assert len(_problem_files(tmp_path / "env")) == 1


def test_bad_arguments(tmp_path):
    with pytest.raises(bnb.BnBError, match="every"):
        with bnb.record(tmp_path, every=0):
            pass
    with pytest.raises(bnb.BnBError, match="max_problems"):
        with bnb.record(tmp_path, max_problems=-1):
            pass
