"""The linked dive (`bnb.dive`): it finds first plans family by family and never changes the optimum;
and the clock a time limit is counted on."""

import math

import numpy as np
import pytest
from bnb_instances import small_from_seed
from bnb_references import brute_force
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bnb

_small = small_from_seed


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    box=st.sampled_from([1.0, 2.0, 5.0]),
    psd=st.booleans(),
    data=st.data(),
)
def test_links_never_change_the_optimum(seed, box, psd, data):
    """Any families and labels, even nonsensical ones: the optimum is brute force's."""
    prob = _small(seed, box, psd)
    ref = brute_force(prob)
    G, R = prob.n_groups, prob.group_rows.size
    links = bnb.Links(
        np.array([data.draw(st.integers(-1, 2)) for _ in range(G)], dtype=np.int64),
        np.array([data.draw(st.integers(0, 2)) for _ in range(R)], dtype=np.int64),
    )
    for kw in (dict(), dict(first_feasible=True), dict(presolve=False), dict(dive_qp_limit=1)):
        sol = bnb.solve(prob, links=links, **kw)
        if math.isinf(ref.objective):
            assert sol.status is bnb.Status.INFEASIBLE, kw
            continue
        assert sol.x is not None and prob.violation(sol.x) <= 1e-6, kw
        if not kw.get("first_feasible"):
            assert sol.status is bnb.Status.OPTIMAL, kw
            assert sol.objective == pytest.approx(ref.objective, rel=1e-6, abs=1e-6), kw


def _chain(K: int, offset: float = 0.3):
    """K groups over x ∈ R^K, coupled: group k is "x_k ≥ 1" or "x_k ≤ −1", the cost pulls x_k
    to alternating small targets and the always-on rows |x_k − x_{k+1}| ≤ 0.5 tie neighbours."""
    n = K
    P = np.eye(n)
    q = -offset * np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    D = np.zeros((K - 1, n))
    D[np.arange(K - 1), np.arange(K - 1)] = 1.0
    D[np.arange(K - 1), np.arange(1, K)] = -1.0
    E = np.eye(n)
    A = np.vstack([D, E, E])
    l = np.concatenate([np.full(K - 1, -0.5), np.full(K, 1.0), np.full(K, -np.inf)])
    u = np.concatenate([np.full(K - 1, 0.5), np.full(K, np.inf), np.full(K, -1.0)])
    rows = np.stack([K - 1 + np.arange(K), 2 * K - 1 + np.arange(K)], axis=1).reshape(-1)
    groups = bnb.Groups(rows.astype(np.int64), np.arange(0, 2 * K + 1, 2, dtype=np.int64))
    prob = bnb.DisjunctiveQP(P, q, A, l, u, groups, lb=np.full(n, -3.0), ub=np.full(n, 3.0))
    links = bnb.Links(np.zeros(K, np.int64), np.tile([0, 1], K).astype(np.int64))
    return prob, links


def test_the_dive_finds_a_family_plan_where_the_search_needs_nodes():
    """A chain whose groups must all take the same side: the dive fixes them at once, while the
    search without it gets no plan within 3 nodes (heuristics off, no warm sides)."""
    prob, links = _chain(12)
    plain = bnb.solve(prob, node_limit=3, heuristics=False)
    assert plain.x is None
    dived = bnb.solve(prob, node_limit=3, heuristics=False, links=links)
    assert dived.x is not None and prob.violation(dived.x) <= 1e-6
    assert dived.stats.dive_found and dived.stats.dive_qps <= 3
    full = bnb.solve(prob)
    assert full.status is bnb.Status.OPTIMAL
    assert bnb.solve(prob, links=links).objective == pytest.approx(full.objective, rel=1e-9)


def test_links_are_validated():
    prob, links = _chain(4)
    with pytest.raises(bnb.BnBError, match="links.group_class"):
        bnb.solve(prob, links=bnb.Links(np.zeros(3, np.int64), links.row_label))
    with pytest.raises(bnb.BnBError, match="links.row_label"):
        bnb.solve(prob, links=bnb.Links(links.group_class, np.zeros(3, np.int64)))
    with pytest.raises(bnb.BnBError, match="bnb.Links"):
        bnb.solve(prob, links=(links.group_class, links.row_label))


def test_links_are_recorded_and_replayed(tmp_path):
    prob, links = _chain(5)
    with bnb.record(tmp_path):
        bnb.solve(prob, links=links)
    (path,) = [p for p in tmp_path.glob("*.npz") if not p.name.endswith(".options.npz")]
    opts = bnb.load_options(path)
    np.testing.assert_array_equal(opts["links"].group_class, links.group_class)
    np.testing.assert_array_equal(opts["links"].row_label, links.row_label)


def test_the_time_limit_is_counted_on_the_given_clock():
    """A frozen clock never ends the search; a clock that jumps ends it at once."""
    prob, _ = _chain(10)
    frozen = bnb.solve(prob, time_limit=1e-9, clock=lambda: 0.0)
    assert frozen.status is bnb.Status.OPTIMAL
    ticks = iter(range(0, 10**6, 10))
    jumping = bnb.solve(prob, time_limit=5.0, heuristics=False, clock=lambda: float(next(ticks)))
    assert jumping.status is bnb.Status.TIME_LIMIT


def test_an_infeasible_family_choice_ends_by_its_ray_without_proxqp():
    """The always-on row x_0 ≤ 0.5 rules out the family's first choice (every x_k ≥ 1): the
    active-set method's Farkas ray ends that branch, the dive's second choice is the plan, and
    no relaxation went to ProxQP."""
    prob, links = _chain(6)
    A = np.vstack([prob.A, np.eye(6)[:1]])
    l, u = np.append(prob.l, -np.inf), np.append(prob.u, 0.5)
    groups = bnb.Groups(prob.group_rows, prob.group_ptr)
    prob = bnb.DisjunctiveQP(prob.P, prob.q, A, l, u, groups, lb=prob.lb, ub=prob.ub)
    sol = bnb.solve(prob, node_limit=1, heuristics=False, links=links)
    assert sol.stats.dive_found and sol.x is not None and prob.violation(sol.x) <= 1e-6
    assert np.all(sol.x <= -1.0 + 1e-9)
    assert sol.stats.dive_qps >= 3  # root, the infeasible family, the feasible one
    assert sol.qp_solves == 0
