"""Polygon obstacles: edge and corner rows against an independent distance computation, the tightening, the
group filter, the planner's optimum against SCIP, and a Monte-Carlo check of the chance constraint."""

import functools

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull
from scipy.stats import norm

import bnb
import jvo
from jvo import obstacles as obs
from jvo.problem import stop_gain

SQUARE = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


def _polygon(seed: int, n_points: int = 7) -> np.ndarray:
    pts = np.random.default_rng(seed).uniform(-1.5, 1.5, size=(n_points, 2))
    return pts[ConvexHull(pts).vertices]  # scipy returns 2-D hulls counter-clockwise


def _still_team(points, poly, radius, epsilon=0.01, W=1e-16):
    """Team arrays for agents at rest at ``points`` with (almost) no noise: rows hold at U = 0
    exactly when the position clears an inflated edge."""
    n = len(points)
    params = jvo.Params(horizon=3, W=np.full(4, W), P=np.full(4, W), epsilon=epsilon)
    starts = np.array(points)
    scen = jvo.Scenario.__new__(jvo.Scenario)  # positions may lie inside: bypass start validation
    object.__setattr__(scen, "starts", starts)
    for name, value in dict(
        goals=starts + 50.0,
        radii=np.full(n, radius),
        obstacles=(poly,),
        deltas=None,
        epsilons=None,
        planner={},
        noise=1.0,
        name="t",
        duration=1.0,
        description="",
    ).items():
        object.__setattr__(scen, name, value)
    planner = jvo.Planner(params, scen)
    states = np.concatenate([starts, np.zeros_like(starts)], axis=1)
    return planner, planner.team(states)


def _exterior_cos(poly):
    """cos θ_v of every vertex's exterior angle, from the edge directions (not `halfplanes`)."""
    e = np.roll(poly, -1, axis=0) - poly
    t = e / np.linalg.norm(e, axis=1, keepdims=True)
    return np.sum(np.roll(t, 1, axis=0) * t, axis=1)  # t_{v-1} · t_v = a_{v-1} · a_v


def _cone_point(poly, v, frac, dist):
    """``poly[v] + dist·u``, u in vertex v's normal cone at fraction ``frac`` ∈ [0, 1] of the way
    from the outward normal of edge v-1 to that of edge v."""
    e = np.roll(poly, -1, axis=0) - poly
    ang = np.arctan2(-e[:, 0], e[:, 1])  # outward normal angles (e rotated by -π/2)
    a0 = ang[v - 1]
    a1 = a0 + np.mod(ang[v] - a0, 2 * np.pi)
    phi = a0 + frac * (a1 - a0)
    return poly[v] + dist * np.array([np.cos(phi), np.sin(phi)])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), radius=st.floats(0.0, 0.5))
