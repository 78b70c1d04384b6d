"""The visibility roadmap against dense sampling, convex-hull shortest paths and hand-made maps."""

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from jvo._errors import ScenarioError, StateError
from jvo.guidance import Roadmap, RouteStatus, segment_distance
from jvo.guidance._segments import clear, pack
from jvo.obstacles import signed_distance

coord = st.floats(-4.0, 4.0, allow_nan=False, allow_infinity=False)
point = st.tuples(coord, coord).map(np.array)


def square(cx, cy, h=1.0):
    return np.array([[cx - h, cy - h], [cx + h, cy - h], [cx + h, cy + h], [cx - h, cy + h]])


def random_convex(rng, centre, size):
    pts = centre + rng.uniform(-size, size, size=(rng.integers(3, 8), 2))
    return pts[ConvexHull(pts).vertices]  # counter-clockwise in 2-D


def sampled_clearance(a, b, polygons, k=2001):
    """Min over polygons of the signed distance at k points of the segment."""
    pts = a + np.linspace(0.0, 1.0, k)[:, None] * (b - a)
    return min(signed_distance(pts, p).min() for p in polygons)


def polyline_length(pts):
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def walk(pts, s):
    """The point at arc length s along a polyline (its end if shorter)."""
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    if s >= cum[-1]:
        return pts[-1]
    k = int(np.searchsorted(cum, s, side="right")) - 1
    return pts[k] + (s - cum[k]) / (cum[k + 1] - cum[k]) * (pts[k + 1] - pts[k])


def hull_detour(start, goal, polygon, c, k=2000):
    """Shortest path length from start to goal around one convex polygon grown by a disc c.

    When the straight segment is blocked and both ends are hull vertices of {start, goal, grown
    polygon}, the shortest path is the shorter of the two hull chains between them. The rounded
    corners are sampled densely (k points per corner arc).
    """
    v = np.asarray(polygon, float)
    e = np.roll(v, -1, axis=0) - v
    n = np.stack([e[:, 1], -e[:, 0]], 1) / np.linalg.norm(e, axis=1, keepdims=True)
    arcs = []
    for j in range(len(v)):
        a0 = np.arctan2(*n[j - 1][::-1])
        a1 = a0 + np.arctan2(n[j - 1, 0] * n[j, 1] - n[j - 1, 1] * n[j, 0], n[j - 1] @ n[j])
        ang = np.linspace(a0, a1, k)
        arcs.append(v[j] + c * np.stack([np.cos(ang), np.sin(ang)], 1))
    pts = np.concatenate([np.array([start, goal]), *arcs])
    hull = ConvexHull(pts).vertices  # CCW order
    pos = list(hull)
    assert 0 in pos and 1 in pos, "start and goal must be hull vertices"
    ring = pts[hull]
    i, j = pos.index(0), pos.index(1)
    seg = np.linalg.norm(np.roll(ring, -1, axis=0) - ring, axis=1)
    total = seg.sum()
    lo, hi = min(i, j), max(i, j)
    one_way = seg[lo:hi].sum()
    return min(one_way, total - one_way)


# --- the segment-polygon distance -------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), point, point)
@example(seed=0, a=np.zeros(2), b=np.array([0.0, 1.0590125236155818e-159]))  # |b − a|² subnormal
def test_segment_distance_matches_dense_sampling(seed, a, b):
    poly = random_convex(np.random.default_rng(seed), np.zeros(2), 2.0)
    got = segment_distance(a[None], b[None], [poly])[0, 0]
    k = 4001
    ref = max(sampled_clearance(a, b, [poly], k), 0.0)
    # the nearest sample is within half a spacing of the nearest point of the segment
    assert got <= ref + 1e-9
    assert got >= ref - np.linalg.norm(b - a) / (2 * (k - 1)) - 1e-9


def test_segment_distance_closed_forms():
    sq = square(0.5, 0.5, 0.5)  # the unit square
    a = np.array([[-1, 0.5], [0.5, 0.5], [-1, -1], [2, 2], [-1, 0.25], [2, 0], [2, 0]])
    b = np.array([[2, 0.5], [0.5, 0.5], [2, -1], [3, 3], [0.25, 0.25], [2, 0], [3, 1]])
    got = segment_distance(a, b, [sq, square(10, 10, 1)])
    np.testing.assert_allclose(got[:, 0], [0, 0, 1, np.sqrt(2), 0, 1, 1], atol=1e-12)
    assert got.shape == (7, 2) and np.all(got[:, 1] > 5)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_clear_agrees_with_the_exact_distance(seed):
    rng = np.random.default_rng(seed)
    polys = [random_convex(rng, rng.uniform(-4, 4, 2), 1.5) for _ in range(rng.integers(1, 5))]
    a, b = rng.uniform(-6, 6, (2, 300, 2))
    b[:20] = a[:20]  # points
    need = rng.uniform(0.0, 1.0, 300)
    d = segment_distance(a, b, polys).min(axis=1)
    got = clear(a, b, need, pack(polys))
    decided = np.abs(d - need) > 1e-9  # ties are rounding either way
    np.testing.assert_array_equal(got[decided], (d >= np.maximum(need, 1e-9))[decided])


