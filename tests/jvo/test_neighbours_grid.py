"""The grid's neighbour sets against the dense filter, the plans through both layouts, overflow."""

from pathlib import Path

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jvo
from jvo import geometry
from jvo.planner import to_numpy
from jvo.problem import dense_layout, grow_capacity, qp_matrices, team_problems

SUITE = Path(__file__).resolve().parents[2] / "scenarios" / "suite"


def _sets(sets: geometry.NeighbourSets, n: int) -> np.ndarray:
    """(n, n) bool membership of a slot layout."""
    index, member = np.asarray(sets.index), np.asarray(sets.is_member)
    out = np.zeros((n, n), dtype=bool)
    rows, slots = np.nonzero(member)
    out[rows, index[rows, slots]] = True
    return out


@st.composite
def _team(draw):
    n = draw(st.sampled_from([2, 7, 40]))  # few shapes: each new one compiles
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    spread = draw(st.sampled_from([0.5, 3.0, 20.0]))
    pos = rng.uniform(-spread, spread, (n, 2))
    if draw(st.booleans()):  # ties: agents on a lattice, some coincident
        pos = np.round(pos)
    vel = rng.normal(0.0, draw(st.sampled_from([0.0, 1.0, 5.0])), (n, 2))
    radii = rng.uniform(0.05, 0.5, n)
    rule = draw(st.sampled_from(["radius", "knn", "ttc"]))
    kw = dict(
        horizon_time=draw(st.sampled_from([0.5, 2.0])),
        sensing_radius=draw(st.sampled_from([0.0, 1.0, 4.0])),
        k_nearest=draw(st.integers(1, 8)),
        ttc_margin=draw(st.sampled_from([0.0, 0.3])),
        near_radius=draw(st.sampled_from([0.0, 1.0])),
    )
    capacity = (draw(st.sampled_from([1, 4])), draw(st.sampled_from([1, 3, n])))
    return pos, vel, radii, rule, kw, capacity


@settings(deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow])
@given(_team())
def test_grid_sets_equal_the_dense_filter(team):
    pos, vel, radii, rule, kw, capacity = team
    n = pos.shape[0]
    mask, ttc = geometry.neighbour_mask(pos, vel, radii, rule, **kw)
    mask, ttc = np.asarray(mask), np.asarray(ttc)
    sets = geometry.neighbour_candidates(
        pos, vel, radii, rule, cell_capacity=capacity[0], slots=capacity[1], **kw
    )
    if mask.sum(axis=1).max(initial=0) > capacity[1]:
        assert bool(sets.overflow)  # a set that does not fit is never cut silently
    while bool(sets.overflow):
        capacity = grow_capacity(capacity, sets.need, n)
        sets = geometry.neighbour_candidates(
            pos, vel, radii, rule, cell_capacity=capacity[0], slots=capacity[1], **kw
        )
    np.testing.assert_array_equal(_sets(sets, n), mask)
    np.testing.assert_array_equal(np.asarray(sets.count), mask.sum(axis=1))
    index, member = np.asarray(sets.index), np.asarray(sets.is_member)
    rows, slots = np.nonzero(member)
    np.testing.assert_array_equal(np.asarray(sets.ttc)[rows, slots], ttc[rows, index[rows, slots]])
    for i in range(n):  # members first, in increasing index; other slots hold i
        js = index[i][member[i]]
        assert np.all(np.diff(js) > 0)
        assert member[i, : js.size].all() and not member[i, js.size :].any()
        assert np.all(index[i][~member[i]] == i)


def test_knn_ties_are_broken_by_index():
    # Agent 0 at the centre of a square lattice: the 8 around it tie in pairs of distances.
    pos = np.array([[x, y] for x in range(-7, 8) for y in range(-7, 8)], dtype=float)
    pos = np.concatenate([pos[pos.tolist().index([0.0, 0.0]) :], pos[: pos.tolist().index([0.0, 0.0])]])
    n = pos.shape[0]
    vel, radii = np.zeros((n, 2)), np.full(n, 0.1)
    kw = dict(horizon_time=1.0, sensing_radius=1.0, k_nearest=3, ttc_margin=0.1, near_radius=1.0)
    mask, _ = geometry.neighbour_mask(pos, vel, radii, "knn", **kw)
    capacity = (4, 3)
    sets = geometry.neighbour_candidates(pos, vel, radii, "knn", cell_capacity=4, slots=3, **kw)
    while bool(sets.overflow):
        capacity = grow_capacity(capacity, sets.need, n)
        sets = geometry.neighbour_candidates(
            pos, vel, radii, "knn", cell_capacity=capacity[0], slots=capacity[1], **kw
        )
    assert capacity[1] == 3 and 9 * capacity[0] < n  # the grid's cells were read
    got = _sets(sets, n)
    np.testing.assert_array_equal(got, np.asarray(mask))
    at_one = np.flatnonzero(np.isclose(np.linalg.norm(pos - pos[0], axis=1), 1.0))
    assert np.flatnonzero(got[0]).tolist() == sorted(at_one)[:3]  # 4 tie at 1 m: lowest 3 indices