def test_rows_agree_with_an_independent_distance(seed, radius):
    poly = obs.check_polygon(_polygon(seed))
    rng = np.random.default_rng(seed + 1)
    r = max(radius, 1e-6)
    # Uniform points, and points in the corners' bands (distance r … 1.5 r, any cone direction).
    band = [
        _cone_point(poly, int(rng.integers(len(poly))), rng.uniform(), rng.uniform(r, 1.5 * r))
        for _ in range(40)
    ]
    pts = np.concatenate([rng.uniform(-3.0, 3.0, size=(40, 2)), band])
    _, team = _still_team(pts, poly, r)
    valid = team.obs_valid[0]
    m = len(poly)
    E = valid.size
    assert E == 2 * m and valid.all()  # one polygon: m edge rows, then m corner rows
    clear_rows = np.any(valid & (team.obs_lower[:, 0, 0] <= 1e-12), axis=1)  # (n,) U = 0 feasible
    sd = obs.signed_distance(pts, poly)
    # The planner's rows are `row_clearance`'s (away from ties; W = 1e-16 leaves a tiny back-off).
    rc = obs.row_clearance(pts, poly, r)
    assert np.all(clear_rows[rc > 1e-6]) and not np.any(clear_rows[rc < -1e-6])  # back-off ~1e-7
    # Rows hold ⇒ the disc is clear (a supporting line separates them) ...
    assert np.all(sd[clear_rows] >= r - 1e-9)
    # ... and far enough out they must hold: with corner rows the uncovered band ends at
    # r / cos(θ/4), θ the exterior angle at a vertex (r / cos(θ/2) with edge rows only).
    cos_half = np.sqrt((1.0 + _exterior_cos(poly)) / 2.0)
    cos_quarter = np.sqrt((1.0 + cos_half) / 2.0)
    np.testing.assert_allclose(obs.band_limit(poly, r), r / cos_quarter, rtol=1e-12)
    np.testing.assert_allclose(obs.band_limit(poly, r, corners=False), r / cos_half, rtol=1e-12)
    far = sd >= r / cos_quarter.min() + 1e-12
    assert np.all(rc[far] >= 0.0)
    assert np.all(clear_rows[sd >= r / cos_quarter.min() + 1e-6])  # beyond the tiny back-off
    # Edge rows only (the square cut): sound, and complete beyond r / cos(θ_max/2).
    rc_edges = obs.row_clearance(pts, poly, r, corners=False)
    assert np.all(sd[rc_edges >= 0.0] >= r - 1e-9)
    assert np.all(rc_edges[sd >= r / cos_half.min() + 1e-9] >= 0.0)
    assert np.all(rc >= rc_edges)  # the corner rows only add
    # Inside the polygon no row can hold.
    assert not np.any(clear_rows[sd < 0])


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    radius=st.floats(1e-3, 0.5),
    frac=st.floats(0.0, 1.0),
    scale=st.floats(0.9, 1.1),
    vertex=st.integers(0, 20),
)
def test_corner_band_ends_at_r_over_cos_quarter_angle(seed, radius, frac, scale, vertex):
    """A point whose nearest polygon point is vertex v, at distance ≥ r / cos(θ_v/4), satisfies
    some row; a clear point that satisfies no row is within r / cos(θ_max/4) < √2 r."""
    poly = obs.check_polygon(_polygon(seed))
    v = vertex % len(poly)
    theta = np.arccos(np.clip(_exterior_cos(poly)[v], -1.0, 1.0))
    bound = radius / np.cos(theta / 4.0)
    p = _cone_point(poly, v, frac, scale * bound)
    sd = obs.signed_distance(p, poly)
    assert sd == pytest.approx(scale * bound, rel=1e-9)  # v is the nearest point
    rc = obs.row_clearance(p, poly, radius)
    if scale >= 1.0 + 1e-9:
        assert rc >= 0.0
    if rc < 0.0:
        assert sd < obs.band_limit(poly, radius).max() < np.sqrt(2.0) * radius


def _along(line_normal, towards):
    """Unit direction of a line with unit normal ``line_normal``, on the side of ``towards``."""
    t = np.array([-line_normal[1], line_normal[0]])
    return t if np.dot(t, towards) > 0.0 else -t


