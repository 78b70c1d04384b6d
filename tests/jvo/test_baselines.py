"""The baselines: pure VO (exact, checked by ray–disc geometry and a brute-force grid), PB-MPC (its
linearisation is an inner approximation, checked by an independent distance computation), ORCA,
and every planner on the 2-agent head-on swap."""

import sys

import numpy as np
import pytest

import bnb
import jvo
from jvo import baselines
from jvo.baselines import ORCAPlanner, PBMPCPlanner, VOPlanner
from jvo.baselines.pbmpc import linearised_rows
from jvo.baselines.vo import team_velocity_obstacles, vo_problem


def _ray_clearance(p_i, v_i, p_j, v_j):
    """Smallest distance from p_j of the ray p_i + t (v_i − v_j), t ≥ 0 (relative motion)."""
    p = p_i - p_j
    w = v_i - v_j
    ww = w @ w
    t = 0.0 if ww == 0 else max(0.0, -(p @ w) / ww)
    return np.linalg.norm(p + t * w)


def _random_team(rng, n, spread=3.0, speed=1.0, radius=0.2):
    """n agents at random non-overlapping positions with random velocities."""
    pos = []
    while len(pos) < n:
        c = rng.uniform(-spread, spread, 2)
        if all(np.linalg.norm(c - q) > 2 * radius + 0.3 for q in pos):
            pos.append(c)
    vel = rng.uniform(-speed, speed, (n, 2))
    return np.concatenate([np.array(pos), vel], axis=1), np.full(n, radius)


def _grid_optimum(v_pref, states, radii, i, js, v_max, h):
    """Brute force: the grid velocity closest to v_pref whose relative ray misses every disc."""
    g = np.arange(-v_max, v_max + 1e-12, h)
    V = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    ok = np.ones(len(V), bool)
    for j in js:
        p = states[i, :2] - states[j, :2]
        W = V - states[j, 2:4]
        ww = np.maximum(np.sum(W * W, axis=1), 1e-300)
        t = np.maximum(0.0, -(W @ p) / ww)
        d = np.linalg.norm(p + t[:, None] * W, axis=1)
        ok &= d >= radii[i] + radii[j]
    cost = np.sum((V - v_pref) ** 2, axis=1)
    cost[~ok] = np.inf
    return float(np.sqrt(cost.min()))


@pytest.mark.parametrize("seed", range(4))
def test_vo_command_is_outside_every_vo_and_optimal(seed):
    rng = np.random.default_rng(seed)
    n, v_max = 4 + seed % 3, 2.0
    states, radii = _random_team(rng, n)
    normals, offsets, overlap = team_velocity_obstacles(states, radii)
    assert not overlap.any()
    for i in range(n):
        js = np.flatnonzero(np.arange(n) != i)
        # aim the preferred velocity into neighbour (i + 1)'s VO, so that every VO gets active
        j = (i + 1) % n
        aim = states[j, :2] - states[i, :2]
        v_pref = np.clip(states[j, 2:4] + 1.5 * aim / np.linalg.norm(aim), -v_max, v_max)
        sol = bnb.solve(vo_problem(v_pref, normals[i, js], offsets[i, js], v_max))
        assert sol.status == bnb.Status.OPTIMAL
        v = sol.x
        assert np.all(np.abs(v) <= v_max + 1e-9)
        for j in js:  # outside VO_ij, by the ray–disc test (not the half-planes)
            assert _ray_clearance(states[i, :2], v, states[j, :2], states[j, 2:4]) >= (
                radii[i] + radii[j] - 1e-5
            )
        d_opt = float(np.linalg.norm(v - v_pref))
        assert sol.objective == pytest.approx(d_opt**2, abs=1e-7)
        h = 0.01
        d_grid = _grid_optimum(v_pref, states, radii, i, js, v_max, h)
        assert d_opt <= d_grid + 1e-6  # no feasible grid point beats the B&B optimum
        assert d_grid <= d_opt + 2 * h  # and the grid finds one as good up to its spacing


