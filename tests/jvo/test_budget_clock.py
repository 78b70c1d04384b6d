"""`SolverOptions.clock`: the budget counts wall time, or only the solving thread's CPU time."""

import time

import numpy as np
import pytest

import bnb.relaxation
import jvo
import jvo.planner


def _crossing_states(scen, speed: float = 1.0):
    states = np.zeros((scen.n_agents, 4))
    states[:, :2] = scen.starts
    states[:, 2:] = -speed * scen.starts / np.linalg.norm(scen.starts, axis=1, keepdims=True)
    return states


def _plans(clock: str, budget: float):
    scen = jvo.scenarios.antipodal_circle(6, 2.0, 0.2)
    opts = jvo.SolverOptions(time_budget=budget, time_limit=30.0, node_limit=60, clock=clock)
    return jvo.Planner(jvo.Params(solver=opts), scen).plan_all(_crossing_states(scen))


def test_the_budget_deadline_is_set_on_the_chosen_clock(monkeypatch):
    """A "cpu" clock that stands still never ends a search: the plans are those of an unlimited
    wall budget; one that jumps 100 s per reading ends every search at once, although
    hardly any wall time passes."""
    unlimited = _plans("wall", budget=60.0)
    monkeypatch.setitem(jvo.planner._CLOCKS, "cpu", lambda: 0.0)
    frozen = _plans("cpu", budget=1.0)
    assert [p.stats.ending for p in frozen] == [p.stats.ending for p in unlimited]
    for a, b in zip(frozen, unlimited, strict=True):
        np.testing.assert_array_equal(a.u, b.u)
    ticks = iter(range(10**9))
    monkeypatch.setitem(jvo.planner._CLOCKS, "cpu", lambda: 100.0 * next(ticks))
    jumping = _plans("cpu", budget=60.0)
    assert sum(p.stats.nodes for p in jumping) < sum(p.stats.nodes for p in unlimited) / 4


def test_thread_time_does_not_count_time_the_thread_waits(monkeypatch):
    """`time.thread_time`, the "cpu" clock: relaxations that sleep 20 ms each exhaust a 100 ms
    wall limit, not a 100 ms CPU limit."""
    P = np.eye(6)
    q = -0.3 * np.where(np.arange(6) % 2 == 0, 1.0, -1.0)
    D = np.eye(6)[:-1] - np.eye(6, k=1)[:-1]
    A = np.vstack([D, np.eye(6), np.eye(6)])
    l = np.concatenate([np.full(5, -0.5), np.full(6, 1.0), np.full(6, -np.inf)])
    u = np.concatenate([np.full(5, 0.5), np.full(6, np.inf), np.full(6, -1.0)])
    rows = np.stack([5 + np.arange(6), 11 + np.arange(6)], axis=1).reshape(-1)
    groups = bnb.Groups(rows.astype(np.int64), np.arange(0, 13, 2, dtype=np.int64))
    prob = bnb.DisjunctiveQP(P, q, A, l, u, groups, lb=np.full(6, -3.0), ub=np.full(6, 3.0))
    solve = bnb.relaxation.Relaxation.solve

    def slow(self, *args, **kw):
        time.sleep(0.02)
        return solve(self, *args, **kw)

    monkeypatch.setattr(bnb.relaxation.Relaxation, "solve", slow)
    # every node through ProxQP (the dual active set would settle them without a sleep):
    # 14 relaxations, 0.3 s of sleep, about 10 ms of CPU
    kw = dict(time_limit=0.1, heuristics=False, active_set=False)
    assert bnb.solve(prob, clock=time.thread_time, **kw).status is bnb.Status.OPTIMAL
    assert bnb.solve(prob, **kw).status is bnb.Status.TIME_LIMIT


def test_the_clock_is_validated():
    with pytest.raises(jvo.ParamsError, match="'wall' or 'cpu'"):
        jvo.SolverOptions(clock="gpu")


def test_the_searches_keep_a_reserve_of_the_budget(monkeypatch):
    """The hard B&B gets half of the budget less its reserve (a tenth, at most 2 ms) and the
    agent's assembly; a frozen clock keeps the fallback's searches from ending it."""
    monkeypatch.setitem(jvo.planner._CLOCKS, "cpu", lambda: 0.0)
    limits = []
    solve = bnb.solve

    def spy(prob, *args, **kw):
        if "first_feasible" not in kw:  # the hard B&B (the fallback's checks pass it)
            limits.append(kw["time_limit"])
        return solve(prob, *args, **kw)

    monkeypatch.setattr(bnb, "solve", spy)
    scen = jvo.scenarios.antipodal_circle(6, 2.0, 0.2)
    for budget, reserve in ((1.0, 0.002), (0.01, 0.001)):
        opts = jvo.SolverOptions(time_budget=budget, time_limit=30.0, clock="cpu")
        planner = jvo.Planner(jvo.Params(solver=opts), scen)
        planner.plan_all(_crossing_states(scen))  # compiles the team step
        planner.reset()
        limits.clear()
        planner.plan_all(_crossing_states(scen))
        assert limits
        for limit in limits:  # the assembly (wall time) takes what the reserve leaves
            assert 0.0 < limit <= 0.5 * (budget - reserve) + 1e-12
        assert max(limits) > 0.5 * (budget - reserve) - 0.25 * budget


def test_the_hard_search_returns_its_plan_after_the_settle_share(monkeypatch):
    """The hard B&B gets ``settle_share · time_budget`` as its incumbent limit (it returns a
    plan it has then); values outside (0, 1] are refused."""
    seen = []
    solve = bnb.solve

    def spy(prob, *args, **kw):
        if "first_feasible" not in kw:
            seen.append(kw["incumbent_time_limit"])
        return solve(prob, *args, **kw)

    monkeypatch.setattr(bnb, "solve", spy)
    scen = jvo.scenarios.antipodal_circle(6, 2.0, 0.2)
    opts = jvo.SolverOptions(time_budget=0.05, settle_share=0.2)
    planner = jvo.Planner(jvo.Params(solver=opts), scen)
    planner.plan_all(_crossing_states(scen))
    assert seen and all(v == pytest.approx(0.01) for v in seen)
    for bad in (0.0, -0.1, 1.5):
        with pytest.raises(jvo.ParamsError, match="settle_share"):
            jvo.SolverOptions(settle_share=bad)


def test_the_garbage_collector_never_runs_inside_a_timed_solve(monkeypatch):
    """A full collection (tens of ms with JAX loaded) would land on one agent's timed solve:
    the collector is off inside every solve, of `plan_all` and of `plan`, and on again after."""
    import gc

    seen = []
    solve = jvo.Planner._solve

    def spy(self, *args, **kw):
        seen.append(gc.isenabled())
        return solve(self, *args, **kw)

    monkeypatch.setattr(jvo.Planner, "_solve", spy)
    scen = jvo.scenarios.antipodal_circle(4, 2.0, 0.2)
    planner = jvo.Planner(jvo.Params(horizon=8), scen)
    assert gc.isenabled()
    planner.plan_all(_crossing_states(scen))
    planner.plan(_crossing_states(scen), 1)
    assert seen == [False] * 5
    assert gc.isenabled()


def test_deferred_gc_nests_and_keeps_a_disabled_collector_disabled():
    import gc

    from jvo._threads import deferred_gc

    with deferred_gc():
        with deferred_gc():
            assert not gc.isenabled()
        assert not gc.isenabled()
    assert gc.isenabled()
    gc.disable()
    try:
        with deferred_gc():
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()
    with pytest.raises(RuntimeError), deferred_gc():
        raise RuntimeError
    assert gc.isenabled()