@pytest.mark.parametrize("m", [3, 4, 5, 8])
def test_worst_uncovered_point_is_where_a_corner_row_meets_an_edge_row(m):
    """The exact band, with long edges (no third row interferes): the chamfered outline's vertices
    are the corner/edge line intersections v + r b_v + r tan(θ/4) w = v + r a_n + r tan(θ/4) t
    (w along the corner line towards a_n, t along edge n out past v), at distance r / cos(θ/4)
    from v, and the clear points just inside them satisfy no row."""
    rng = np.random.default_rng(m)
    ang = np.sort(rng.uniform(0, 2 * np.pi, m)) if m > 4 else 2 * np.pi * np.arange(m) / m + 0.3
    poly = obs.check_polygon(10.0 * np.stack([np.cos(ang), np.sin(ang)], axis=1))
    r = 0.3
    theta = np.arccos(np.clip(_exterior_cos(poly), -1.0, 1.0))
    bound = r / np.cos(theta / 4.0)
    outline = obs.inflated_outline(poly, r)
    assert outline.shape == (2 * m, 2)
    np.testing.assert_allclose(
        np.sort(obs.signed_distance(outline, poly)), np.sort(np.repeat(bound, 2)), rtol=1e-9
    )
    a, c = obs.halfplanes(poly)
    for v in range(m):
        b = a[m + v]
        for n in ((v - 1) % m, v):  # the two edges meeting at v
            q = poly[v] + r * b + r * np.tan(theta[v] / 4.0) * _along(b, a[n])
            q_edge = poly[v] + r * a[n] + r * np.tan(theta[v] / 4.0) * _along(a[n], b)
            np.testing.assert_allclose(q_edge, q, atol=1e-12)
            assert np.dot(a[n], q) - c[n] == pytest.approx(r, abs=1e-12)  # on the edge row
            assert np.dot(b, q) - c[m + v] == pytest.approx(r, abs=1e-12)  # and the corner row
            assert np.linalg.norm(q - poly[v]) == pytest.approx(bound[v], rel=1e-12)
            assert np.min(np.linalg.norm(outline - q, axis=1)) < 1e-9
            # Just inside (towards v): clear by r / cos(θ/4) − 1e-7, yet no row holds.
            inner = q - 1e-7 * (q - poly[v]) / bound[v]
            assert obs.row_clearance(inner, poly, r) < 0.0
            assert obs.signed_distance(inner, poly) == pytest.approx(bound[v] - 1e-7, abs=1e-12)
    assert bound.max() < np.sqrt(2.0) * r
    # Edge rows alone leave the square corners, r / cos(θ/2) out.
    square_cut = obs.signed_distance(obs.inflated_outline(poly, r, corners=False), poly)
    np.testing.assert_allclose(np.sort(square_cut), np.sort(r / np.cos(theta / 2.0)), rtol=1e-9)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), radius=st.floats(0.01, 2.0), corners=st.booleans())
def test_inflated_outline_is_where_no_row_holds(seed, radius, corners):
    """`inflated_outline` (what `jvo.plot` draws) bounds exactly the centres no row accepts, also
    for radii large against the edges, where chamfers cut whole edges away."""
    poly = obs.check_polygon(_polygon(seed, n_points=12))
    outline = obs.inflated_outline(poly, radius, corners=corners)
    pts = np.random.default_rng(seed).uniform(-4.0, 4.0, size=(400, 2))
    rc = obs.row_clearance(pts, poly, radius, corners=corners)
    inside = obs.signed_distance(pts, outline) < 0.0
    sure = np.abs(rc) > 1e-9
    np.testing.assert_array_equal(inside[sure], rc[sure] < 0.0)
    assert np.all(np.abs(obs.row_clearance(outline, poly, radius, corners=corners)) < 1e-9)


def test_pack_puts_edges_first_and_counts_them_for_the_risk():
    tri = np.array([[2.0, 0.0], [3.0, 0.0], [2.5, 1.0]])
    normals, offsets, valid = obs.pack([SQUARE, tri])
    assert normals.shape == (2, 8, 2) and offsets.shape == (2, 8)
    np.testing.assert_array_equal(valid[1], [1, 1, 1, 0, 1, 1, 1, 0])
    a, c = obs.halfplanes(tri)
    np.testing.assert_allclose(normals[1, valid[1]], a)
    np.testing.assert_allclose(offsets[1, valid[1]], c)
    assert np.all(normals[~valid] == 0.0) and np.all(offsets[~valid] == 0.0)
    n_e, _, v_e = obs.pack([SQUARE, tri], corners=False)  # same layout, corner columns padding
    assert v_e.shape == (2, 8) and not v_e[:, 4:].any()
    np.testing.assert_array_equal(v_e.sum(axis=1), [4, 3])
    np.testing.assert_allclose(n_e[1, :3], a[:3])
    # The planner's risk share is per edge (m_o), not per row (2 m_o).
    scen = jvo.Scenario(starts=[[0.0, 3.0]], goals=[[5.0, 5.0]], radii=0.2, obstacles=(SQUARE, tri))
    team = jvo.Planner(jvo.Params(horizon=3, epsilon=0.01), scen).team(scen.initial_states)
    np.testing.assert_allclose(team.obs_risk[0], [0.01 / (4 * 2), 0.01 / (3 * 2)])


