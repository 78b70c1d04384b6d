"""The prioritised fallback (`jvo.fallback`): every level is the best possible given the levels
above it, checked level by level against an independent reference (a grid for the first step,
SCIP on separately built big-M problems for the prefixes and the cost)."""

from __future__ import annotations

import time

import numpy as np
import pytest

import bnb
import jvo
from jvo.fallback import Level, assess, fallback, first_step_rows
from jvo.step_one import feasible_point

from ..bnb.bnb_references import scip_big_m

N = 6
_BLOCK = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])


def _problems(with_block: bool, seed: int, want: int):
    """Hard-infeasible agent problems of random fast teams (around a block, or in the open)."""
    rng = np.random.default_rng(seed)
    n = 4
    obstacles = (_BLOCK,) if with_block else ()
    scen = jvo.Scenario(
        starts=[[-3, 0], [3, 0], [0, -3], [0, 3]],
        goals=[[3, 0], [-3, 0], [0, 3], [0, -3]],
        radii=0.2,
        obstacles=obstacles,
    )
    planner = jvo.Planner(jvo.Params(horizon=N), scen)
    out = []
    for _ in range(400):
        pos = rng.uniform(-1.6, 1.6, (n, 2))
        vel = rng.normal(0, 3.0, (n, 2))
        if with_block:  # near the block, some heading into it
            pos = np.sign(pos) * (0.75 + 0.5 * np.abs(pos) / 1.6)
            vel[:2] = (
                -pos[:2] / np.linalg.norm(pos[:2], axis=1, keepdims=True) * rng.uniform(3.0, 8.0, (2, 1))
            )
        d = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + 9 * np.eye(n)
        if d.min() < 0.45 or (with_block and np.any(jvo.obstacles.signed_distance(pos, _BLOCK) < 0.25)):
            continue
        states = np.concatenate([pos, vel], 1)
        team = planner.team(states)
        for i in range(n):
            prob = planner.agent_problem(team, i)
            if bnb.solve(prob.qp, node_limit=3000).status is bnb.Status.INFEASIBLE:
                out.append((prob, states[i]))
        if len(out) >= want:
            break
    return out[:want]


def _rows(prob):
    sizes = np.diff(prob.group_ptr)
    owner = np.repeat(np.arange(sizes.size), sizes)
    return owner, prob.group_step[owner], prob.group_obstacle[owner] >= 0


def _prefix_qp(prob, K1, K3, K4p, K4v, shift):
    """The prefix problem of levels (K1, K3, K4p, K4v), built here independently of
    `jvo.fallback`: polygon groups of steps < K1, VO groups of steps < K3, polygon rows tightened
    at steps < K4p and VO rows at steps < K4v (first step only when unshifted), the first step's
    rows relaxed by ``shift`` (R,)."""
    qp, na = prob.qp, prob.n_always
    owner, step, poly = _rows(prob)
    tight = qp.l[na:]
    geom = np.where(poly & (step == 0), tight, tight - prob.backoff)  # level 1 keeps step one's
    lower = np.where((step < np.where(poly, K4p, K4v)) & (shift == 0), tight, geom - shift)
    keep_group = np.where(prob.group_obstacle >= 0, prob.group_step < K1, prob.group_step < K3)
    rows = np.flatnonzero(keep_group[owner])
    groups = [na + np.flatnonzero(owner[rows] == g) for g in np.flatnonzero(keep_group)]
    return bnb.DisjunctiveQP(
        qp.P,
        qp.q,
        np.concatenate([qp.A[:na], qp.A[na + rows]]),
        np.concatenate([qp.l[:na], lower[rows]]),
        np.concatenate([qp.u[:na], qp.u[na + rows]]),
        groups,
        lb=qp.lb,
        ub=qp.ub,
        const=qp.const,
    )


def _feasible(qp) -> bool:
    ref = scip_big_m(qp, M=1e4, time_limit=60.0)
    assert ref.status in ("optimal", "infeasible"), ref.status
    return ref.status == "optimal"