def test_vo_soft_fallback_when_every_velocity_is_blocked():
    # Agent 0 boxed in by four touching-close neighbours moving at it: no exact VO-free command
    # inside a small speed box, so the soft problem answers with a slack and the step is soft.
    states = np.array(
        [[0, 0, 0, 0], [0.45, 0, -1, 0], [-0.45, 0, 1, 0], [0, 0.45, 0, -1], [0, -0.45, 0, 1]], float
    )
    scen = jvo.Scenario(starts=states[:, :2], goals=states[:, :2] + 1, radii=0.2)
    planner = VOPlanner(jvo.Params(v_max=0.5), scen, inflation=0.0)
    plan = planner.plan_all(states)[0]
    assert plan.stats.soft and plan.status.startswith("soft:")
    assert 0 < plan.stats.max_slack < np.inf
    assert np.all(np.abs(plan.command) <= 0.5 + 1e-9)


def test_vo_plan_realises_the_command():
    scen = jvo.scenarios.antipodal_circle(3, 2.0, 0.2)
    params = jvo.Params(horizon=5)
    states = np.array(scen.initial_states)
    states[:, 2:] = [[0.5, 0.0], [0.0, -0.3], [1.0, 1.0]]
    plans = VOPlanner(params, scen).plan_all(states)
    for s, plan in zip(states, plans, strict=True):
        np.testing.assert_allclose(plan.u[0], (plan.command - s[2:]) / params.tau)
        np.testing.assert_allclose(plan.x[0, 2:], plan.command)
        assert plan.u.shape == (5, 2) and plan.x.shape == (5, 4)
    clipped = VOPlanner(params, scen, realise="clipped").plan_all(states)
    for s, plan in zip(states, clipped, strict=True):
        assert np.all(np.abs(plan.u[0]) <= params.u_max + 1e-12)
        np.testing.assert_allclose(plan.x[0, 2:], s[2:] + params.tau * plan.u[0])


def _pbmpc_setup(seed, n=4, chance=False):
    rng = np.random.default_rng(100 + seed)
    states, radii = _random_team(rng, n, spread=1.5, speed=2.0)
    scen = jvo.Scenario(starts=states[:, :2], goals=rng.uniform(-3, 3, (n, 2)), radii=radii)
    params = jvo.Params(horizon=8)
    return params, scen, states, PBMPCPlanner(params, scen, chance=chance)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("chance", [False, True])
def test_pbmpc_linearisation_is_an_inner_approximation(seed, chance):
    params, scen, states, planner = _pbmpc_setup(seed, chance=chance)
    n, N, tau, d_safe = scen.n_agents, params.horizon, params.tau, 0.4
    plans = planner.plan_all(states)
    k = np.arange(1, N + 1)[:, None]
    pbar = states[:, None, :2] + k * tau * states[:, None, 2:4]  # neighbours' predictions
    mask = ~np.eye(n, dtype=bool)
    _, rows, lower, backoff = linearised_rows(
        states,
        planner._LpSu,
        planner._LpSx,
        d_safe,
        mask,
        np.full(n, 1.5) if chance else None,
        planner._SigmaP,
        tau,
    )
    rng = np.random.default_rng(seed)
    checked = 0
    for i, plan in enumerate(plans):
        candidates = [plan.u.ravel()] if not plan.stats.soft else []
        # random plans near the optimum: every one that satisfies the rows is checked too
        candidates += [plan.u.ravel() + rng.normal(0, 2.0, 2 * N) for _ in range(200)]
        for U in candidates:
            U = np.clip(U, -params.u_max, params.u_max)
            feasible = all(np.all(rows[i, j] @ U >= lower[i, j] - 1e-9) for j in range(n) if j != i)
            if not feasible:
                continue
            x = np.einsum("kxy,y->kx", planner._Sx, states[i]) + planner._Su @ U
            # independent distance computation from the rolled-out positions
            for j in range(n):
                if j != i:
                    dist = np.linalg.norm(x[:, :2] - pbar[j], axis=1)
                    assert np.all(dist >= d_safe + backoff[i, j] - 1e-6)
            checked += 1
    assert checked > 0
    if chance:
        assert np.all(backoff[mask] > 0)