def test_start_on_a_corner_diagonal_is_accepted_and_meets_the_corner_row():
    """r + 0.01 m from the corner along its bisector: clear, every square-cut row fails (the old
    loader accepted a start the planner could never keep), and now the corner row holds."""
    r = 0.2
    start = np.array([1.0, 1.0]) + (r + 0.01) / np.sqrt(2.0)
    assert obs.row_clearance(start, SQUARE, r, corners=False) < 0.0
    assert obs.row_clearance(start, SQUARE, r) == pytest.approx(0.01)
    scen = jvo.Scenario(starts=[start], goals=[[5.0, 5.0]], radii=r, obstacles=(SQUARE,))
    team = jvo.Planner(jvo.Params(horizon=5), scen).team(scen.initial_states)
    geom = team.obs_lower[0, :, 0] - team.obs_backoff[0, :, 0]  # (N, E): ≤ 0 ⇔ holds at u = 0
    a, _ = obs.halfplanes(SQUARE)
    corner = 4 + 2  # the corner row of vertex 2 = (1, 1)
    np.testing.assert_allclose(a[corner], [np.sqrt(0.5), np.sqrt(0.5)])
    np.testing.assert_allclose(geom[:, corner], -0.01, atol=1e-12)
    assert np.all(geom[:, :4] > 0.0)  # no edge row


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    radius=st.floats(0.05, 0.4),
    frac=st.floats(0.0, 1.0),
    scale=st.floats(0.95, 1.6),
    vertex=st.integers(0, 20),
)
@example(seed=0, radius=0.25, frac=0.0, scale=1.0, vertex=0)  # touching: -1e-17 m by round-off
def test_loader_accepts_exactly_the_starts_an_agent_at_rest_can_keep(seed, radius, frac, scale, vertex):
    """A start by a random polygon's corner: the loader rejects it exactly when no row holds; if it
    accepts it, u = 0 satisfies some untightened row of every (step, polygon) group."""
    poly = obs.check_polygon(_polygon(seed))
    start = _cone_point(poly, vertex % len(poly), frac, scale * radius)
    try:
        scen = jvo.Scenario(starts=[start], goals=[[5.0, 5.0]], radii=radius, obstacles=(poly,))
    except jvo.ScenarioError as err:
        assert obs.row_clearance(start, poly, radius) < 0.0, err  # inside, or in the band
        return
    assert obs.row_clearance(start, poly, radius) >= 0.0
    assert obs.signed_distance(start, poly) >= radius - 1e-12
    team = jvo.Planner(jvo.Params(horizon=5), scen).team(scen.initial_states)
    geom = team.obs_lower[0] - team.obs_backoff[0]  # (N, O, E): row value needed at u = 0
    ok = np.any(team.obs_valid[None] & (geom <= 1e-12), axis=-1)  # (N, O)
    assert ok.all()


def test_tightening_is_zero_without_noise_and_grows_as_epsilon_falls():
    pts = np.array([[3.0, 0.2]])
    _, quiet = _still_team(pts, SQUARE, 0.2, W=0.0)
    assert np.all(quiet.obs_backoff == 0.0)
    backoffs = []
    for eps in (0.1, 0.01, 0.001):
        planner, team = _still_team(pts, SQUARE, 0.2, epsilon=eps, W=1e-3)
        Sp = np.asarray(planner.mats.SigmaP)  # (N, 2, 2)
        a, _ = obs.halfplanes(SQUARE)  # 4 edge rows, then 4 corner rows
        z = norm.ppf(1.0 - eps / (4 * 1))  # ε_on = ε / (m_o · |obstacles|), m_o = 4 edges
        expected = z * np.sqrt(np.einsum("ed,kdf,ef->ke", a, Sp, a))
        np.testing.assert_allclose(team.obs_backoff[0, :, 0], expected, rtol=1e-10)
        np.testing.assert_allclose(team.obs_risk[0], eps / 4)
        backoffs.append(team.obs_backoff[0])
    assert np.all(backoffs[0] < backoffs[1]) and np.all(backoffs[1] < backoffs[2])
    assert np.all(np.diff(backoffs[2], axis=0) > 0)  # and with the step, as Σp_k grows


