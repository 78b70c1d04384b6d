"""bnb.solve against brute force, plus infeasible, unbounded, limits, warm sides and presolve."""

import math
from pathlib import Path

import numpy as np
import pytest
from bnb_instances import mpc_instance, random_small, small_from_seed
from bnb_references import brute_force, fixed_sides_qp
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import bnb

REL = 1e-6


def _close(a, b, rel=REL):
    return abs(a - b) <= rel * max(1.0, abs(b))


def _check_against_brute(prob, **kw):
    ref = brute_force(prob)
    sol = bnb.solve(prob, **kw)
    if math.isinf(ref.objective):
        assert sol.status is bnb.Status.INFEASIBLE, (sol, ref)
        assert sol.x is None and sol.sides is None
        return sol, ref
    assert sol.status is bnb.Status.OPTIMAL, sol
    assert _close(sol.objective, ref.objective), (sol.objective, ref.objective)
    # the returned point is feasible in the problem's units, and its sides hold
    assert prob.violation(sol.x) <= 1e-6
    assert sol.objective == pytest.approx(prob.objective(sol.x), rel=1e-12, abs=1e-12)
    v = prob.row_violation(sol.x)
    for g, rows in enumerate(prob.groups):
        assert v[rows[sol.sides[g]]] <= 1e-6
    return sol, ref


_small = small_from_seed


small_problems = st.builds(
    _small,
    seed=st.integers(0, 2**32 - 1),
    box=st.sampled_from([1.0, 2.0, 5.0]),
    psd=st.booleans(),
)


