"""The batched JAX step against a per-agent numpy loop, vmap over runs, and the tightening."""

import numpy as np
import pytest
from scipy.stats import norm

import jvo
from jvo import _numpy_reference as ref
from jvo.problem import qp_matrices, team_problems
from jvo.risk import tightening

FIELDS = (
    "q",
    "const",
    "vel_lower",
    "vel_upper",
    "vo_normals",
    "vo_lower",
    "vo_backoff",
    "mask",
    "overlap",
    "ttc",
    "row_risk",
)


def _team_inputs(rng, n, spread=3.0, speed=3.0):
    states = np.concatenate([rng.normal(size=(n, 2)) * spread, rng.normal(size=(n, 2)) * speed], 1)
    refs = np.concatenate([rng.normal(size=(n, 2)) * spread, np.zeros((n, 2))], 1)
    radii = rng.uniform(0.1, 0.3, size=n)
    deltas = rng.uniform(0.01, 0.2, size=n)
    return states, refs, radii, deltas


@pytest.mark.parametrize(
    "params",
    [
        jvo.Params(horizon=6),
        jvo.Params.paper(horizon=5),
        jvo.Params(
            horizon=4,
            neighbours=jvo.Neighbours(rule="knn", k=2),
            vo_horizon=1.5,
            risk_allocation="neighbour",
        ),
        jvo.Params(horizon=3, neighbours=dict(rule="radius", radius=2.5)),
        jvo.Params(horizon=4, responsibility=0.5, vo_horizon=1.0),
    ],
    ids=["default", "paper", "knn-truncated", "radius", "reciprocal"],
)
def test_batched_step_equals_per_agent_loop(params):
    rng = np.random.default_rng(7)
    n = 5
    states, refs, radii, deltas = _team_inputs(rng, n)
    states[3, :2] = states[2, :2]  # coincident agents
    states[4, :2] = states[2, :2] + [0.05, 0.0]  # overlapping
    states[1, 2:] = [14.0, -12.0]  # beyond the speed bound
    team = team_problems(states, refs, radii, deltas, qp_matrices(params), params)
    for i in range(n):
        expected = ref.agent_arrays(states, refs, radii, deltas, params, i)
        for name in FIELDS:
            got = np.asarray(getattr(team, name))[i]
            if name in ("vo_normals", "vo_lower", "vo_backoff", "overlap", "ttc"):
                # Compare only real neighbours (the diagonal is computed but never used).
                keep = np.arange(n) != i
                got, want = got[keep], np.asarray(expected[name])[keep]
            else:
                want = expected[name]
            if got.dtype == bool:
                np.testing.assert_array_equal(got, want, err_msg=f"{name} of agent {i}")
            else:
                np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9, err_msg=f"{name} of agent {i}")


def test_vmap_over_runs_equals_stacking():
    params = jvo.Params(horizon=8)
    mats = qp_matrices(params)
    rng = np.random.default_rng(3)
    runs = [_team_inputs(rng, 4) for _ in range(5)]
    stacked = [np.stack(a) for a in zip(*runs, strict=True)]
    batched = team_problems(*stacked, mats, params)
    for b, run in enumerate(runs):
        single = team_problems(*run, mats, params)
        for name in FIELDS:
            np.testing.assert_allclose(
                np.asarray(getattr(batched, name))[b],
                np.asarray(getattr(single, name)),
                rtol=1e-12,
                atol=1e-12,
            )


def test_tightening_equals_normal_quantile_times_sigma():
    rng = np.random.default_rng(0)
    normals = rng.normal(size=(100, 2))
    L = rng.normal(size=(100, 2, 2))
    Sigma = L @ np.swapaxes(L, 1, 2)
    delta = rng.uniform(1e-4, 0.49, size=100)
    g = np.asarray(tightening(normals, Sigma, delta))
    sigma = np.sqrt(np.einsum("ni,nij,nj->n", normals, Sigma, normals))
    np.testing.assert_allclose(g, norm.ppf(1 - delta) * sigma, rtol=1e-10)


def test_tightening_vanishes_without_noise_and_grows_as_risk_falls():
    normals = np.array([[0.6, 0.8]] * 3)
    Sigma = np.array([np.diag([0.04, 0.09])] * 3)
    g = np.asarray(tightening(normals, Sigma, np.array([0.1, 0.01, 0.001])))
    assert np.all(np.diff(g) > 0)
    assert np.all(np.asarray(tightening(normals, np.zeros_like(Sigma), np.full(3, 0.01))) == 0)


def test_cost_data_reproduces_the_true_cost():
    params = jvo.Params(horizon=7)
    mats = qp_matrices(params)
    rng = np.random.default_rng(5)
    states, refs, radii, deltas = _team_inputs(rng, 3)
    team = team_problems(states, refs, radii, deltas, mats, params)
    U = rng.normal(size=(7, 2))
    H = np.asarray(mats.H)
    x, J = states[0].copy(), 0.0
    for k in range(7):
        J += U[k] @ params.R @ U[k]
        x = params.model.A @ x + params.model.B @ U[k]
        e = x - refs[0]
        J += e @ (params.Q if k < 6 else params.QN) @ e
    u = U.ravel()
    np.testing.assert_allclose(0.5 * u @ H @ u + np.asarray(team.q)[0] @ u + team.const[0], J, rtol=1e-11)


def test_an_agent_without_groups_gets_the_general_assembly():
    """`assemble`'s shortcut for an agent with no neighbour and no polygon in range gives the
    same problem, field by field, as the general path."""

    angles = np.linspace(0.0, 2 * np.pi, 6, endpoint=False)
    starts = 20.0 * np.stack([np.cos(angles), np.sin(angles)], 1)  # far apart: no neighbours
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    scen = jvo.scenarios.Scenario(
        starts, -starts, np.full(6, 0.2), obstacles=[square + [20.0, 2.5], square + [0.0, 50.0]]
    )
    planner = jvo.Planner(jvo.Params(horizon=6), scen)
    moving = scen.initial_states + np.concatenate([np.full((6, 2), 0.3), -0.1 * starts], 1)
    # The second step reuses each agent's checked problem with new vectors (`with_vectors`).
    for states in (scen.initial_states, moving):
        _check_without_groups(planner, planner.team(states))


def _check_without_groups(planner, team):
    from jvo import agent_problem as ap

    fast = [a for a in range(6) if not team.mask[a].any() and not team.obs_active[a].any()]
    assert fast, "the scene should give agents without groups"
    for a in fast:
        got = planner.agent_problem(team, a)
        want = ap._with_groups(team, a, planner._rows, np.flatnonzero(team.mask[a]))
        for name in ("P", "q", "A", "l", "u", "lb", "ub", "group_rows", "group_ptr", "always_on"):
            assert np.array_equal(getattr(got.qp, name), getattr(want.qp, name)), name
        assert got.qp.const == want.qp.const and got.qp.lambda_min == want.qp.lambda_min
        for name in (
            "group_neighbour",
            "group_obstacle",
            "group_step",
            "group_ptr",
            "backoff",
            "ttc",
            "row_side",
        ):
            g, w = getattr(got, name), getattr(want, name)
            assert g.shape == w.shape and np.array_equal(g, w) and g.dtype.kind == w.dtype.kind, name
        assert (got.n_always, got.overlaps) == (want.n_always, want.overlaps)
        assert np.array_equal(ap.stop_groups(got), ap.stop_groups(want))