def test_inactive_groups_hold_for_every_input_in_the_box():
    rng = np.random.default_rng(3)
    params = jvo.Params(horizon=8)
    scen = jvo.Scenario(
        starts=[[-6.0, 0.0], [0.0, -1.6], [3.0, 3.0]],
        goals=[[6, 0], [0, 5], [-3, -3]],
        radii=0.2,
        obstacles=(SQUARE,),
    )
    planner = jvo.Planner(params, scen)
    states = np.concatenate([scen.starts, rng.normal(0, 2.0, (3, 2))], axis=1)
    team = planner.team(states)
    assert team.obs_active.any() and (~team.obs_active).any()
    LpSu = np.asarray(planner.mats.LpSu)
    for _ in range(200):
        U = rng.choice([-params.u_max, params.u_max], size=LpSu.shape[-1]) * rng.uniform(0, 1)
        for i in range(3):
            for k in np.flatnonzero(~team.obs_active[i, :, 0]):
                rows = team.obs_normals[0] @ (LpSu[k] @ U)
                assert np.any(rows >= team.obs_lower[i, k, 0] - 1e-9)


pyscipopt = pytest.importorskip("pyscipopt")


def test_plan_with_obstacles_is_optimal_against_scip():
    from tests.bnb.bnb_references import scip_big_m

    params = jvo.Params(horizon=6)
    wall = np.array([[0.5, -0.3], [1.5, -0.3], [1.5, 0.3], [0.5, 0.3]])
    tri = np.array([[-1.0, 0.8], [0.0, 0.8], [-0.5, 1.6]])
    scen = jvo.Scenario(
        starts=[[-0.5, 0.0], [2.5, 0.5], [0.0, -1.5]],
        goals=[[2.5, 0.0], [-1.0, 0.0], [0.0, 2.5]],
        radii=0.2,
        obstacles=(wall, tri),
    )
    planner = jvo.Planner(params, scen)
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(15):
        states = np.concatenate([scen.starts + rng.normal(0, 0.1, (3, 2)), rng.normal(0, 2.0, (3, 2))], 1)
        team = planner.team(states)
        for agent in range(3):
            prob = planner.agent_problem(team, agent)
            if not np.any(prob.group_obstacle >= 0):
                continue
            sol = bnb.solve(prob.qp)
            if sol.status == bnb.Status.INFEASIBLE:
                continue
            assert sol.status == bnb.Status.OPTIMAL
            ref = scip_big_m(prob.qp, M=1e4, time_limit=120.0)
            assert ref.status == "optimal"
            assert sol.objective == pytest.approx(ref.objective, rel=1e-6, abs=1e-6)
            checked += 1
        if checked >= 8:
            break
    assert checked >= 8


