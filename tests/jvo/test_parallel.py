"""`jvo.parallel`: agents solved on worker processes give bitwise the serial results."""

import pickle

import numpy as np
import pytest

import jvo
from jvo.parallel import SolvePool
from jvo.simulate import simulate_batch

from .test_simulate import assert_same_run

# No wall clock decides a solve: node limits are the only limits (the bitwise regime).
DETERMINISTIC = jvo.Params(horizon=8, solver=jvo.SolverOptions(time_budget=60.0, time_limit=30.0))


@pytest.fixture(scope="module")
def pool():
    with SolvePool(2) as p:
        yield p
    assert p.closed


def _scene():
    return jvo.scenarios.antipodal_circle(4, 1.5, 0.2)


def test_parallel_simulate_is_bitwise_the_serial_run(pool):
    scen = _scene()
    serial = jvo.simulate(scen, jvo.Planner(DETERMINISTIC, scen), 20, seed=3)
    parallel = jvo.simulate(scen, jvo.Planner(DETERMINISTIC, scen), 20, seed=3, workers=pool)
    assert serial.nodes.max() > 1  # B&B branched, warm starts matter
    assert_same_run(serial, parallel)
    assert parallel.info["workers"] == 2 and serial.info["workers"] == 1


def test_parallel_lockstep_batch_is_bitwise_the_serial_batch(pool):
    scen = _scene()
    seeds = [1, 2, 5]
    planners = [jvo.Planner(DETERMINISTIC, scen) for _ in seeds]
    serial = simulate_batch(scen, [jvo.Planner(DETERMINISTIC, scen) for _ in seeds], 12, seeds)
    parallel = simulate_batch(scen, planners, 12, seeds, workers=pool)
    assert all(r.info["lockstep"] for r in parallel)
    for a, b in zip(serial, parallel, strict=True):
        assert_same_run(a, b)
    # the parent planners hold the memory the serial path leaves (one more serial step agrees)
    x = parallel[0].states[-1]
    ref = jvo.Planner(DETERMINISTIC, scen)
    jvo.simulate(scen, ref, 12, seed=seeds[0])
    assert planners[0].step == ref.step == 12
    for p, q in zip(planners[0].plan_all(x), ref.plan_all(x), strict=True):
        np.testing.assert_array_equal(p.u, q.u)
        assert p.status == q.status and p.stats.nodes == q.stats.nodes


def test_mixed_formulations_batch_in_parallel(pool):
    scen = _scene()
    params = [DETERMINISTIC, DETERMINISTIC.replace(horizon=6)]
    serial = simulate_batch(scen, [jvo.Planner(p, scen) for p in params], 6, [1, 2])
    parallel = simulate_batch(scen, [jvo.Planner(p, scen) for p in params], 6, [1, 2], workers=pool)
    assert not parallel[0].info["lockstep"]
    for a, b in zip(serial, parallel, strict=True):
        assert_same_run(a, b)


def test_a_worker_exception_is_raised_in_the_parent_and_leaves_the_memory(pool):
    scen = _scene()
    planner = jvo.Planner(DETERMINISTIC, scen)
    small = jvo.scenarios.antipodal_circle(2, 1.0, 0.2)
    wrong_team = jvo.Planner(DETERMINISTIC, small).team(small.initial_states)  # 2 agents, not 4
    with pytest.raises(IndexError) as info:
        pool.plan_team(planner, wrong_team, scen.initial_states)
    cause = info.value.__cause__
    assert isinstance(cause, jvo.WorkerError)
    assert "failed solving agents" in str(cause) and "Traceback" in str(cause)
    assert planner.step == 0 and all(u is None for u in planner.memory(range(4)).U)
    # the pool still works, and agrees with the serial path
    team = planner.team(scen.initial_states)
    plans = pool.plan_team(planner, team, scen.initial_states)
    ref = jvo.Planner(DETERMINISTIC, scen).plan_all(scen.initial_states)
    assert [p.status for p in plans] == [p.status for p in ref]
    np.testing.assert_array_equal(np.stack([p.u for p in plans]), np.stack([p.u for p in ref]))
    assert planner.step == 1


def test_a_dead_worker_is_a_clear_error_and_closes_the_pool():
    scen = _scene()
    planner = jvo.Planner(DETERMINISTIC, scen)
    team = planner.team(scen.initial_states)
    with SolvePool(1) as lone:
        lone.plan_team(planner, team, scen.initial_states)
        lone._procs[0].kill()
        lone._procs[0].join()
        with pytest.raises(jvo.WorkerError, match=r"worker 0 \(pid \d+\) died .* make a new one"):
            lone.plan_team(planner, team, scen.initial_states)
        assert lone.closed
        with pytest.raises(jvo.WorkerError, match="closed"):
            lone.plan_team(planner, team, scen.initial_states)
    assert not any(p.is_alive() for p in lone._procs)


def test_bad_workers_are_refused_before_any_process_starts():
    scen = _scene()
    planner = jvo.Planner(DETERMINISTIC, scen)
    for bad in (0, -2, 1.5, True, "2"):
        with pytest.raises(jvo.ParamsError, match="workers must be an integer >= 1"):
            jvo.simulate(scen, planner, 2, workers=bad)
    with pytest.raises(jvo.ParamsError, match="chunks_per_worker"):
        SolvePool(2, chunks_per_worker=0)
    baseline = jvo.registry.make_planner("pbmpc", DETERMINISTIC, scen)
    with pytest.raises(jvo.ParamsError, match="PBMPC.*use workers=1|use workers=1"):
        jvo.simulate(scen, baseline, 2, workers=2)


def test_pool_and_planner_pickling(pool):
    with pytest.raises(TypeError, match="cannot be pickled"):
        pickle.dumps(pool)
    scen = _scene()
    planner = jvo.Planner(DETERMINISTIC, scen)
    jvo.simulate(scen, planner, 2, workers=pool)
    copy = pickle.loads(pickle.dumps(planner))
    assert copy.step == 2
    np.testing.assert_array_equal(copy.memory(range(4)).sides, planner.memory(range(4)).sides)
    assert "workers=2" in repr(pool)
