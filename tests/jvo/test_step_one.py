"""The exact first-step problem (`jvo.step_one`) against brute force and SCIP."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import bnb
import jvo
from jvo.fallback import first_step_rows
from jvo.step_one import PlanarRows, feasible_point, least_penetration

from ..bnb.bnb_references import scip_big_m

_GRID = np.linspace(-1.0, 1.0, 401)  # spacing h = 0.005
_POINTS = np.stack(np.meshgrid(_GRID, _GRID), -1).reshape(-1, 2)
_TOL = 1e-9  # `feasible_point`'s tolerance: a returned point may miss a row by this much


@st.composite
def planar_rows(draw):
    """Random groups of 1–3 unit-normal rows in the box [-1, 1]², plus up to two always-on rows."""
    n_groups = draw(st.integers(1, 6))
    sizes = [draw(st.integers(1, 3)) for _ in range(n_groups)]
    R = sum(sizes)
    angles = np.array(draw(st.lists(st.floats(0, 2 * np.pi), min_size=R, max_size=R)))
    b = np.array(draw(st.lists(st.floats(-1.2, 1.2), min_size=R, max_size=R)))
    K = draw(st.integers(0, 2))
    c_angles = np.array(draw(st.lists(st.floats(0, 2 * np.pi), min_size=K, max_size=K)))
    C = np.stack([np.cos(c_angles), np.sin(c_angles)], 1).reshape(K, 2)
    cl = np.array(draw(st.lists(st.floats(-1.0, 0.3), min_size=K, max_size=K)))
    return PlanarRows(
        a=np.stack([np.cos(angles), np.sin(angles)], 1),
        b=b,
        ptr=np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64),
        C=C,
        cl=cl,
        cu=np.full(K, np.inf),
        lo=-np.ones(2),
        hi=np.ones(2),
    )


def _worst_penetration(
    rows: PlanarRows, points: np.ndarray, slack: float = 0.0, group_weights: np.ndarray | float = 1.0
) -> np.ndarray:
    """(P,) the worst group penetration (over ``group_weights`` (G,) when given) at each point,
    +inf where an always-on row fails by more than ``slack``."""
    pen = np.maximum(-(rows.group_margin(points) / group_weights).min(axis=1), 0.0)
    if rows.C.shape[0]:
        ok = np.all(points @ rows.C.T >= rows.cl - 1e-12 - slack, axis=1)
        pen = np.where(ok, pen, np.inf)
    return pen


@settings(deadline=None, max_examples=150, suppress_health_check=[HealthCheck.too_slow])
@given(rows=planar_rows())
def test_feasible_point_agrees_with_a_grid(rows):
    """A returned point satisfies every row; None only when no grid point is feasible."""
    pen = _worst_penetration(rows, _POINTS)
    u = feasible_point(rows)
    if u is None:
        assert not np.any(pen <= 0.0)
    else:
        assert np.all(u >= rows.lo - 1e-9) and np.all(u <= rows.hi + 1e-9)
        assert _worst_penetration(rows, u[None], slack=_TOL)[0] <= 1e-8


@settings(deadline=None, max_examples=150, suppress_health_check=[HealthCheck.too_slow])
@given(rows=planar_rows())
# Always-on rows meeting at 0.057°: the feasible sliver's corner is 1.7e-10 from the vertex the
# enumeration returns, inside the tolerance of `feasible_point` but not inside 1e-12.
@example(
    rows=PlanarRows(
        a=np.array([[np.cos(2.0), np.sin(2.0)], [1.0, 0.0], [1.0, 0.0], [1.0, 0.0]]),
        b=np.array([1.0, 0.0, 0.0, 0.0]),
        ptr=np.array([0, 1, 4]),
        C=np.array([[1.0, 0.0], [np.cos(0.001), np.sin(0.001)]]),
        cl=np.array([0.0, 0.001]),
        cu=np.full(2, np.inf),
        lo=-np.ones(2),
        hi=np.ones(2),
    )
)
def test_least_penetration_equals_a_brute_force_grid_search(rows):
    """t* ≤ the grid's best worst-penetration ≤ t* + h/√2: the normals are unit, so penetrations
    and always-on margins are 1-Lipschitz and the optimum is within h/√2 of a grid point (which
    may miss an always-on row by that much: the upper comparison allows it)."""
    h = _GRID[1] - _GRID[0]
    pen = _worst_penetration(rows, _POINTS)
    near = _worst_penetration(rows, _POINTS, slack=h / np.sqrt(2))
    if not np.isfinite(pen).any():
        return  # the always-on rows leave no grid point: nothing to compare
    try:
        t, u = least_penetration(rows, t_tol=1e-7)
    except ValueError:
        pytest.fail("least_penetration failed although some grid point meets the always-on rows")
    assert t <= pen.min() + 1e-6
    assert near.min() <= t + h / np.sqrt(2) + 1e-6
    assert _worst_penetration(rows, u[None], slack=_TOL)[0] <= t + 1e-6


def _dense_problems(seed: int, n: int = 5, count: int = 12, horizon: int = 6):
    """Agent problems of random crowded teams moving fast (many infeasible first steps)."""
    rng = np.random.default_rng(seed)
    scen = jvo.scenarios.antipodal_circle(n, 2.0, 0.2)
    # The paper's VO (responsibility 1): the reciprocal default leaves half as much of each
    # cone to avoid, and fewer of these first steps would be infeasible.
    planner = jvo.Planner(jvo.Params(horizon=horizon, responsibility=1.0), scen)
    out = []
    while len(out) < count:
        pos = rng.uniform(-1.2, 1.2, (n, 2))
        d = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + 9 * np.eye(n)
        if d.min() < 0.45:
            continue
        team = planner.team(np.concatenate([pos, rng.normal(0, 2.5, (n, 2))], 1))
        out.extend(planner.agent_problem(team, i) for i in range(n))
    return out


def test_first_step_rows_depend_on_the_first_input_only():
    prob = _dense_problems(1, count=1)[0]
    first = prob.group_step == 0
    rows = np.concatenate(
        [np.arange(prob.group_ptr[g], prob.group_ptr[g + 1]) for g in np.flatnonzero(first)]
    )
    assert np.all(prob.qp.A[prob.n_always + rows, 2:] == 0.0)


def test_the_step_one_check_never_declares_a_feasible_problem_infeasible():
    """Against SCIP on the big-M export: every problem the planar check calls infeasible is
    infeasible (SCIP and bnb agree), and the check catches several of them."""
    caught = 0
    for prob in _dense_problems(7, count=20):
        if feasible_point(first_step_rows(prob, 2)) is not None:
            continue
        ref = scip_big_m(prob.qp, M=1e4, time_limit=60.0)
        assert ref.status == "infeasible", ref.status
        assert bnb.solve(prob.qp, node_limit=2000).status is bnb.Status.INFEASIBLE
        caught += 1
    assert caught >= 3


@settings(deadline=None, max_examples=100, suppress_health_check=[HealthCheck.too_slow])
@given(rows=planar_rows(), data=st.data())
def test_weighted_least_penetration_equals_a_brute_force_grid_search(rows, data):
    """Per-group weights w_g > 0 (`least_penetration`'s ``weights``): t* minimises the worst
    ``penetration_g / w_g`` over the grid, to within the grid's resolution h/(√2 min w)."""
    G = rows.ptr.size - 1
    wg = np.array(data.draw(st.lists(st.floats(0.1, 4.0), min_size=G, max_size=G)))
    w = np.repeat(wg, np.diff(rows.ptr))
    h = _GRID[1] - _GRID[0]
    pen = _worst_penetration(rows, _POINTS, group_weights=wg)
    near = _worst_penetration(rows, _POINTS, slack=h / np.sqrt(2), group_weights=wg)
    if not np.isfinite(pen).any():
        return
    t, u = least_penetration(rows, weights=w, t_tol=1e-7)
    res = h / np.sqrt(2) / wg.min()
    assert t <= pen.min() + 1e-6
    assert near.min() <= t + res + 1e-6
    assert _worst_penetration(rows, u[None], slack=_TOL, group_weights=wg)[0] <= t + 1e-6


@settings(deadline=None, max_examples=100, suppress_health_check=[HealthCheck.too_slow])
@given(rows=planar_rows())
def test_least_penetration_keeps_the_rows_of_zero_weight(rows):
    """With the first group's rows at weight 0 (the polygons when the VOs are relaxed), t* is the
    grid optimum over the points where that group holds, and the answer keeps it."""
    first = np.arange(rows.ptr[0], rows.ptr[1])
    w = np.ones(rows.b.size)
    w[first] = 0.0
    h = _GRID[1] - _GRID[0]
    margin0 = (_POINTS @ rows.a[first].T - rows.b[first]).max(axis=1)
    pen = np.where(margin0 >= 0, _worst_penetration(rows, _POINTS), np.inf)
    near = np.where(
        margin0 >= -h / np.sqrt(2), _worst_penetration(rows, _POINTS, slack=h / np.sqrt(2)), np.inf
    )
    try:
        t, u = least_penetration(rows, weights=w, t_tol=1e-7)
    except ValueError:
        assert not np.isfinite(pen).any()
        return
    assert (u @ rows.a[first].T - rows.b[first]).max() >= -1e-8
    assert t <= pen.min() + 1e-6
    assert near.min() <= t + h / np.sqrt(2) + 1e-6


@settings(deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow])
@given(rows=planar_rows(), hint=st.tuples(st.floats(-1, 1), st.floats(-1, 1)))
def test_a_hint_that_holds_skips_the_enumeration(rows, hint):
    """A feasible hint is returned without enumerating the vertices; an infeasible one changes
    nothing: the answer is the enumeration's."""
    hint = np.array(hint)
    holds = (
        _worst_penetration(rows, hint[None], slack=_TOL)[0] <= _TOL
        and rows.hard_margin(hint[None])[0] >= -_TOL
    )
    calls = []

    class Counting(PlanarRows):
        def candidates(self, shift=0.0):
            calls.append(1)
            return super().candidates(shift)

    counted = Counting(**{f: getattr(rows, f) for f in ("a", "b", "ptr", "C", "cl", "cu", "lo", "hi")})
    u = feasible_point(counted, hints=hint[None])
    if holds:
        assert not calls and np.array_equal(u, np.clip(hint, rows.lo, rows.hi))
    else:
        ref = feasible_point(rows)
        assert calls and (u is None) == (ref is None)