def test_corridor_plan_meets_each_allocated_edge_risk_by_monte_carlo():
    """Sample the open-loop noise of one corridor plan: every chosen (tightened) edge is violated
    with frequency ≤ its ε_on, up to a 99.9 % binomial upper confidence bound."""
    scen = jvo.scenarios.load("scenarios/corridor.toml")
    params = scen.params(jvo.Params(horizon=20, solver=jvo.SolverOptions(time_budget=60.0, time_limit=30.0)))
    planner = jvo.Planner(params, scen)
    # Mid-way to the corridor, moving towards it: many active polygon groups.
    x0 = np.array([[scen.starts[0, 0], 2.0, 0.0, 3.0]])
    plan = planner.plan(x0, 0)
    assert not plan.stats.soft
    team = planner.team(x0)
    prob = planner.agent_problem(team, 0)
    poly_groups = np.flatnonzero(prob.group_obstacle >= 0)
    assert poly_groups.size >= 10
    m = params.model
    rng = np.random.default_rng(0)
    S = 200_000
    x = x0[0] + rng.multivariate_normal(np.zeros(4), params.P, size=S)
    U = plan.u
    pos = np.empty((params.horizon, S, 2))
    for k in range(params.horizon):
        x = x @ m.A.T + U[k] @ m.B.T + rng.multivariate_normal(np.zeros(4), params.W, size=S)
        pos[k] = x[:, :2]
    U_flat = U.ravel()
    binding = 0
    for g in poly_groups:
        o, k = prob.group_obstacle[g], prob.group_step[g]
        edge = plan.sides[g]
        a, c = obs.halfplanes(scen.obstacles[o])
        violated = pos[k] @ a[edge] < c[edge] + scen.radii[0]  # the untightened chance event
        eps_on = team.obs_risk[0, o]
        freq = violated.mean()
        half = 3.5 * np.sqrt(eps_on * (1 - eps_on) / S)  # ≈ 99.98 % one-sided normal bound
        assert freq <= eps_on + half, (o, k, edge, freq, eps_on)
        row = prob.n_always + prob.group_ptr[g] + edge
        if abs(prob.qp.A[row] @ U_flat - prob.qp.l[row]) < 1e-6:
            # A binding row is tightened exactly, not just conservatively: frequency ≈ ε_on.
            binding += 1
            assert abs(freq - eps_on) <= half, (o, k, edge, freq, eps_on)
    assert binding >= 1


def test_fallback_keeps_polygon_geometry_and_only_drops_its_tightening():
    """An agent at 5.5 m/s 1.6 m below a wall cannot keep the wall's tightened margins: the
    fallback keeps the inflated geometry at every step (level 1 before everything else) and
    gives up only tightening, whose shortfall it reports in metres. (Positions only: with the
    stop-point rows that speed is already a level-1 failure, see the next test.)"""
    wall = np.array([[-30.0, 4.0], [30.0, 4.0], [30.0, 6.0], [-30.0, 6.0]])
    scen = jvo.Scenario(starts=[[0.0, 0.0]], goals=[[0.0, 3.0]], radii=[0.2], obstacles=(wall,))
    params = jvo.Params(
        horizon=20, epsilon=0.01, stop_point=False, solver=jvo.SolverOptions(time_budget=60.0)
    )
    planner = jvo.Planner(params, scen)
    x0 = np.array([[0.0, 2.23, 0.0, 5.5]])
    prob = planner.agent_problem(planner.team(x0), 0)
    assert bnb.solve(prob.qp).status == bnb.Status.INFEASIBLE
    plan = planner.plan(x0, 0)
    s = plan.stats
    assert s.soft and s.level == jvo.fallback.Level.GEOMETRY
    assert s.fallback.polygon_steps == params.horizon and s.fallback.polygon_penetration == 0.0
    U = plan.u.ravel()
    rows = prob.qp.A[prob.n_always :] @ U
    lower = prob.qp.l[prob.n_always :] - prob.backoff
    for g in range(prob.group_step.size):
        sl = slice(prob.group_ptr[g], prob.group_ptr[g + 1])
        assert np.any(rows[sl] >= lower[sl] - 1e-6), g
    # The plan's positions stay clear of the wall by the radius (independent distance).
    assert np.all(jvo.obstacles.signed_distance(plan.x[:, :2], wall) >= 0.2 - 1e-6)
    # Slacks: the shortfall from the tightened rows, no more than the tightening itself.
    assert 0.0 < s.max_slack <= prob.backoff.max() + 1e-9
    assert 0.0 <= s.first_slack <= s.max_slack
    hard = planner.plan(np.array([[0.0, 0.0, 0.0, 0.0]]), 0)
    # The hard plan misses no row: its slacks are zero to round-off (the active-set point lies on
    # its active rows, which A·x reproduces to a few ulps).
    assert not hard.stats.soft and hard.stats.first_slack <= 1e-12 and hard.stats.max_slack <= 1e-12
    assert hard.stats.level == jvo.fallback.Level.OPTIMAL