def test_overflow_is_flagged_reported_and_grown():
    rng = np.random.default_rng(4)
    n = 60
    pos = np.concatenate([rng.uniform(0.0, 0.3, (12, 2)), rng.uniform(10.0, 60.0, (48, 2))])
    vel, radii = np.zeros((n, 2)), np.full(n, 0.1)
    kw = dict(horizon_time=2.0, sensing_radius=1.0, k_nearest=3, ttc_margin=0.3, near_radius=1.0)
    sets = geometry.neighbour_candidates(pos, vel, radii, "ttc", cell_capacity=4, slots=8, **kw)
    assert bool(sets.overflow)
    assert int(sets.need[0]) >= 12  # the cluster's cell
    # The team step inside jit keeps the flag, and the numpy hand-off refuses the arrays.
    params = jvo.Params(horizon=3)
    mats = qp_matrices(params)
    states = np.concatenate([pos, vel], 1)
    refs = np.zeros((n, 4))
    deltas = np.full(n, 0.1)

    @jax.jit
    def traced(x):
        return team_problems(x, refs, radii, deltas, mats, params, capacity=(4, 8))

    team = traced(states)
    assert bool(team.overflow)
    with pytest.raises(jvo.ResourceError, match="neighbour layout"):
        to_numpy(team)
    # Outside a trace the layout grows until the sets fit: the dense filter's sets.
    grown = to_numpy(team_problems(states, refs, radii, deltas, mats, params, capacity=(4, 8)))
    dense = to_numpy(team_problems(states, refs, radii, deltas, mats, params, capacity=None))
    assert not grown.overflow and grown.neighbours.shape[1] < n
    np.testing.assert_array_equal(dense_layout(grown).mask, dense.mask)


@pytest.mark.parametrize("scene", ["circle", "blocks_swap"])
def test_planner_plans_the_same_through_both_layouts(scene):
    """Each control step of a noiseless closed loop (driven by the dense layout's plans) is planned
    twice from the same states, by two planners with their own warm starts: once from the dense
    layout and once from the grid's. The arrays agree to the last bits (XLA may round a
    differently shaped array differently), so the plans agree to solver tolerance; the loop
    follows the dense plans, since an ulp can flip a B&B side and two separate loops diverge."""
    params = jvo.Params(horizon=6, solver=jvo.SolverOptions(time_budget=60.0, time_limit=30.0))
    if scene == "circle":
        scen = jvo.scenarios.antipodal_circle(40, 4.0, 0.2)
    else:
        scen = jvo.scenarios.load(SUITE / "blocks_swap.toml")
    dense_planner, grid_planner = jvo.Planner(params, scen), jvo.Planner(params, scen)
    A, B = params.model.A, params.model.B
    x = scen.initial_states.copy()
    compact = grid_used = False
    for _ in range(6):
        inputs = dense_planner.team_inputs(x)
        mats = dense_planner.mats
        dense = to_numpy(team_problems(x, mats=mats, params=params, capacity=None, **inputs))
        grid = to_numpy(team_problems(x, mats=mats, params=params, capacity=(1, 2), **inputs))
        compact |= grid.neighbours.shape[1] < scen.n_agents
        grid_used |= grid.neighbours.shape[1] < scen.n_agents and grid.layout_need[0] > 0
        np.testing.assert_array_equal(dense_layout(grid).mask, dense.mask)
        u_dense = np.stack([p.u for p in dense_planner.plan_team(dense, x)])
        u_grid = np.stack([p.u for p in grid_planner.plan_team(grid, x)])
        np.testing.assert_allclose(u_grid, u_dense, rtol=0.0, atol=1e-7)
        x = x @ A.T + u_dense[:, 0] @ B.T
    assert compact
    # 40 agents: some step read the grid's cells (9 per agent's 3 x 3 cells < n places); the 16 of
    # blocks_swap share cells, so every agent is read and only the slots are compacted.
    assert grid_used or scene != "circle"