def test_pbmpc_plans_satisfy_the_rows_and_share_the_cost_of_ours():
    params, scen, states, planner = _pbmpc_setup(0)
    plans = planner.plan_all(states)
    ours = jvo.Planner(params, scen)
    for i, plan in enumerate(plans):
        assert plan.status in ("optimal", "soft:optimal")
        U = plan.u.ravel()
        assert np.all(np.abs(U) <= params.u_max + 1e-9)
        prob = ours.agent_problem(ours.team(states), i).qp  # same cost: H, q, const
        assert plan.objective == pytest.approx(prob.objective(U), rel=1e-9, abs=1e-9)


def _swap(planner_name, **options):
    scen = jvo.scenarios.antipodal_circle(2, 2.0, 0.2, duration=2.5)
    params = jvo.Params(horizon=10)
    planner = jvo.registry.make_planner(planner_name, params, scen, **options)
    assert planner.name == planner_name
    run = jvo.simulate(scen, planner, steps=50, seed=1)
    return jvo.metrics.summarize(run, scen), run


@pytest.mark.parametrize(
    "name, options",
    [
        ("vo", {}),
        ("orca", {}),
        ("orca", {"perturb": 0.05}),
        # PB-MPC keeps d_safe = r_i + r_j by default (the paper's 0.4 m) and so grazes under noise;
        # with the 0.1 m margin every other planner has (VO inflation) it is safe.
        ("pbmpc", {"d_safe": 0.5}),
        ("pbmpc", {"chance": True}),
    ],
)
def test_head_on_swap_is_safe_and_reaches(name, options):
    m, run = _swap(name, **options)
    assert m["safe"], m["min_distance"]
    assert m["reached"]
    if name in ("vo", "orca"):
        assert run.commands is not None and m["command_smoothness"] is not None
    else:
        assert run.commands is None and m["command_smoothness"] is None


def test_make_and_errors(monkeypatch):
    scen = jvo.scenarios.antipodal_circle(2, 2.0, 0.2)
    params = jvo.Params(horizon=5)
    assert isinstance(baselines.make("vo", params, scen), VOPlanner)
    assert isinstance(jvo.registry.make_planner("pbmpc", params, scen), PBMPCPlanner)
    with pytest.raises(jvo.ParamsError, match="unknown baseline"):
        baselines.make("rvo", params, scen)
    with pytest.raises(jvo.ParamsError, match="realise"):
        VOPlanner(params, scen, realise="teleport")
    boxed = jvo.Scenario(
        starts=scen.starts,
        goals=scen.goals,
        radii=0.2,
        obstacles=[np.array([[-0.5, 1.0], [0.5, 1.0], [0.5, 2.0], [-0.5, 2.0]])],
    )
    for cls in (VOPlanner, PBMPCPlanner):
        with pytest.raises(jvo.ScenarioError, match="ignores static obstacles"):
            cls(params, boxed)
    monkeypatch.setitem(sys.modules, "pyrvo", None)
    with pytest.raises(jvo.JvoError, match=r"pip install 'jvo\[orca\]'"):
        ORCAPlanner(params, scen)


def test_orca_slides_along_an_obstacle():
    # The straight line passes 0.1 m from the square's edge, closer than the 0.2 m radius: RVO2's
    # obstacle lines make the agent slide along it. (Head-on into a face ORCA stops in front of
    # it, a local method's dead end, which is why this test grazes rather than blocks.)
    square = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    scen = jvo.Scenario(starts=[[-2.0, 0.6]], goals=[[2.0, 0.6]], radii=0.2, obstacles=[square])
    run = jvo.simulate(scen, ORCAPlanner(jvo.Params(horizon=10, v_max=2.0), scen), steps=80, seed=0)
    m = jvo.metrics.summarize(run, scen)
    assert m["obstacle_collisions"] == 0 and m["min_obstacle_clearance"] > 0.0
    assert m["reached"]
    assert run.states[:, 0, 1].max() > 0.7 - 1e-3  # it went round, not through