@pytest.mark.parametrize("y, speed", [(3.35, 2.0), (2.23, 5.5)])
def test_stop_point_rows_brake_before_the_wall_is_unavoidable(y, speed):
    """Heading for a wall faster than the stop-point certificate allows (`jvo.problem.stop_gain`):
    the fallback keeps every predicted position clear, accepts the least stop-point penetration,
    and brakes at full authority; closed loop without noise, the agent never touches the wall."""
    wall = np.array([[-30.0, 4.0], [30.0, 4.0], [30.0, 6.0], [-30.0, 6.0]])
    scen = jvo.Scenario(starts=[[0.0, y]], goals=[[0.0, 3.0]], radii=[0.2], obstacles=(wall,))
    params = jvo.Params(horizon=20, epsilon=0.01, solver=jvo.SolverOptions(time_budget=60.0))
    planner = jvo.Planner(params, scen)
    x0 = np.array([[0.0, y, 0.0, speed]])
    plan = planner.plan(x0, 0)
    s = plan.stats
    assert s.soft and s.level == jvo.fallback.Level.PENETRATION
    assert s.fallback.polygon_penetration == 0.0 and s.fallback.polygon_steps == params.horizon
    assert s.fallback.stop_penetration > 0.0
    assert plan.u[0, 1] == pytest.approx(-params.u_max)  # full braking away from the wall
    # The stop-point penetration is the least: no input in the box does better (grid search).
    team = planner.team(x0)
    c = float(team.stop_gain[0])
    grid = np.linspace(-10, 10, 401)
    u = np.stack(np.meshgrid(grid, grid), -1).reshape(-1, 2)
    v1 = x0[0, 2:] + params.tau * u
    p1 = x0[0, :2] + params.tau * x0[0, 2:] + 0.5 * params.tau**2 * u
    stop_y = p1[:, 1] + c * v1[:, 1]
    assert s.fallback.stop_penetration <= np.min(np.maximum(stop_y - 3.8, 0.0)) + 1e-6
    # Closed loop from that state, without noise: no penetration.
    x = x0.copy()
    A, B = params.model.A, params.model.B
    ys = []
    planner.reset()
    for _ in range(30):
        x = (A @ x[0] + B @ planner.plan(x, 0).u[0])[None]
        ys.append(x[0, 1])
    assert max(ys) <= 3.8 + 1e-9


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-10, 10),
    st.floats(-10, 10),
    st.floats(-10, 10),
    st.floats(-10, 10),
    st.floats(0, 2 * np.pi),
    st.floats(0.0, 3.0),
    st.floats(0.5, 20.0),
)
def test_stop_point_certifies_a_braking_manoeuvre(vx, vy, ux, uy, angle, offset, u_max):
    """`jvo.problem.stop_gain`'s claim, checked on the double integrator in closed form: if p_1
    and s_1 = p_1 + c v_1 clear a half-plane H, the braking law u = −v/(c̃ + τ/2),
    c̃ = |v_1|_∞/u_max + τ/2, stays in the box and keeps every later position, sampled and
    between samples, in H while the speed falls geometrically along v_1."""
    tau = 0.05
    a = np.array([np.cos(angle), np.sin(angle)])
    x = np.array([0.0, 0.0, vx, vy])
    c = float(stop_gain(np.max(np.abs(x[2:])), u_max, tau))
    u = np.clip([ux, uy], -u_max, u_max)
    p, v = x[:2] + tau * x[2:] + 0.5 * tau**2 * u, x[2:] + tau * u  # x_1
    b = min(a @ p, a @ (p + c * v)) - offset  # H = {a·p ≥ b} holds at p_1 and s_1
    c_tilde = np.max(np.abs(v)) / u_max + 0.5 * tau
    assert c_tilde <= c + 1e-12
    for _ in range(400):
        brake = -v / (c_tilde + 0.5 * tau)
        assert np.all(np.abs(brake) <= u_max * (1 + 1e-12))
        for s in np.linspace(0.0, tau, 5)[1:]:  # the path inside the step
            assert a @ (p + s * v + 0.5 * s**2 * brake) >= b - 1e-9
        p, v_next = p + tau * v + 0.5 * tau**2 * brake, v + tau * brake
        # v_next = f v with f = 1 − τ/(c̃ + τ/2) in [0, 1): the same direction, slower. (As a
        # product, v_next · v underflows to −1e-298 for |v| ~ 1e-141.)
        f = 1.0 - tau / (c_tilde + 0.5 * tau)
        assert 0.0 <= f < 1.0
        np.testing.assert_allclose(v_next, f * v, rtol=1e-12, atol=1e-15)
        v = v_next


