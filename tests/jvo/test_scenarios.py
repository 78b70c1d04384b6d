"""Scenarios: polygon validation, scenario files (TOML) and their schema errors."""

from pathlib import Path

import numpy as np
import pytest

import jvo
from jvo import obstacles as obs

ROOT = Path(__file__).resolve().parents[2]
SQUARE = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]


@pytest.mark.parametrize("name", ["circle4", "circle6", "circle20", "corridor"])
def test_shipped_scenario_files_load_and_round_trip(name, tmp_path):
    scen = jvo.scenarios.load(ROOT / "scenarios" / f"{name}.toml")
    assert scen.name == name and scen.description
    again = jvo.scenarios.load(jvo.scenarios.save(scen, tmp_path / "s.toml"))
    for field in ("starts", "goals", "radii"):
        np.testing.assert_array_equal(getattr(again, field), getattr(scen, field))
    assert len(again.obstacles) == len(scen.obstacles)
    for a, b in zip(again.obstacles, scen.obstacles, strict=True):
        np.testing.assert_array_equal(a, b)
    assert again.planner == scen.planner and again.duration == scen.duration
    assert again.params().horizon == scen.params().horizon


def test_circle_files_match_the_paper_tasks():
    c6 = jvo.scenarios.load(ROOT / "scenarios" / "circle6.toml")
    ref = jvo.scenarios.antipodal_circle(6, 4.0, 0.2)
    np.testing.assert_allclose(c6.starts, ref.starts)
    np.testing.assert_allclose(c6.goals, ref.goals)
    assert c6.params().horizon == 20
    c20 = jvo.scenarios.load(ROOT / "scenarios" / "circle20.toml")
    assert c20.n_agents == 20 and c20.radii[0] == 0.1 and c20.params().horizon == 25


def _write(tmp_path, text):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


AGENT = "[[agents]]\nstart = [0, 0]\ngoal = [5, 0]\n"


@pytest.mark.parametrize(
    "text, match",
    [
        ("nme = 'x'\n" + AGENT, r"bad.toml: nme: unknown key"),
        ("name = 'x'\n", r"bad.toml: agents: give either"),
        ("[[agents]]\nstart = [0, 0]\n", r"agents\[0\].goal: missing"),
        ("[[agents]]\nstart = [0]\ngoal = [1, 1]\n", r"agents\[0\].start: expected a list"),
        (AGENT + "radius = -1\n", r"agents\[0\].radius: must be > 0"),
        (AGENT + "tau = 3\n", r"agents\[0\].tau: planner parameters are team-wide"),
        (AGENT + "u_max = -3\n", r"agents\[0\].u_max: must be > 0"),
        (AGENT + "[planner]\nhorizn = 3\n", r"planner.horizn: unknown key"),
        (AGENT + "[planner]\nhorizon = -3\n", r"invalid planner parameters: horizon"),
        (AGENT + "[noise]\nscale = 0\n", r"noise.scale: must be > 0"),
        (
            AGENT + "[[obstacles]]\nvertices = [[2, -1], [2, 1], [3, 1], [3, -1]]\n",
            r"obstacles\[0\].vertices is clockwise",
        ),
        (
            AGENT + "[[obstacles]]\nvertices = [[2, -1], [3, -1], [3, 1], [2.9, 0], [2, 1]]\n",
            r"not strictly convex",
        ),
        (
            AGENT + "[[obstacles]]\nvertices = [[-1, -1], [1, -1], [1, 1], [-1, 1]]\n",
            r"agent 0's start \[0.0, 0.0\] is inside obstacles\[0\]",
        ),
        (
            AGENT + "[[obstacles]]\nvertices = [[4, -1], [6, -1], [6, 1], [4, 1]]\n",
            r"agent 0's goal .* is inside obstacles\[0\]",
        ),
        (
            "[[agents]]\nstart = [0, 0]\ngoal = [5, 0]\ndelta = 0.1\n"
            "[[agents]]\nstart = [0, 2]\ngoal = [5, 2]\n",
            r"agents\[1\].delta: give it for every",
        ),
        ("x = [1,\n", r"not valid TOML"),
    ],
)
def test_schema_errors_name_file_key_and_problem(tmp_path, text, match):
    with pytest.raises(jvo.ScenarioError, match=match):
        jvo.scenarios.load(_write(tmp_path, text))


def test_non_convex_obstacle_as_convex_parts(tmp_path):
    text = AGENT + (
        "[[obstacles]]\nparts = [[[2, 1], [4, 1], [4, 2], [2, 2]], [[2, 2], [3, 2], [3, 4], [2, 4]]]\n"
    )
    scen = jvo.scenarios.load(_write(tmp_path, text))
    assert len(scen.obstacles) == 2


@pytest.mark.parametrize(
    "poly, match",
    [
        (SQUARE[::-1], "clockwise"),
        ([[0, 0], [1, 0], [1, 0], [0, 1]], "degenerate edge"),
        ([[0, 0], [1, 0], [2, 0], [1, 1]], "collinear"),
        ([[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]], "reflex vertex"),
        ([[0, 0], [1, 0]], "m >= 3"),
        ([[0, 0], [1, np.nan], [0, 1]], "NaN"),
    ],
)
def test_invalid_polygons_are_rejected(poly, match):
    with pytest.raises(jvo.ScenarioError, match=match):
        obs.check_polygon(poly)


def test_star_pentagram_is_rejected():
    ang = np.pi / 2 + 4 * np.pi / 5 * np.arange(5)  # visits the pentagon's vertices two apart
    with pytest.raises(jvo.ScenarioError, match="winds 2"):
        obs.check_polygon(np.stack([np.cos(ang), np.sin(ang)], axis=1))