def _grid_penetration(prob, lower, groups_mask, held=None, base=0.0, h=0.02):
    """Brute force over a grid of u_0: the least worst penetration of the first step's rows of
    the masked groups, with the ``held`` groups' rows relaxed by ``base`` (scalar or (R,)) holding;
    and the grid's resolution. A row's margin moves by at most |a_r| h/√2 between a point and its
    nearest grid point, so the held rows are checked that much looser and the resolution is the
    largest such move [m or m/s, the rows' units]."""
    grid = np.arange(-10.0, 10.0 + 1e-9, h)
    pts = np.stack(np.meshgrid(grid, grid), -1).reshape(-1, 2)
    rows = first_step_rows(prob, 2, lower=lower)
    first = np.flatnonzero(prob.group_step == 0)
    reach = np.linalg.norm(rows.a, axis=1) * h / np.sqrt(2)
    ok = rows.hard_margin(pts) >= -1e-9
    if held is not None:
        if np.ndim(base):
            base = base[np.repeat(prob.group_step == 0, np.diff(prob.group_ptr))]
        ok &= np.all(rows.group_margin(pts, base + reach)[:, held[first]] >= 0.0, axis=1)
    margins = rows.group_margin(pts)[:, groups_mask[first]]
    pen = np.maximum(-margins.min(axis=1, initial=np.inf), 0.0)
    return float(pen[ok].min()), float(reach.max())


@pytest.mark.parametrize("with_block", [False, True], ids=["open", "block"])
def test_each_level_is_the_best_given_the_levels_above(with_block):
    cases = _problems(with_block, seed=3, want=3)
    assert len(cases) == 3
    seen_poly = seen_stop = seen_vo = 0
    for prob, _ in cases:
        G = prob.group_step.size
        first_ok = feasible_point(first_step_rows(prob, 2)) is not None
        fb = fallback(
            prob,
            2,
            N,
            np.full(G, -1),
            time.perf_counter() + 600.0,
            5000,
            brake=np.zeros(2 * N),
            tight_first_feasible=first_ok,
        )
        rep = fb.report
        assert not rep.budget_out
        seen_poly += bool((prob.group_obstacle >= 0).any())
        owner, step, poly = _rows(prob)
        geom = np.where(poly & (step == 0), 0.0, -prob.backoff) + prob.qp.l[prob.n_always :]
        group_poly = prob.group_obstacle >= 0
        # Levels 1-2 at the first step: the least penetrations, against a grid (the grid's
        # resolution bounds the difference).
        stop = prob.group_stop if prob.group_stop is not None else np.zeros(G, bool)
        first_pos = group_poly & ~stop & (prob.group_step == 0)
        if group_poly.any():
            t1_grid, res = _grid_penetration(prob, geom, first_pos)
            assert rep.polygon_penetration <= t1_grid + 1e-6
            assert t1_grid <= rep.polygon_penetration + res
        if stop.any():  # the stop points' least penetration, the positions held at t1
            ts_grid, res = _grid_penetration(prob, geom, stop, held=first_pos, base=rep.polygon_penetration)
            assert rep.stop_penetration <= ts_grid + 1e-6
            assert ts_grid <= rep.stop_penetration + res
            seen_stop += 1
        poly_shift = np.where(stop[owner], rep.stop_penetration, rep.polygon_penetration)
        shift = np.where(step == 0, np.where(poly, poly_shift, fb.shift), 0.0)
        np.testing.assert_array_equal(fb.shift[step > 0], 0.0)
        np.testing.assert_allclose(fb.shift[poly], np.where(step[poly] == 0, poly_shift[poly], 0.0))
        vo_first = ~group_poly & (prob.group_step == 0)
        if rep.vo_steps >= 1 and vo_first.any():
            # Level 2: every VO row of the first step is relaxed by t_2 (plus a common extra when
            # the later polygon rows needed it), t_2 the least worst penetration of a grid with
            # the polygons held.
            held = group_poly & (prob.group_step == 0)
            t2_grid, res = _grid_penetration(prob, geom, vo_first, held, np.where(poly, poly_shift, 0.0))
            vo_rows = vo_first[owner]
            np.testing.assert_allclose(fb.shift[vo_rows], rep.vo_penetration)
            assert min(abs(rep.vo_penetration - t2_grid - e) for e in (0.0, 0.5, 2.0)) <= res + 1e-6
            seen_vo += rep.vo_penetration > 1e-6
        # Each prefix holds, and one step more does not (the levels above unchanged).
        K1, K3 = rep.polygon_steps, rep.vo_steps
        K4p, K4v = rep.polygon_tightened_steps, rep.vo_tightened_steps
        assert _feasible(_prefix_qp(prob, K1, K3, K4p, K4v, shift))
        if group_poly.any() and K1 < N:
            assert not _feasible(_prefix_qp(prob, K1 + 1, 0, 0, 0, shift))
        if 1 <= K3 < N:
            assert not _feasible(_prefix_qp(prob, K1, K3 + 1, 0, 0, shift))
        if group_poly.any() and K4p < K1:
            assert not _feasible(_prefix_qp(prob, K1, K3, K4p + 1, 0, shift))
        if first_ok and K4v < K3:
            assert not _feasible(_prefix_qp(prob, K1, K3, K4p, K4v + 1, shift))
        # The plan meets its prefix problem and is its optimum (level 5: the cost).
        sub = _prefix_qp(prob, K1, K3, K4p, K4v, shift)
        assert sub.violation(fb.U) <= 1e-6
        ref = scip_big_m(sub, M=1e4, time_limit=60.0)
        assert sub.objective(fb.U) == pytest.approx(ref.objective, rel=1e-5, abs=1e-6)
        # The recorded level agrees with the rows the plan meets.
        level = assess(prob, fb.U)[0]
        if max(rep.polygon_penetration, rep.stop_penetration) > 1e-6:
            assert level == Level.PENETRATION
        elif rep.vo_penetration > 1e-6:
            assert level == Level.POLYGONS
        assert level <= Level.GEOMETRY  # the hard problem is infeasible
    assert seen_poly == (3 if with_block else 0)
    assert seen_stop == (3 if with_block else 0)
    assert seen_vo >= 1  # some case had a first-step VO penetration to check