def _square_clearance(points):
    """(P,) Euclidean distance of points (P, 2) [m] outside SQUARE = [−1, 1]² (closed form; 0 inside)."""
    out = np.maximum(np.abs(points) - 1.0, 0.0)
    return np.hypot(out[:, 0], out[:, 1])


@functools.cache
def _square_planner():
    scen = jvo.Scenario(starts=[[3.0, 0.0]], goals=[[-3.0, 0.5]], radii=[0.2], obstacles=(SQUARE,))
    return jvo.Planner(jvo.Params(horizon=20, solver=jvo.SolverOptions(time_budget=60.0)), scen)


@settings(max_examples=60, deadline=None)
@given(st.floats(0, 2 * np.pi), st.floats(0.0, 1.0), st.floats(0, 2 * np.pi), st.floats(0.0, 6.0))
def test_stop_rows_certify_braking_past_corners(pos_angle, gap, vel_angle, speed):
    """Every first input that the first step's polygon groups (positions and stop points) accept
    leaves a braking manoeuvre whose path, sampled and between samples, clears the square, also
    beside its corners. (A stop point beside the next edge round a corner certified a braking
    path through that corner: from (1.70, 0) at (−1.34, −2.68) m/s it cut 0.044 m deep.)"""
    planner = _square_planner()
    params, r = planner.params, 0.2
    tau, u_max = params.tau, params.u_max
    p0 = np.array([np.cos(pos_angle), np.sin(pos_angle)]) * (1.0 + r + gap) * np.sqrt(2.0)
    if _square_clearance(p0[None])[0] - r <= 1e-3:
        return
    v0 = speed * np.array([np.cos(vel_angle), np.sin(vel_angle)])
    prob = planner.agent_problem(planner.team(np.concatenate([p0, v0])[None]), 0)
    rows = jvo.fallback.first_step_rows(prob, 2, groups=(prob.group_step == 0) & (prob.group_obstacle >= 0))
    grid = np.linspace(-u_max, u_max, 41)
    u = np.stack(np.meshgrid(grid, grid), -1).reshape(-1, 2)
    ok = rows.hard_margin(u) >= 0.0
    if rows.ptr.size > 1:
        ok &= rows.group_margin(u).min(axis=1) >= 0.0
    u = u[ok]
    p = p0 + tau * v0 + 0.5 * tau**2 * u  # x_1 of every accepted input, shape: (P, 2)
    v = v0 + tau * u
    gain = np.max(np.abs(v), axis=1, keepdims=True) / u_max + 0.5 * tau  # c̃ of `stop_gain`
    points = [p]
    for _ in range(int(np.ceil(1.5 * speed / (u_max * tau))) + 40):
        brake = -v / (gain + 0.5 * tau)
        points += [p + s * v + 0.5 * s**2 * brake for s in tau * np.array([0.25, 0.5, 0.75, 1.0])]
        p, v = p + tau * v + 0.5 * tau**2 * brake, v + tau * brake
    worst = _square_clearance(np.concatenate(points)).min(initial=np.inf) - r
    assert worst >= -1e-9