def test_per_agent_risk_and_noise_reach_the_params(tmp_path):
    text = (
        "[[agents]]\nstart = [0, 0]\ngoal = [5, 0]\ndelta = 0.05\nepsilon = 0.001\n"
        "[[agents]]\nstart = [0, 2]\ngoal = [5, 2]\ndelta = 0.2\nepsilon = 0.02\n"
        "[planner]\nhorizon = 12\n[noise]\nscale = 4\n"
    )
    scen = jvo.scenarios.load(_write(tmp_path, text))
    np.testing.assert_array_equal(scen.deltas, [0.05, 0.2])
    np.testing.assert_array_equal(scen.epsilons, [0.001, 0.02])
    params = scen.params()
    assert params.horizon == 12
    np.testing.assert_allclose(np.diag(params.W), 4 * np.diag(jvo.Params().W))


def test_per_agent_bounds_reach_the_planner_rows(tmp_path):
    text = (
        "[[agents]]\nstart = [0, 0]\ngoal = [5, 0]\nv_max = 2.0\nu_max = 4.0\n"
        "[[agents]]\nstart = [0, 2]\ngoal = [5, 2]\nv_max = 6.0\nu_max = 10.0\n"
        "[planner]\nhorizon = 10\n"
    )
    scen = jvo.scenarios.load(_write(tmp_path, text))
    np.testing.assert_array_equal(scen.u_max, [4.0, 10.0])
    again = jvo.scenarios.load(jvo.scenarios.save(scen, tmp_path / "again.toml"))
    np.testing.assert_array_equal(again.v_max, [2.0, 6.0])
    planner = jvo.Planner(scen.params(), scen)
    states = np.concatenate([scen.starts, np.zeros((2, 2))], axis=1)
    team = planner.team(states)
    for i, (vm, um) in enumerate(zip(scen.v_max, scen.u_max, strict=True)):
        prob = planner.agent_problem(team, i)
        np.testing.assert_array_equal(prob.qp.ub, um)
        np.testing.assert_allclose(team.vel_upper[i], vm)  # at rest: the bound itself
        plan = planner.plan(states, i)
        assert np.abs(plan.u).max() <= um + 1e-6
        assert np.abs(plan.x[:, 2:]).max() <= vm + 1e-6
    fast = planner.plan(states, 1)
    assert np.abs(fast.x[:, 2:]).max() > 2.0 + 1e-3  # the other agent's bound is not applied


def test_corridor_file_is_the_corridor_function():
    file = jvo.scenarios.load(ROOT / "scenarios" / "corridor.toml")
    func = jvo.scenarios.corridor()
    for a, b in zip(file.obstacles, func.obstacles, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(file.starts, func.starts)
    np.testing.assert_array_equal(file.goals, func.goals)
    assert file.planner == func.planner and file.duration == func.duration
    assert file.description == func.description
    # The straight path is blocked: x = 0 at the corridor's height lies inside the right block.
    assert obs.signed_distance([0.0, 5.5], func.obstacles[1]) < 0
    with pytest.raises(jvo.ScenarioError, match="diameter"):
        jvo.scenarios.corridor(width=0.3)


def test_random_team_is_deterministic_separated_and_clear_of_obstacles():
    block = np.array(SQUARE)
    a = jvo.scenarios.random_team(8, seed=3, obstacles=(block,))
    b = jvo.scenarios.random_team(8, seed=3, obstacles=(block,))
    np.testing.assert_array_equal(a.starts, b.starts)
    assert not np.array_equal(a.starts, jvo.scenarios.random_team(8, seed=4).starts)
    for pts in (a.starts, a.goals):
        d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(8) * 99
        assert d.min() >= 1.0
        assert np.all(obs.signed_distance(pts, block) >= 0.2)
    with pytest.raises(jvo.ScenarioError, match="could not place"):
        jvo.scenarios.random_team(50, extent=1.0)


@pytest.mark.parametrize("what", ["start", "goal"])
def test_clear_points_in_a_corners_uncovered_band_are_rejected(what):
    """0.212 m from the square's corner (1, 1), 22.5° off its bisector: clear of the square by
    r = 0.2 m, but below r / cos(22.5°) = 0.2165 m no edge or corner row holds there, so the
    planner's polygon group could never accept an agent at that point."""
    ang = np.pi / 4 + np.pi / 8
    point = [1.0 + 0.212 * np.cos(ang), 1.0 + 0.212 * np.sin(ang)]
    assert obs.signed_distance(point, SQUARE) > 0.2
    assert obs.row_clearance(point, SQUARE, 0.2) < 0.0
    far = [5.0, 5.0]
    kw = dict(starts=[point], goals=[far]) if what == "start" else dict(starts=[far], goals=[point])
    with pytest.raises(
        jvo.ScenarioError,
        match=rf"agent 0's {what} .* is clear of obstacles\[0\] "
        r"\(clearance 0.012 m .* none of its edge or corner rows .* 0.216 m",
    ):
        jvo.Scenario(radii=0.2, obstacles=(SQUARE,), **kw)
    # Beyond the band (and on a bisector just past r) points are accepted.
    out = [1.0 + 0.217 * np.cos(ang), 1.0 + 0.217 * np.sin(ang)]
    diag = [-1.0 - 0.201 / np.sqrt(2.0)] * 2  # the opposite corner
    jvo.Scenario(starts=[out, diag], goals=[far, [-5.0, 5.0]], radii=0.2, obstacles=(SQUARE,))


def test_random_team_draws_only_plannable_points():
    block = np.array(SQUARE)
    for seed in range(5):
        scen = jvo.scenarios.random_team(40, seed=seed, extent=2.5, separation=0.4, obstacles=(block,))
        for pts in (scen.starts, scen.goals):
            assert np.all(obs.row_clearance(pts, block, scen.radii) >= 0.0)