def test_the_planner_applies_the_fallback_with_the_reason_and_level():
    scen = jvo.scenarios.antipodal_circle(2, 1.0, 0.2)
    planner = jvo.Planner(jvo.Params(horizon=N), scen)
    states = np.array([[0.0, 0.0, 3.0, 0.0], [0.5, 0.0, -3.0, 0.0]])  # head-on at 6 m/s, 0.1 m gap
    plans = planner.plan_all(states)
    for plan in plans:
        s = plan.stats
        assert s.soft and plan.status.startswith("fallback:")
        assert s.ending in (jvo.planner.Ending.STEP_ONE, jvo.planner.Ending.INFEASIBLE)
        assert s.level <= Level.STEP_ONE and s.fallback is not None
        assert np.all(np.abs(plan.u) <= planner.params.u_max + 1e-9)
    # Both agents turn away from each other at full authority (the least-penetration input).
    assert plans[0].u[0, 0] < -5.0 and plans[1].u[0, 0] > 5.0


def test_an_expired_budget_still_gives_the_exact_first_step():
    prob, _ = _problems(False, seed=3, want=1)[0]
    fb = fallback(
        prob, 2, N, np.full(prob.group_step.size, -1), time.perf_counter() - 1.0, 100, brake=np.zeros(2 * N)
    )
    assert fb.report.budget_out and fb.report.checks == 0
    rows = first_step_rows(prob, 2, lower=prob.qp.l[prob.n_always :] - prob.backoff)
    assert rows.group_margin(fb.U[None, :2], fb.report.vo_penetration + 1e-6).min() >= -1e-9