@settings(max_examples=220, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(prob=small_problems)
# A semidefinite 1-variable case that CI found when the reference fell back to ProxQP (daqp was
# not a test dependency) and wrongly called every side combination infeasible.
@example(prob=_small(seed=4_133_228_370, box=2.0, psd=True))
# An LP-like node (P = 0, one free group) whose reduced-row relaxation ProxQP called solved at a
# point 0.57 above its own dual bound: that point was taken for a leaf and closed the root.
@example(prob=_small(seed=189_050, box=1.0, psd=True))
# A root that ProxQP solves only to a 1.6e-5 relative gap: still solved, not numerical trouble.
@example(prob=_small(seed=284_342, box=1.0, psd=False))
def test_matches_brute_force(prob):
    _check_against_brute(prob)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(prob=small_problems, data=st.data())
def test_warm_sides_presolve_and_selection_never_change_the_optimum(prob, data):
    ref = bnb.solve(prob)
    sizes = np.diff(prob.group_ptr)
    warm = np.array([data.draw(st.integers(-1, int(s) - 1)) for s in sizes], dtype=np.int64)
    prio = np.array([data.draw(st.integers(0, 3)) for _ in sizes], dtype=np.int64)
    for kw in (
        dict(warm_sides=warm),
        dict(priorities=prio),
        dict(warm_sides=warm, priorities=prio),
        dict(presolve=False, priorities=prio),
        dict(presolve=False),
        dict(node_selection="best_bound"),
        dict(node_selection="depth_first"),
        dict(node_selection="hybrid"),
        dict(branching="most_violated"),
        dict(heuristics=False),
        dict(active_set=False),
        dict(active_set="python"),
        dict(active_set="daqp"),
        dict(warm_sides=warm, presolve=False, node_selection="depth_first"),
    ):
        sol = bnb.solve(prob, **kw)
        assert sol.status is ref.status, kw
        if ref.x is not None:
            assert _close(sol.objective, ref.objective), (kw, sol.objective, ref.objective)


def test_unbounded_box_brute_force():
    rng = np.random.default_rng(11)
    for _ in range(10):
        prob = random_small(rng, 3, 2, 2, 2, box=None)
        _check_against_brute(prob)


def test_infeasible_by_presolve_and_by_search():
    # x in [-1, 1]; group: x ≥ 2 or x ≤ -2 → every row holds nowhere (presolve proves it)
    P, q = np.eye(1), np.zeros(1)
    A = np.array([[1.0], [1.0]])
    prob = bnb.DisjunctiveQP(P, q, A, [2.0, -np.inf], [np.inf, -2.0], [np.array([0, 1])], lb=[-1.0], ub=[1.0])
    sol = bnb.solve(prob)
    assert sol.status is bnb.Status.INFEASIBLE and sol.x is None
    assert sol.stats.presolve.infeasible
    sol = bnb.solve(prob, presolve=False)
    assert sol.status is bnb.Status.INFEASIBLE
    # each side alone is possible in the box, but not together with the always-on rows
    A = np.array([[1.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    prob = bnb.DisjunctiveQP(
        np.eye(2),
        np.zeros(2),
        A,
        [1.5, 0.9, 0.9],
        [1.6, np.inf, np.inf],
        [np.array([1, 2])],
        lb=[-1, -1],
        ub=[1, 1],
    )
    # x1 + x2 ∈ [1.5, 1.6] and (x1 ≥ 0.9 or x2 ≥ 0.9) is feasible; tighten to make it not
    prob2 = bnb.DisjunctiveQP(
        np.eye(2),
        np.zeros(2),
        A,
        [1.5, 0.9, 0.9],
        [1.55, np.inf, np.inf],
        [np.array([1, 2])],
        lb=[-0.7, -0.7],
        ub=[0.7, 0.7],
    )
    assert bnb.solve(prob).status is bnb.Status.OPTIMAL
    for pre in (True, False):
        sol = bnb.solve(prob2, presolve=pre)
        assert sol.status is bnb.Status.INFEASIBLE and math.isinf(sol.objective)


def test_infeasible_mpc_instance():
    prob = mpc_instance(N=8, n_neighbours=2, seed=1)
    # demand a velocity the input bound cannot reach within the first step on both sides
    l = prob.l.copy()
    g0 = prob.groups[0]
    l[g0] = 50.0
    bad = bnb.DisjunctiveQP(prob.P, prob.q, prob.A, l, prob.u, prob.groups, prob.lb, prob.ub)
    assert bnb.solve(bad).status is bnb.Status.INFEASIBLE
    assert bnb.solve(bad, presolve=False).status is bnb.Status.INFEASIBLE


def test_unbounded():
    # minimise -x2 with x2 free above, one group (x1 ≥ 1 or x1 ≤ -1): unbounded along +x2
    P = np.diag([1.0, 0.0])
    A = np.array([[1.0, 0.0], [1.0, 0.0]])
    prob = bnb.DisjunctiveQP(
        P, [0.0, -1.0], A, [1.0, -np.inf], [np.inf, -1.0], [np.array([0, 1])], lb=[-5, 0], ub=[5, np.inf]
    )
    sol = bnb.solve(prob)
    assert sol.status is bnb.Status.UNBOUNDED
    assert sol.bound == -math.inf
    # bounded once x2 ≤ 3: optimum x = (±1, 3)
    prob = bnb.DisjunctiveQP(
        P, [0.0, -1.0], A, [1.0, -np.inf], [np.inf, -1.0], [np.array([0, 1])], lb=[-5, 0], ub=[5, 3]
    )
    sol = bnb.solve(prob)
    assert sol.status is bnb.Status.OPTIMAL and sol.objective == pytest.approx(-2.5)


def test_node_limit_returns_a_feasible_incumbent():
    prob = mpc_instance(N=12, n_neighbours=4, seed=0)
    full = bnb.solve(prob)
    assert full.status is bnb.Status.OPTIMAL and full.nodes > 3
    sol = bnb.solve(prob, warm_sides=full.sides, node_limit=2)
    assert sol.status is bnb.Status.NODE_LIMIT and sol.nodes == 2
    assert sol.x is not None and prob.violation(sol.x) <= 1e-6
    assert sol.objective >= full.objective - 1e-6 * abs(full.objective)
    assert 0.0 <= sol.gap < math.inf and sol.bound <= full.objective + 1e-6
    # without warm sides the depth-first dive finds an incumbent before long
    sol = bnb.solve(prob, node_limit=max(2, full.stats.nodes_to_first_incumbent))
    assert sol.x is not None and prob.violation(sol.x) <= 1e-6
    sol = bnb.solve(prob, node_limit=1)
    assert sol.status is bnb.Status.NODE_LIMIT
    sol = bnb.solve(prob, time_limit=1e-9)
    assert sol.status is bnb.Status.TIME_LIMIT


def test_warm_sides_stats_and_sides_convention():
    prob = mpc_instance(N=10, n_neighbours=3, seed=2)
    cold = bnb.solve(prob)
    assert cold.sides.shape == (prob.n_groups,)
    assert not cold.stats.warm_sides_given and cold.stats.warm_sides_optimal is None
    warm = bnb.solve(prob, warm_sides=cold.sides)
    assert warm.stats.warm_sides_feasible and warm.stats.warm_sides_optimal
    assert warm.stats.nodes_to_first_incumbent == 0
    assert _close(warm.objective, cold.objective)
    # the previous step's sides shifted by one step (last step repeated), as the planner does
    shifted = cold.sides.reshape(3, 10)
    shifted = np.concatenate([shifted[:, 1:], shifted[:, -1:]], axis=1).ravel()
    sol = bnb.solve(prob, warm_sides=shifted)
    assert _close(sol.objective, cold.objective)
    none = bnb.solve(prob, warm_sides=np.full(prob.n_groups, -1))
    assert _close(none.objective, cold.objective)
    rows = np.array([g[s] for g, s in zip(prob.groups, cold.sides, strict=True)])
    ref = fixed_sides_qp(prob, rows)
    assert _close(ref.objective, cold.objective, 1e-9)


def test_statistics_are_consistent():
    prob = mpc_instance(N=10, n_neighbours=3, seed=4)
    sol = bnb.solve(prob)
    s = sol.stats
    # nodes the dual active-set method settles take no ProxQP solve (the root included)
    assert sol.nodes >= 1 and sol.qp_solves >= 0
    assert s.qp_iterations >= sol.qp_solves and 0 <= s.qp_time <= sol.time
    assert s.python_time == pytest.approx(sol.time - s.qp_time)
    assert s.root_bound <= sol.objective + 1e-6
    assert s.time_to_first_incumbent <= sol.time
    assert sol.gap <= 1e-7 and sol.bound <= sol.objective
    rep = s.presolve
    assert rep.n_groups_before == prob.n_groups
    assert rep.n_groups_after == prob.n_groups - len(rep.groups_always_hold) - len(rep.groups_made_always_on)
    assert "presolve:" in rep.summary()
    assert "OPTIMAL" in repr(sol)


def test_incumbent_node_limit_stops_only_searches_without_a_feasible_point():
    prob = mpc_instance(N=12, n_neighbours=4, seed=0)
    full = bnb.solve(prob)
    first = full.stats.nodes_to_first_incumbent
    assert full.status is bnb.Status.OPTIMAL and full.nodes > first >= 1
    # Once a feasible point exists the search runs to optimality.
    same = bnb.solve(prob, incumbent_node_limit=first)
    assert same.status is bnb.Status.OPTIMAL and same.objective == pytest.approx(full.objective)
    # Proving infeasibility is cut short.
    l = prob.l.copy()
    l[prob.groups[0]] = 50.0
    bad = bnb.DisjunctiveQP(prob.P, prob.q, prob.A, l, prob.u, prob.groups, prob.lb, prob.ub)
    proof = bnb.solve(bad, presolve=False)
    assert proof.status is bnb.Status.INFEASIBLE and proof.nodes > 2
    cut = bnb.solve(bad, presolve=False, incumbent_node_limit=2)
    assert cut.status is bnb.Status.NODE_LIMIT and cut.nodes == 2 and cut.x is None
    with pytest.raises(bnb.BnBError, match="incumbent_node_limit"):
        bnb.solve(prob, incumbent_node_limit=0)


def test_incumbent_time_limit_returns_the_incumbent_and_never_stops_a_search_without_one():
    """A clock that advances 1 s per reading: with an incumbent the search stops once the clock
    passes the incumbent limit and returns that (feasible) incumbent; without one it goes on to
    its time limit."""
    prob = mpc_instance(N=12, n_neighbours=4, seed=0)
    full = bnb.solve(prob)
    assert full.status is bnb.Status.OPTIMAL and full.nodes > full.stats.nodes_to_first_incumbent + 2

    def ticking():
        ticks = iter(range(10**9))
        return lambda: float(next(ticks))

    ample = bnb.solve(prob, clock=ticking(), time_limit=1e6)
    assert ample.status is bnb.Status.OPTIMAL and ample.nodes == full.nodes
    cut = bnb.solve(prob, clock=ticking(), time_limit=1e6, incumbent_time_limit=3.0)
    assert cut.status is bnb.Status.TIME_LIMIT and cut.x is not None
    assert cut.nodes < full.nodes and prob.violation(cut.x) <= 1e-6
    assert cut.objective >= full.objective - 1e-9 * abs(full.objective)
    # an infeasible problem: no incumbent ever, so the incumbent limit never ends the proof
    l = prob.l.copy()
    l[prob.groups[0]] = 50.0
    bad = bnb.DisjunctiveQP(prob.P, prob.q, prob.A, l, prob.u, prob.groups, prob.lb, prob.ub)
    proof = bnb.solve(bad, presolve=False, clock=ticking(), time_limit=1e6, incumbent_time_limit=1.0)
    assert proof.status is bnb.Status.INFEASIBLE
    with pytest.raises(bnb.BnBError, match="incumbent_time_limit"):
        bnb.solve(prob, incumbent_time_limit=0.0)


DATA = Path(__file__).resolve().parent / "data"


def test_step_priorities_prove_an_infeasible_planner_problem_in_a_few_nodes():
    """A hard problem of a colliding circle6 run (W/4, run 73 of study seed 0, agent-step that
    ran into the 1 s time limit): infeasible (Gurobi proves it in presolve). Branching on the
    earliest step first proves it in a handful of nodes; the default order does not in 150."""
    d = np.load(DATA / "circle6_infeasible_step.npz", allow_pickle=False)
    groups = bnb.Groups(d["group_rows"], d["group_ptr"])
    prob = bnb.DisjunctiveQP(
        d["P"], d["q"], d["A"], d["l"], d["u"], groups, d["lb"], d["ub"], float(d["const"])
    )
    fast = bnb.solve(prob, warm_sides=d["warm_sides"], priorities=d["step"], node_limit=150)
    assert fast.status is bnb.Status.INFEASIBLE and fast.nodes <= 20
    slow = bnb.solve(prob, warm_sides=d["warm_sides"], node_limit=150)
    assert slow.status is bnb.Status.NODE_LIMIT and slow.x is None


def test_priorities_are_validated():
    prob = mpc_instance(N=4, n_neighbours=2, seed=0)
    with pytest.raises(bnb.BnBError, match="priorities"):
        bnb.solve(prob, priorities=np.zeros(prob.n_groups + 1, np.int64))
    with pytest.raises(bnb.BnBError, match="priorities"):
        bnb.solve(prob, priorities=np.zeros(prob.n_groups))


def test_the_active_set_engine_is_validated():
    prob = mpc_instance(N=4, n_neighbours=2, seed=0)
    with pytest.raises(bnb.BnBError, match="active_set"):
        bnb.solve(prob, active_set="fortran")


def test_a_problem_without_warm_preferences_solves_its_root_once(monkeypatch):
    """With no warm side to fix, the warm QP is the root relaxation: one relaxation solves a
    problem whose root point already holds every group, and it counts as the warm sides'."""
    from bnb.dual_active_set import DualActiveSet

    calls = []
    solve = DualActiveSet.solve
    monkeypatch.setattr(DualActiveSet, "solve", lambda self, *a, **k: calls.append(1) or solve(self, *a, **k))
    rng = np.random.default_rng(0)
    P = np.diag(rng.uniform(1.0, 2.0, 3))
    A = np.eye(3)
    # every group has a row that holds everywhere in the box: the root's point is a leaf
    prob = bnb.DisjunctiveQP(
        P,
        np.ones(3),
        np.vstack([A, A]),
        np.r_[[-10.0] * 3, [5.0] * 3],
        np.full(6, np.inf),
        [np.array([0, 3]), np.array([1, 4]), np.array([2, 5])],
        -np.ones(3),
        np.ones(3),
    )
    for warm in (None, np.full(3, -1)):
        calls.clear()
        sol = bnb.solve(prob, warm_sides=warm, presolve=False)
        assert sol.status is bnb.Status.OPTIMAL
        assert len(calls) == 1
        assert sol.stats.warm_sides_feasible is (None if warm is None else True)
    calls.clear()
    sol = bnb.solve(prob, warm_sides=np.array([0, -1, -1]), presolve=False)
    assert len(calls) == 2  # the warm QP (group 0 fixed), then the root
    assert sol.stats.warm_sides_feasible and sol.stats.warm_sides_optimal


def test_cholesky_factors_are_cached_and_exact():
    from bnb.factors import cholesky_factors

    rng = np.random.default_rng(3)
    L = rng.standard_normal((6, 6))
    P = L @ L.T + 0.5 * np.eye(6)
    C, Ci, Pinv = cholesky_factors(P)
    assert np.allclose(C @ C.T, P, atol=1e-12)
    assert np.allclose(Ci @ C, np.eye(6), atol=1e-12)
    assert np.allclose(Pinv @ P, np.eye(6), atol=1e-10)
    assert cholesky_factors(P.copy())[0] is C  # by value, not by identity
    assert not C.flags.writeable
    with pytest.raises(np.linalg.LinAlgError):
        cholesky_factors(-P)


def test_box_ranges_are_the_row_ranges():
    from bnb.problem import row_ranges

    prob = small_from_seed(7, 2.0, False)
    amin, amax = prob.box_ranges
    ref = row_ranges(prob.A, prob.lb, prob.ub)
    assert np.array_equal(amin, ref[0]) and np.array_equal(amax, ref[1])
    assert prob.box_ranges[0] is amin
