"""Honest reporting: the applied inputs are finite, the run file is written whole, and a step the
time budget cut short is counted as such, braking included."""

import dataclasses
import os
import types

import numpy as np
import pytest

import jvo
from jvo import study


class _NaNPlanner:
    """A planner whose agent 1 returns a NaN input at control step 2."""

    name = "nan"

    def __init__(self, n: int):
        self.params, self.n, self.t = jvo.Params(horizon=3), n, 0

    def reset(self):
        self.t = 0

    def plan_all(self, states):
        stats = types.SimpleNamespace(
            time=0.0, max_slack=0.0, first_slack=0.0, nodes=0, qp_solves=0, overlaps=0, soft=False
        )
        plans = []
        for i in range(self.n):
            u = np.zeros((3, 2))
            if self.t == 2 and i == 1:
                u[0, 1] = np.nan
            plans.append(
                types.SimpleNamespace(u=u, x=np.zeros((3, 4)), objective=0.0, status="optimal", stats=stats)
            )
        self.t += 1
        return plans


def test_a_non_finite_input_stops_the_loop_naming_agent_and_step():
    scen = jvo.scenarios.antipodal_circle(3, 2.0, 0.2)
    with pytest.raises(jvo.SimulationError, match=r"agent 1's input at control step 2 is not finite"):
        jvo.simulate(scen, _NaNPlanner(3), steps=5)


def test_simulate_refuses_bad_steps_and_oversized_runs(monkeypatch):
    scen = jvo.scenarios.antipodal_circle(2, 2.0, 0.2)
    for steps in (0, 2.5, True, "3"):
        with pytest.raises(jvo.ParamsError, match="steps must be an integer >= 1"):
            jvo.simulate(scen, _NaNPlanner(2), steps=steps)
    monkeypatch.setenv("JVO_MEMORY_LIMIT_GB", "1e-6")
    with pytest.raises(jvo.ResourceError, match="2 agents with horizon N = 3 and 10 control steps"):
        jvo.simulate(scen, _NaNPlanner(2), steps=10)


def test_run_save_uses_its_own_fsynced_temporary_file(tmp_path, monkeypatch):
    from .helpers import make_run

    path = tmp_path / "run.npz"
    other = tmp_path / "run.npz.tmp.npz"  # another writer's file under the old fixed name
    other.write_bytes(b"someone else's half-written file")
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(fd), real_fsync(fd)))
    run = make_run(np.zeros((4, 2, 2)) + np.arange(2)[None, :, None])
    run.save(path)
    assert synced, "the run file was not fsynced before its rename"
    assert other.read_bytes() == b"someone else's half-written file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz", "run.npz.tmp.npz"]
    np.testing.assert_array_equal(jvo.Run.load(path).states, run.states)


def test_run_load_reports_unreadable_files(tmp_path):
    for content in (b"", b"\x00" * 64, b"PK\x03\x04 truncated"):
        (tmp_path / "run.npz").write_bytes(content)
        with pytest.raises(jvo.DataFileError, match="run.npz"):
            jvo.Run.load(tmp_path / "run.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))  # an npz, but not a run
    with pytest.raises(jvo.DataFileError, match="not a readable run file"):
        jvo.Run.load(tmp_path / "other.npz")
    with pytest.raises(jvo.DataFileError, match="no such run file"):
        jvo.Run.load(tmp_path / "missing.npz")


def _head_on(tmp_path):
    scen = jvo.Scenario(
        starts=[[-0.45, 0.0], [0.45, 0.0]],
        goals=[[1.0, 0.0], [-1.0, 0.0]],
        radii=[0.2, 0.2],
        name="head_on",
        duration=0.2,
    )
    return scen, jvo.scenarios.save(scen, tmp_path / "head_on.toml")


def test_a_time_limited_braking_step_keeps_its_cause_and_is_counted(tmp_path):
    # A time budget no B&B node fits in: at the first step the unconstrained optimum collides, so
    # no hard plan exists when the budget ends and the fallback brakes.
    scen, path = _head_on(tmp_path)
    params = jvo.Params(horizon=6, solver=jvo.SolverOptions(time_budget=1e-9))
    plans = jvo.Planner(params, scen).plan_all(scen.initial_states)
    for plan in plans:
        assert plan.status == "fallback:limit"
        assert plan.stats.soft and plan.stats.ending is jvo.planner.Ending.LIMIT
        assert plan.stats.fallback.budget_out
    spec = study.StudySpec(
        scenarios=(str(path),),
        noise=(1.0,),
        runs=1,
        steps=4,
        batch_size=1,
        fixed=(("horizon", 6), ("solver.time_budget", 1e-9)),
    )
    result = study.run_study(spec, tmp_path / "study", progress=False, trajectories=True)
    [row] = result.table.to_pylist()
    [traj] = sorted((tmp_path / "study" / "trajectories").rglob("*.npz"))
    status = jvo.Run.load(traj).status
    assert (status[0] == "fallback:limit").all()  # the braking step
    assert set(status.ravel()) <= {"fallback:limit", "budget", "shifted"}
    assert row["time_limited_steps"] == status.size == 8


def test_run_load_refuses_inconsistent_arrays(tmp_path):
    from .helpers import make_run

    run = make_run(np.zeros((4, 2, 2)) + np.arange(2)[None, :, None])
    bad = dataclasses.replace(run, inputs=run.inputs[:, :1])
    bad.save(tmp_path / "run.npz")
    with pytest.raises(jvo.DataFileError, match=r"run.npz: inputs must have shape \(3, 2, ...\)"):
        jvo.Run.load(tmp_path / "run.npz")
