"""A fuzz of generated small scenes through `jvo.simulate` with the project's planner: every scene
either runs, giving no NaN anywhere in its `jvo.Run`, or is refused with a documented error (a
`jvo.JvoError` subclass: an invalid scenario or parameter, or a loop that cannot go on).

The slow test draws 1,000 scenes (``pytest -m slow tests/jvo/test_fuzz.py``); the fast one 20 of
a narrower family (one horizon, no truncated VO), so that the default suite runs the same check
with few compilations of the team step.
"""

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

import jvo

_COORD = st.floats(-3.0, 3.0, allow_nan=False)


@dataclasses.dataclass(frozen=True)
class Scene:
    starts: list
    goals: list
    radii: list
    obstacle: np.ndarray | None
    horizon: int
    steps: int
    seed: int
    delta: float
    epsilon: float
    vo_horizon: float | None


def _polygon(draw) -> np.ndarray:
    """A convex polygon, counter-clockwise: a rotated rectangle or a triangle."""
    cx, cy = draw(_COORD), draw(_COORD)
    angle = draw(st.floats(0.0, np.pi))
    if draw(st.booleans()):
        w, h = draw(st.floats(0.1, 1.0)), draw(st.floats(0.1, 1.0))
        local = np.array([[-w, -h], [w, -h], [w, h], [-w, h]])
    else:
        r = draw(st.floats(0.2, 1.0))
        local = r * np.stack([np.cos(2 * np.pi * np.arange(3) / 3), np.sin(2 * np.pi * np.arange(3) / 3)], 1)
    c, s = np.cos(angle), np.sin(angle)
    return local @ np.array([[c, s], [-s, c]]) + [cx, cy]


@st.composite
def scenes(draw, horizons=(3, 4, 5, 6), truncated_vo=True) -> Scene:
    n = draw(st.integers(2, 4))
    point = st.tuples(_COORD, _COORD).map(list)
    return Scene(
        starts=[draw(point) for _ in range(n)],
        goals=[draw(point) for _ in range(n)],
        radii=[draw(st.floats(0.1, 0.3)) for _ in range(n)],
        obstacle=_polygon(draw) if draw(st.integers(0, 2)) == 0 else None,
        horizon=draw(st.sampled_from(horizons)),
        steps=draw(st.integers(1, 4)),
        seed=draw(st.integers(0, 2**31 - 1)),
        delta=draw(st.floats(0.01, 0.4)),
        epsilon=draw(st.floats(0.001, 0.4)),
        vo_horizon=draw(st.sampled_from([None, 1.0])) if truncated_vo else None,
    )


def check_scene(scene: Scene) -> None:
    """Run ``scene`` closed loop; only documented errors, and no NaN in what comes out."""
    try:
        scen = jvo.Scenario(
            starts=scene.starts,
            goals=scene.goals,
            radii=scene.radii,
            obstacles=() if scene.obstacle is None else (scene.obstacle,),
            name="fuzz",
            duration=scene.steps * 0.05,
        )
    except jvo.ScenarioError:
        event("invalid scenario (refused)")
        assume(False)
    params = jvo.Params(
        horizon=scene.horizon, delta=scene.delta, epsilon=scene.epsilon, vo_horizon=scene.vo_horizon
    )
    planner = jvo.registry.make_planner("ours", params, scen)
    try:
        run = jvo.simulate(scen, planner, steps=scene.steps, seed=scene.seed)
    except jvo.JvoError as exc:
        event(f"refused: {type(exc).__name__}")
        return
    event("ran")
    for name in ("states", "observed", "inputs", "solve_time"):
        assert np.isfinite(getattr(run, name)).all(), name
    for name in ("max_slack", "first_slack", "objective"):
        assert not np.isnan(getattr(run, name)).any(), name
    assert run.status.shape == (scene.steps, scen.n_agents) and all(run.status.ravel())


_SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


@settings(max_examples=20, **_SETTINGS)
@given(scenes(horizons=(4,), truncated_vo=False))
def test_fuzz_small_scenes(scene):
    check_scene(scene)


@pytest.mark.slow
@settings(max_examples=1000, **_SETTINGS)
@given(scenes())
def test_fuzz_scenes(scene):
    check_scene(scene)
