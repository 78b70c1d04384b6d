"""SPEC §9 metrics against brute-force references and hand-computed closed forms."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.path import Path as MplPath
from scipy.spatial import ConvexHull

from jvo import metrics
from jvo._errors import JvoError, ScenarioError, StateError
from jvo.scenarios import Scenario
from tests.jvo.helpers import make_run, swap_run

coord = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)
point = st.tuples(coord, coord).map(np.array)
DESIGN_KEYS = (
    "safe",
    "reached",
    "success",
    "min_distance",
    "min_obstacle_clearance",
    "mean_squared_jerk",
    "soft_steps",
    "solve_time_ms",
)
SAMPLES = 4001


def sampled_min(p0, p1, q0, q1, k=SAMPLES):
    s = np.linspace(0.0, 1.0, k)[:, None]
    return np.min(np.linalg.norm((p0 + s * (p1 - p0)) - (q0 + s * (q1 - q0)), axis=1))


@settings(max_examples=300, deadline=None)
@given(point, point, point, point)
def test_closest_approach_matches_dense_sampling(p0, p1, q0, q1):
    value = metrics.closest_approach(p0, p1, q0, q1)
    ref = sampled_min(p0, p1, q0, q1)
    # The relative position moves at ||e|| per unit s: the nearest sample is within half a spacing.
    resolution = np.linalg.norm((p1 - p0) - (q1 - q0)) / (2 * (SAMPLES - 1))
    assert value <= ref + 1e-9
    assert value >= ref - resolution - 1e-9


def test_closest_approach_broadcasts():
    rng = np.random.default_rng(0)
    p0, p1 = rng.normal(size=(2, 7, 3, 2))
    q0 = rng.normal(size=(3, 2))
    got = metrics.closest_approach(p0, p1, q0, q0)
    assert got.shape == (7, 3)
    i, j = 4, 2
    assert got[i, j] == pytest.approx(metrics.closest_approach(p0[i, j], p1[i, j], q0[j], q0[j]))
    # a static pair is its plain distance; a point with itself is 0
    assert metrics.closest_approach([0, 0], [0, 0], [3, 4], [3, 4]) == pytest.approx(5.0)
    assert metrics.closest_approach([1, 1], [2, 2], [1, 1], [2, 2]) == 0.0


def test_crossing_between_samples_is_a_collision():
    # Head-on at 20 m/s each with a 0.3 m lateral offset; radii 0.2 (sum 0.4). Every sample is
    # >= 1.04 m apart, but the continuous motion passes at 0.3 m.
    tau = 0.05
    x = np.array([-0.5, 0.5, 1.5])
    pos = np.stack([np.stack([x, np.zeros(3)], 1), np.stack([-x, np.full(3, 0.3)], 1)], axis=1)
    run = make_run(pos, tau=tau, radii=0.2, goals=pos[-1])
    sampled = np.linalg.norm(pos[:, 0] - pos[:, 1], axis=1)
    assert sampled.min() >= 0.4
    pairs = metrics.pairwise_min_distance(run.states, run.radii, tau)
    assert pairs.distance == pytest.approx(0.3)
    assert pairs.time == pytest.approx(0.5 * tau)
    assert pairs.gap == pytest.approx(-0.1)
    assert pairs.collisions == 1
    m = metrics.summarize(run)
    assert not m["safe"] and not m["success"] and m["collisions"] == 1
    assert m["min_distance"] == pytest.approx(0.3)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 5), st.integers(1, 6))
def test_pairwise_min_distance_matches_pair_loop(seed, n, steps):
    rng = np.random.default_rng(seed)
    states = rng.normal(scale=2.0, size=(steps + 1, n, 4))
    radii = rng.uniform(0.05, 0.5, size=n)
    tau = 0.1
    got = metrics.pairwise_min_distance(states, radii, tau)
    ref = np.full((n, n), np.inf)
    for i in range(n):
        for j in range(i + 1, n):
            p, q = states[:, i, :2], states[:, j, :2]
            ref[i, j] = ref[j, i] = min(
                sampled_min(p[t], p[t + 1], q[t], q[t + 1], 2001) for t in range(steps)
            )
    # resolution bound: relative speed per step / (2 * spacing count), max over the run
    rel = np.diff(states[:, :, None, :2] - states[:, None, :, :2], axis=0)
    res = np.linalg.norm(rel, axis=-1).max() / 4000 + 1e-9
    assert np.all(got.per_pair <= ref + 1e-9)
    assert np.all(got.per_pair >= ref - res)
    assert got.distance == pytest.approx(ref.min(), abs=res)
    i, j = got.pair
    assert got.per_pair[i, j] == got.distance and i < j
    gaps = ref - radii[:, None] - radii[None]
    assert got.gap == pytest.approx(gaps.min(), abs=res)
    assert 0.0 <= got.time <= steps * tau


def test_pairwise_min_distance_edge_cases():
    one = metrics.pairwise_min_distance(np.zeros((5, 1, 4)), [0.2])
    assert one.distance == np.inf and one.pair is None and one.collisions == 0
    static = np.array([[[0, 0, 0, 0], [1, 0, 0, 0]]], float)  # T = 0: only the start
    assert metrics.pairwise_min_distance(static, [0.2, 0.2]).distance == pytest.approx(1.0)


def random_convex(seed):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-2.0, 2.0, size=(rng.integers(3, 9), 2))
    hull = ConvexHull(pts)
    return pts[hull.vertices]  # counter-clockwise in 2-D


def brute_clearance(a, b, poly, k_seg=241, k_edge=241):
    s = np.linspace(0.0, 1.0, k_seg)[:, None]
    pts = a + s * (b - a)
    t = np.linspace(0.0, 1.0, k_edge)[:, None]
    nxt = np.roll(poly, -1, axis=0)
    boundary = np.concatenate([v + t * (w - v) for v, w in zip(poly, nxt, strict=True)])
    d = np.min(np.linalg.norm(pts[:, None] - boundary[None], axis=-1), axis=1)
    inside = MplPath(poly).contains_points(pts)
    sd = np.where(inside, -d, d)
    edge_len = np.linalg.norm(nxt - poly, axis=1).max()
    tol = edge_len / (2 * (k_edge - 1)) + np.linalg.norm(b - a) / (2 * (k_seg - 1)) + 1e-9
    return sd.min(), tol


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), point, point)
def test_segment_polygon_clearance_matches_brute_force(seed, a, b):
    a, b = a / 1.5, b / 1.5  # keep segments near the polygons so both cases are common
    poly = random_convex(seed)
    got = metrics.segment_polygon_clearance(a, b, poly)
    ref, tol = brute_clearance(a, b, poly)
    assert got == pytest.approx(ref, abs=tol)
    # clockwise vertex order describes the same polygon
    assert metrics.segment_polygon_clearance(a, b, poly[::-1]) == pytest.approx(got, abs=1e-12)


def test_segment_polygon_clearance_closed_forms():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    a = np.array([[-1, 0.5], [0.5, 0.5], [-1, -1], [2, 2], [-1, 0.25]])
    b = np.array([[2, 0.5], [0.5, 0.5], [2, -1], [3, 3], [0.25, 0.25]])
    got = metrics.segment_polygon_clearance(a, b, square)
    np.testing.assert_allclose(got, [-0.5, -0.5, 1.0, np.sqrt(2), -0.25], atol=1e-12)
    with pytest.raises(ScenarioError):
        metrics.segment_polygon_clearance(a, b, square[:2])


def test_corner_cut_between_samples_hits_obstacle():
    # The centre jumps past a square's corner: both samples are 0.5 m clear, the segment cuts it.
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    pos = np.array([[[-0.5, 0.5]], [[0.5, 1.5]]])  # through (0, 1), the corner
    run = make_run(pos, radii=0.1, obstacles=[square])
    m = metrics.summarize(run)
    assert m["min_obstacle_clearance"] == pytest.approx(-0.1)
    assert not m["safe"] and m["obstacle_collisions"] == 1
    clear = metrics.obstacle_clearance(run.states, run.radii, run.obstacles)
    assert clear.shape == (1, 1)
    assert metrics.summarize(make_run(pos))["min_obstacle_clearance"] is None


def test_smoothness_closed_forms():
    tau, T = 0.05, 11
    c = np.array([0.3, -0.4])  # |c| = 0.5
    ramp = (np.arange(T)[:, None] * c)[:, None, :]  # u_t = t c: every difference is c
    sign = np.where(np.arange(T) % 2 == 0, 1.0, -1.0)[:, None, None]
    alt = sign * np.array([1.0, 0.0])  # u alternates +-e_x: every difference has norm 2
    inputs = np.concatenate([ramp, alt], axis=1)  # (T, 2, 2)
    assert metrics.mean_squared_jerk(inputs[:, :1], tau) == pytest.approx(0.25 / tau**2)
    assert metrics.mean_squared_jerk(inputs, tau) == pytest.approx((0.25 + 4.0) / 2 / tau**2)
    np.testing.assert_allclose(metrics.total_variation(inputs), [(T - 1) * 0.5, (T - 1) * 2.0])
    assert np.isnan(metrics.mean_squared_jerk(inputs[:1], tau))
    # an L-shaped path (3 then 4) to a goal 5 away: ratio 7/5; an agent already at its goal: NaN
    pos = np.array([[[0, 0], [9, 9]], [[3, 0], [9, 9]], [[3, 4], [9, 9]]], float)
    ratio = metrics.path_length_ratio(pos, [[3, 4], [9, 9]])
    assert ratio[0] == pytest.approx(1.4) and np.isnan(ratio[1])
    m = metrics.summarize(make_run(pos, goals=[[3, 4], [9, 9]], radii=0.1))
    assert m["path_length_ratio"] == pytest.approx(1.4)


def test_arrival_on_constructed_run():
    tau, T = 0.1, 40  # 4 s
    t = np.arange(T + 1) * tau
    goal0, goal1 = np.array([2.0, 0.0]), np.array([3.0, 5.0])
    # agent 0: 1 m/s along x, arrives within 0.1 m at t = 1.9 s, then sits 0.05 m short of its goal
    x0 = np.minimum(t, 1.95)
    # agent 1: reaches at t = 1.0 s, then leaves and ends 0.3 m from its goal (hovering)
    y1 = np.where(t <= 1.0, 5.0 * t, np.where(t < 2.0, 5.0, 4.7))
    pos = np.stack([np.stack([x0, 0 * t], 1), np.stack([0 * t + 3.0, y1], 1)], axis=1)
    arr = metrics.arrival(pos, [goal0, goal1], tau)
    np.testing.assert_array_equal(arr.reached, [True, True])
    np.testing.assert_allclose(arr.time_to_goal, [1.9, 1.0])
    np.testing.assert_array_equal(arr.stayed, [True, False])
    np.testing.assert_allclose(arr.final_error, [0.05, 0.3])
    np.testing.assert_allclose(arr.settle_error, [0.05, 0.3])  # last 1 s: 11 samples, constant
    # a never-arriving agent: NaN time, not reached
    far = metrics.arrival(pos, [goal0, [50.0, 50.0]], tau)
    assert far.reached.tolist() == [True, False] and np.isnan(far.time_to_goal[1])
    m = metrics.summarize(make_run(pos, tau=tau, goals=[goal0, [50.0, 50.0]], radii=0.1))
    assert m["reached"] is False and m["safe"] is True and m["success"] is False
    assert m["time_to_goal_s"][0] == pytest.approx(1.9) and m["time_to_goal_s"][1] is None


def test_summarize_is_json_and_has_design_keys():
    rng = np.random.default_rng(3)
    run = swap_run(
        n=4,
        steps=30,
        solve_time=rng.uniform(1e-3, 3e-3, (30, 4)),
        nodes=rng.integers(1, 9, (30, 4)),
        soft=np.eye(30, 4, dtype=bool),
        max_slack=np.eye(30, 4) * 0.2,
        overlaps=np.eye(30, 4, dtype=int),
    )
    m = json.loads(json.dumps(metrics.summarize(run), allow_nan=False))
    for key in DESIGN_KEYS:
        assert key in m
    assert set(m["solve_time_ms"]) == {"median", "p90", "max"}
    ms = 1e3 * run.solve_time
    assert m["solve_time_ms"]["median"] == pytest.approx(np.median(ms))
    assert m["solve_time_ms"]["max"] == pytest.approx(ms.max())
    assert m["nodes"]["max"] == run.nodes.max()
    assert (m["soft_steps"], m["overlaps"]) == (4, 4)
    assert m["soft_fraction"] == pytest.approx(4 / 120) and m["max_slack"] == pytest.approx(0.2)
    assert m["n_agents"] == 4 and m["n_steps"] == 30 and m["duration_s"] == pytest.approx(1.5)
    assert m["safe"] is False and m["collisions"] == 6  # all meet at the centre
    assert m["reached"] is True and m["min_distance"] == pytest.approx(0.0, abs=1e-12)
    assert len(m["settle_error_m"]) == 4
    text = metrics.format_summary(m)
    assert "safe: NO" in text and "solve time" in text and len(text.splitlines()) >= 5


def test_summarize_uses_scenario_and_checks_it():
    pos = np.array([[[0, 0], [2, 0]], [[0, 0.1], [1, 0.1]]], float)  # from 2 m to 1 m apart
    run = make_run(pos, radii=0.2)
    assert metrics.summarize(run)["safe"]
    scen = Scenario(starts=pos[0], goals=pos[-1], radii=[0.5, 0.6])
    m = metrics.summarize(run, scen)
    assert not m["safe"] and m["min_gap"] == pytest.approx(1 - 1.1)
    with pytest.raises(ScenarioError, match="2 agents"):
        metrics.summarize(run, Scenario(starts=[[0, 0]], goals=[[1, 1]], radii=[0.1]))


def test_summarize_rejects_bad_runs():
    run = swap_run(n=3, steps=5)
    states = run.states.copy()
    states[3, 1, 0] = np.nan
    with pytest.raises(StateError, match="step 3, agent 1"):
        metrics.summarize(make_run(states=states, goals=run.goals))
    with pytest.raises(StateError, match="inputs"):
        metrics.summarize(make_run(states=run.states, inputs=run.inputs[:-1], goals=run.goals))
    with pytest.raises(JvoError):
        metrics.summarize(make_run(states=run.states[..., :2], inputs=run.inputs, goals=run.goals))


def test_single_agent_run_has_null_distances():
    pos = np.linspace([0.0, 0.0], [1.0, 0.0], 11)[:, None, :]
    m = metrics.summarize(make_run(pos))
    assert m["min_distance"] is None and m["min_gap"] is None and m["safe"] and m["success"]
    json.dumps(m, allow_nan=False)


def test_command_smoothness_raw_and_through_the_limited_double_integrator():
    tau, u_max = 0.05, 10.0
    # one agent: at rest, then a 1 m/s command held for 5 steps, then back to rest
    commands = np.zeros((10, 1, 2))
    commands[2:7, 0, 0] = 1.0
    v0 = np.zeros((1, 2))
    raw = metrics.command_inputs(commands, v0, tau)
    assert raw[2, 0, 0] == pytest.approx(20.0) and raw[7, 0, 0] == pytest.approx(-20.0)
    assert np.count_nonzero(raw) == 2
    u, v = metrics.track_commands(commands, v0, tau, u_max)
    # 0.5 m/s per step at 10 m/s²: two steps up, two steps down
    np.testing.assert_allclose(u[:, 0, 0], [0, 0, 10, 10, 0, 0, 0, -10, -10, 0])
    np.testing.assert_allclose(v[-1], 0.0, atol=1e-12)
    assert np.all(np.abs(u) <= u_max)
    cs = metrics.command_smoothness(commands, v0, tau, u_max)
    # raw: jumps 20, -20, -20, 20 m/s² between consecutive inputs, over 9 differences
    assert cs["raw"]["mean_squared_jerk"] == pytest.approx(4 * (20 / tau) ** 2 / 9)
    assert cs["tracked"]["mean_squared_jerk"] == pytest.approx(4 * (10 / tau) ** 2 / 9)
    assert cs["raw"]["total_variation"] == pytest.approx(80.0)
    assert cs["tracked"]["lag_rms"] == pytest.approx(np.sqrt((0.25 + 0.25) / 10))


def test_summarize_reports_command_smoothness_only_with_commands():
    run = swap_run(n=2, steps=6)
    assert metrics.summarize(run)["command_smoothness"] is None
    commands = run.states[1:, :, 2:4]
    with_cmd = make_run(states=run.states, goals=run.goals, commands=commands)
    m = metrics.summarize(with_cmd, u_max=5.0)
    expected = metrics.command_smoothness(commands, run.states[0, :, 2:4], run.tau, 5.0)
    assert m["command_smoothness"] == expected
    assert "velocity commands" in metrics.format_summary(m)
    json.dumps(m, allow_nan=False)


def test_summarize_reports_per_obstacle_clearance_and_path_length():
    # One agent (r = 0.1) slides along y = 0.5 from x = -2 to 2 above a unit square, far from a
    # second square: clearances 0.5 - 0.1 = 0.4 m and 3 - 0.1 = 2.9 m; path length 4 m.
    xs = np.linspace(-2.0, 2.0, 21)
    pos = np.stack([xs, np.full_like(xs, 0.5)], axis=1)[:, None, :]
    low = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 0.0], [-1.0, 0.0]])
    far = low + [0.0, -3.0] + [0.0, 0.5]
    run = make_run(pos, radii=0.1)
    scen = Scenario(starts=pos[0], goals=pos[-1], radii=[0.1], obstacles=(low, far))
    m = metrics.summarize(run, scen)
    assert m["obstacle_clearances"] == pytest.approx([0.4, 2.9])
    assert m["min_obstacle_clearance"] == pytest.approx(0.4)
    assert m["path_length_m"] == pytest.approx([4.0])
    assert metrics.summarize(make_run(pos, radii=0.1))["obstacle_clearances"] is None


def deadlock_positions(tau=0.05, T=80):
    """Four agents over 4 s, goals at x = 10 (agent 3: at its start)."""
    t = np.arange(T + 1) * tau
    stopped = 3.0 * np.clip(t, 0.0, 1.0) + 3.0 * np.clip(t - 3.0, 0.0, None)  # 3 m/s, stops 2 s
    moving = 1.0 * t  # 1 m/s throughout
    creep = 0.15 * t  # 0.15 m/s: slower than 0.2 m/s but 0.15 m of progress per second
    x = np.stack([stopped, moving, creep, np.full_like(t, 10.0)], axis=1)
    y = np.stack([np.zeros_like(t), np.full_like(t, 1.0), np.full_like(t, 2.0), np.full_like(t, 3.0)], axis=1)
    goals = np.array([[10.0, 0.0], [10.0, 1.0], [10.0, 2.0], [10.0, 3.0]])
    return np.stack([x, y], axis=-1), goals


def brute_deadlocks(pos, goals, tau, window=1.0, speed=0.1, far=0.5, progress=0.1):
    """Loop over agents and windows; the time is the union of the stuck intervals."""
    w = round(window / tau)
    T, n = pos.shape[0] - 1, pos.shape[1]
    time, first = np.zeros(n), np.full(n, np.nan)
    for i in range(n):
        covered = set()
        for t in range(T - w + 1):
            d = [math.dist(pos[s, i], goals[i]) for s in range(t, t + w + 1)]
            if (
                math.dist(pos[t + w, i], pos[t, i]) / (w * tau) < speed
                and min(d) > far
                and d[0] - d[-1] < progress
            ):
                covered.update(range(t, t + w))
                first[i] = t * tau if np.isnan(first[i]) else first[i]
        time[i] = tau * len(covered)
    return time, first


def test_deadlocks_on_synthetic_trajectories():
    tau = 0.05
    pos, goals = deadlock_positions(tau)
    d = metrics.deadlocks(pos, goals, tau)
    # stopped 2 s far from its goal: stuck; moving, parked at goal: not; creeping with progress: not
    np.testing.assert_array_equal(d.deadlocked, [True, False, False, False])
    # stuck windows: the 1 s windows inside the stop (one more step at 3 m/s is 0.15 m of net
    # motion): their union is the stop [1, 3] s
    assert d.time_s[0] == pytest.approx(2.0)
    assert d.first_time_s[0] == pytest.approx(1.0)
    assert np.isnan(d.first_time_s[1:]).all() and np.all(d.time_s[1:] == 0.0)
    ref_time, ref_first = brute_deadlocks(pos, goals, tau)
    np.testing.assert_allclose(d.time_s, ref_time)
    np.testing.assert_allclose(d.first_time_s, ref_first)
    # the creeping agent is stuck when its progress threshold exceeds what it makes (0.15 m / s)
    strict = metrics.deadlocks(pos, goals, tau, speed=0.2, progress=0.2)
    np.testing.assert_array_equal(strict.deadlocked, [True, False, True, False])
    assert strict.time_s[2] == pytest.approx(4.0)
    ref_time, ref_first = brute_deadlocks(pos, goals, tau, speed=0.2, progress=0.2)
    np.testing.assert_allclose(strict.time_s, ref_time)
    np.testing.assert_allclose(strict.first_time_s, ref_first)
    # a stop shorter than the window is not a deadlock
    assert not metrics.deadlocks(pos, goals, tau, window=2.5).deadlocked[0]
    # a run shorter than one window has none
    short = metrics.deadlocks(pos[:10], goals, tau)
    assert not short.deadlocked.any() and np.isnan(short.first_time_s).all()


def test_deadlocks_ignore_sampling_noise_of_a_parked_agent():
    # a stopped agent jittering by 0.01 m per sample (sampled-path speed ~0.25 m/s) is stuck
    tau, T = 0.05, 60
    rng = np.random.default_rng(0)
    pos = np.zeros((T + 1, 1, 2)) + rng.normal(scale=0.01, size=(T + 1, 1, 2))
    speed = np.linalg.norm(np.diff(pos, axis=0), axis=-1).mean() / tau
    assert speed > 0.1
    d = metrics.deadlocks(pos, [[5.0, 0.0]], tau)
    assert d.deadlocked[0] and d.time_s[0] == pytest.approx(T * tau)


def test_summarize_reports_deadlocks():
    tau = 0.05
    pos, goals = deadlock_positions(tau)
    m = json.loads(
        json.dumps(metrics.summarize(make_run(pos, tau=tau, goals=goals, radii=0.1)), allow_nan=False)
    )
    assert m["deadlocked_agents"] == [True, False, False, False] and m["n_deadlocked"] == 1
    assert m["deadlock_time_s"] == pytest.approx([2.0, 0.0, 0.0, 0.0])
    assert "deadlocked: 1/4 agents" in metrics.format_summary(m)