# --- nodes ------------------------------------------------------------------------------------


def test_nodes_are_clear_by_the_margin():
    blocks = [square(0, 0), np.array([[3.0, -1.0], [5.0, 0.0], [3.5, 2.0]])]
    rm = Roadmap(blocks, [0.2, 0.2], [[8, 0], [-8, 0]], margin=0.15)
    d = np.stack([signed_distance(rm.nodes, p) for p in blocks])
    assert d.min() >= 0.35 - 1e-12
    # a right angle gets 3 nodes at 0.35 / cos(15°); the triangle's corners at most 1 / cos(15°) too
    assert np.sum(d[0] < 0.35 / np.cos(np.pi / 12) + 1e-12) == 12
    assert d.min(axis=0).max() <= 0.35 / np.cos(np.pi / 12) + 1e-12
    # touching blocks: no node in the seam between them
    rm2 = Roadmap([square(0, 0), square(2.1, 0)], [0.2], [[6, 0]])
    d2 = np.stack([signed_distance(rm2.nodes, p) for p in (square(0, 0), square(2.1, 0))])
    assert d2.min() >= 0.2 + 0.075 - 1e-12
    assert not np.any((np.abs(rm2.nodes[:, 0] - 1.05) < 0.2) & (np.abs(rm2.nodes[:, 1]) < 1))


# --- routes -----------------------------------------------------------------------------------


def test_without_obstacles_references_are_the_goals():
    rng = np.random.default_rng(0)
    goals = rng.normal(size=(5, 2))
    rm = Roadmap([], np.full(5, 0.2), goals)
    np.testing.assert_array_equal(rm.references(rng.normal(size=(5, 2)), 1.0), goals)
    route = rm.plan(2, [3.0, 3.0])
    assert route.status is RouteStatus.GOAL_VISIBLE
    np.testing.assert_array_equal(route.points, [[3.0, 3.0], goals[2]])


def test_single_block_detour_is_clear_and_shortest():
    r, margin = 0.2, 0.15
    block = square(0, 0)
    start, goal = np.array([-5.0, 0.3]), np.array([5.0, -0.2])
    rm = Roadmap([block], [r], [goal], margin=margin)
    route = rm.plan(0, start)
    assert route.status is RouteStatus.ROADMAP and len(route.points) >= 3
    np.testing.assert_array_equal(route.points[0], start)
    np.testing.assert_array_equal(route.points[-1], goal)
    for a, b in zip(route.points[:-1], route.points[1:], strict=True):
        assert sampled_clearance(a, b, [block]) >= r - 1e-9
    assert route.length == pytest.approx(polyline_length(route.points))
    ref = hull_detour(start, goal, block, r + margin)
    assert abs(route.length - ref) <= 0.01 * ref
    assert route.length >= hull_detour(start, goal, block, r) - 1e-9  # clear by r at least
    np.testing.assert_array_equal(rm.path(0, start), route.points)


def test_a_gap_between_four_blocks_is_shorter_than_around():
    r = 0.2
    blocks = [square(x, y) for x in (-2, 2) for y in (-2, 2)]  # 2 m gaps between the faces
    start, goal = np.array([-6.0, -6.0]), np.array([6.0, 6.0])
    rm = Roadmap(blocks, [r], [goal])
    route = rm.plan(0, start)
    pts = np.concatenate(
        [
            a + np.linspace(0, 1, 400)[:, None] * (b - a)
            for a, b in zip(route.points[:-1], route.points[1:], strict=True)
        ]
    )
    assert np.any(np.all(np.abs(pts) < 1.0, axis=1)), "the path does not cross the central gap"
    for a, b in zip(route.points[:-1], route.points[1:], strict=True):
        assert sampled_clearance(a, b, blocks) >= r - 1e-9
    field = np.concatenate(blocks)
    around = hull_detour(start, goal, field[ConvexHull(field).vertices], r + 0.15)
    assert route.length < around - 0.5
    # a bigger agent does not fit (2 m gap, 2 x (1.0 + 0.15) m): it goes around
    big = Roadmap(blocks, [1.0], [goal]).plan(0, start)
    pts = np.concatenate(
        [
            a + np.linspace(0, 1, 400)[:, None] * (b - a)
            for a, b in zip(big.points[:-1], big.points[1:], strict=True)
        ]
    )
    assert not np.any(np.all(np.abs(pts) < 1.0, axis=1))
    assert big.length == pytest.approx(
        hull_detour(start, goal, field[ConvexHull(field).vertices], 1.15), rel=0.01
    )