def test_pbmpc_soft_fallback_when_the_rows_cannot_hold():
    # 0.3 m apart at rest: reaching d_safe = 0.4 m within one step needs far more than u_max
    states = np.array([[0.0, 0, 0, 0], [0.3, 0, 0, 0]])
    scen = jvo.Scenario(starts=[[0.0, 0], [0.45, 0]], goals=[[2.0, 0], [-2.0, 0]], radii=0.1)
    params = jvo.Params(horizon=6)
    plans = PBMPCPlanner(params, scen).plan_all(states)
    for plan in plans:
        assert plan.status == "soft:optimal" and plan.stats.soft
        assert 0.05 < plan.stats.max_slack < 0.2
        assert np.all(np.abs(plan.u) <= params.u_max + 1e-9)
    assert plans[0].u[0, 0] < 0 < plans[1].u[0, 0]  # both push apart


def test_pbmpc_brakes_from_each_agents_own_state_when_no_qp_solves(monkeypatch):
    """The last resort, reached when no QP is solved: each agent's plan cancels its own
    velocity as fast as the box allows (checked by rolling the double integrator forward)."""
    states = np.array([[0.0, 0, 3.0, -1.0], [2.0, 0, -0.4, 0.2]])
    scen = jvo.Scenario(starts=states[:, :2], goals=[[2.0, 2.0], [-2.0, 2.0]], radii=0.1)
    params = jvo.Params(horizon=6)
    planner = PBMPCPlanner(params, scen)
    monkeypatch.setattr(planner, "_qp", lambda *a, **k: None)
    plans = planner.plan_all(states)
    A, B, Lv = params.model.A, params.model.B, params.model.Lv
    for plan, x0 in zip(plans, states, strict=True):
        assert plan.status == "soft:brake" and plan.stats.soft
        assert np.all(np.abs(plan.u) <= params.u_max + 1e-12)
        x, speeds = x0.copy(), [np.abs(Lv @ x0).max()]
        for u in plan.u:
            x = A @ x + B @ u
            speeds.append(np.abs(Lv @ x).max())
        assert np.all(np.diff(speeds) <= 1e-12) and speeds[-1] <= 1e-9  # stops, never speeds up
        # full braking on the axes still moving: u = -u_max·sign(v) until the last step
        first = plan.u[0]
        moving = np.abs(Lv @ x0) > params.u_max * params.tau
        assert np.allclose(np.abs(first[moving]), params.u_max)


@pytest.mark.slow
def test_paper_claims_on_the_4_and_6_agent_tasks():
    """README "Baselines": ours is smoother than pure VO (even after VO's commands go through the
    acceleration-limited double integrator) and keeps a larger minimum distance than PB-MPC."""
    params = jvo.Params(horizon=20)
    scen4 = jvo.scenarios.antipodal_circle(4, 4.0, 0.2)
    c4 = baselines.compare(scen4, ["ours", "vo"], params, seeds=(0, 1))
    for m_ours, m_vo in zip(c4.metrics["ours"], c4.metrics["vo"], strict=True):
        assert m_ours["safe"] and m_ours["reached"] and m_vo["reached"]
        tracked = m_vo["command_smoothness"]["tracked"]["mean_squared_jerk"]
        assert m_ours["mean_squared_jerk"] < tracked < m_vo["mean_squared_jerk"]
    scen6 = jvo.scenarios.antipodal_circle(6, 4.0, 0.2)
    c6 = baselines.compare(scen6, ["ours", "pbmpc"], params, seeds=(0, 1))
    for m_ours, m_pb in zip(c6.metrics["ours"], c6.metrics["pbmpc"], strict=True):
        assert m_ours["safe"] and m_ours["min_distance"] > m_pb["min_distance"]