def test_references_lie_on_the_paths_at_the_lookahead():
    blocks = [square(x, y) for x in (-2, 2) for y in (-2, 2)]
    rng = np.random.default_rng(1)
    n = 40
    radii = rng.choice([0.1, 0.2, 0.3], n)
    goals = rng.uniform(-7, 7, (n, 2))
    pos = rng.uniform(-7, 7, (n, 2))
    for p in blocks:  # keep goals and positions out of the obstacles
        for x in (goals, pos):
            bad = signed_distance(x, p) < 0.5
            x[bad] = 7.5 * x[bad] / np.linalg.norm(x[bad], axis=1, keepdims=True)
    lookahead = rng.uniform(0.0, 6.0, n)
    rm = Roadmap(blocks, radii, goals)
    ref = rm.references(pos, lookahead)
    statuses = set()
    for i in range(n):
        route = rm.plan(i, pos[i])
        statuses.add(route.status)
        if route.status is RouteStatus.GOAL_VISIBLE:
            np.testing.assert_array_equal(ref[i], goals[i])
        else:
            np.testing.assert_allclose(ref[i], walk(route.points, lookahead[i]), atol=1e-9)
    assert RouteStatus.ROADMAP in statuses and RouteStatus.GOAL_VISIBLE in statuses
    # a scalar look-ahead is the same for every agent
    scalar = rm.references(pos, 2.5)
    np.testing.assert_array_equal(scalar, rm.references(pos, np.full(n, 2.5)))
    np.testing.assert_array_equal(rm.references(goals, 1.0), goals)


def test_positions_in_or_near_obstacles_get_an_answer():
    block = square(0, 0)
    rm = Roadmap([block], [0.2, 0.2, 0.2], [[5, 0], [5, 0], [0, 0]])
    # inside the margin band (0.25 m from the face) it still sees nodes with its own radius
    band = rm.plan(0, [-1.25, 0.0])
    assert band.status is RouteStatus.ROADMAP
    # overlapping the block (0.1 m from the face): nothing is clear, the nearest node is taken
    inside = rm.plan(1, [-1.1, 0.0])
    assert inside.status is RouteStatus.NEAREST_NODE
    d = np.linalg.norm(rm.nodes - [-1.1, 0.0], axis=1)
    np.testing.assert_array_equal(inside.points[1], rm.nodes[np.argmin(d)])
    for a, b in zip(inside.points[1:-1], inside.points[2:], strict=True):
        assert sampled_clearance(a, b, [block]) >= 0.2 - 1e-9
    # a goal inside the block: no node reaches it, straight line
    lost = rm.plan(2, [-5.0, 0.0])
    assert lost.status is RouteStatus.NO_PATH
    np.testing.assert_array_equal(lost.points, [[-5.0, 0.0], [0.0, 0.0]])
    ref = rm.references(np.array([[-1.25, 0.0], [-1.1, 0.0], [-5.0, 0.0]]), 1.0)
    assert np.all(np.isfinite(ref))
    np.testing.assert_array_equal(ref[2], [0.0, 0.0])


def test_bad_inputs_raise_library_errors():
    with pytest.raises(ScenarioError, match="goals"):
        Roadmap([], [0.2, 0.2], [[0, 0]])
    with pytest.raises(ScenarioError, match="clockwise"):
        Roadmap([square(0, 0)[::-1]], [0.2], [[0, 0]])
    with pytest.raises(ScenarioError, match="margin"):
        Roadmap([], [0.2], [[0, 0]], margin=-1.0)
    rm = Roadmap([square(0, 0)], [0.2], [[5, 0]])
    with pytest.raises(StateError):
        rm.references(np.array([[np.nan, 0.0]]), 1.0)
    with pytest.raises(StateError):
        rm.references(np.zeros((2, 2)), 1.0)
    with pytest.raises(ScenarioError, match="lookahead"):
        rm.references(np.array([[-5.0, 0.0]]), -1.0)
    with pytest.raises(ScenarioError, match="agent"):
        rm.plan(1, [0.0, 0.0])
    with pytest.raises(StateError):
        rm.plan(0, [0.0, 0.0, 0.0])


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_routes_among_random_polygons_are_clear_or_flagged(seed):
    rng = np.random.default_rng(seed)
    polys = [
        random_convex(rng, rng.uniform(-4, 4, 2), rng.uniform(0.5, 2.0)) for _ in range(rng.integers(2, 9))
    ]
    r = float(rng.uniform(0.05, 0.4))
    start, goal = rng.uniform(-7, 7, (2, 2))
    assume(min(signed_distance(np.array([start, goal]), p).min() for p in polys) >= r)
    rm = Roadmap(polys, [r], [goal])
    route = rm.plan(0, start)
    pts = route.points
    np.testing.assert_array_equal(pts[0], start)
    np.testing.assert_array_equal(pts[-1], goal)
    assert np.all(np.isfinite(pts)) and route.length >= np.linalg.norm(goal - start) - 1e-9
    checked = {
        RouteStatus.GOAL_VISIBLE: pts,
        RouteStatus.ROADMAP: pts,
        RouteStatus.NEAREST_NODE: pts[1:],
        RouteStatus.NO_PATH: pts[:0],
    }[route.status]
    if route.status is RouteStatus.NO_PATH:
        np.testing.assert_array_equal(pts, [start, goal])
    for a, b in zip(checked[:-1], checked[1:], strict=True):
        assert segment_distance(a[None], b[None], polys).min() >= r - 1e-9
        assert sampled_clearance(a, b, polys, 501) >= r - 1e-9
    ref = rm.references(start[None], 1.0)[0]
    assert np.all(np.isfinite(ref))
