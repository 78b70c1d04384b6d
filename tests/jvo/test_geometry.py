"""Velocity-obstacle half-planes against ray–disc intersection, and the neighbour filters."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from jvo import geometry

coords = st.floats(-10, 10, allow_nan=False)


def _ray_hits_disc(p_rel, w, r, t_max=np.inf):
    """Does ``p_rel + t w`` (t in [0, t_max]) enter the disc of radius r at the origin?"""
    ww = w @ w
    t = 0.0 if ww == 0 else np.clip(-(p_rel @ w) / ww, 0.0, t_max)
    return np.linalg.norm(p_rel + t * w), t


@settings(deadline=None, max_examples=400)
@given(px=coords, py=coords, vjx=coords, vjy=coords, vx=coords, vy=coords, r=st.floats(0.05, 2.0))
def test_vo_cone_equals_ray_disc_intersection(px, py, vjx, vjy, vx, vy, r):
    p_rel = np.array([px, py])
    assume(np.linalg.norm(p_rel) > r * 1.001)
    v_j, v_i = np.array([vjx, vjy]), np.array([vx, vy])
    normals, offsets, overlap = geometry.vo_halfplanes(
        jnp.asarray(p_rel), jnp.asarray(v_j), r, jnp.array([1.0, 0.0])
    )
    normals, offsets = np.asarray(normals), np.asarray(offsets)
    assert not bool(overlap)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, rtol=1e-12)
    margins = normals @ v_i - offsets
    assume(np.all(np.abs(margins) > 1e-6))
    d_min, _ = _ray_hits_disc(p_rel, v_i - v_j, r)
    assume(abs(d_min - r) > 1e-6)
    in_vo = bool(np.all(margins < 0))
    assert in_vo == (d_min < r)


@settings(deadline=None, max_examples=300)
@given(
    px=coords,
    py=coords,
    vjx=coords,
    vjy=coords,
    vx=coords,
    vy=coords,
    r=st.floats(0.05, 2.0),
    T=st.floats(0.1, 5.0),
)
def test_truncated_vo_third_row_is_collision_free_for_T(px, py, vjx, vjy, vx, vy, r, T):
    p_rel = np.array([px, py])
    assume(np.linalg.norm(p_rel) > r * 1.001)
    v_j, v_i = np.array([vjx, vjy]), np.array([vx, vy])
    normals, offsets, _ = geometry.vo_halfplanes(
        jnp.asarray(p_rel), jnp.asarray(v_j), r, jnp.array([1.0, 0.0]), t_cut=T
    )
    normals, offsets = np.asarray(normals), np.asarray(offsets)
    assert normals.shape == (3, 2)
    if normals[2] @ v_i - offsets[2] > 1e-9:
        d_min, _ = _ray_hits_disc(p_rel, v_i - v_j, r, t_max=T)
        assert d_min >= r - 1e-9


@settings(deadline=None, max_examples=300)
@given(
    px=coords,
    py=coords,
    vix=coords,
    viy=coords,
    vjx=coords,
    vjy=coords,
    r=st.floats(0.05, 2.0),
    side=st.integers(0, 1),
    a=st.floats(0.0, 5.0),
    b=st.floats(0.0, 5.0),
    si=st.floats(-5.0, 5.0),
    sj=st.floats(-5.0, 5.0),
)
def test_reciprocal_rows_of_both_agents_leave_the_cone_together(
    px, py, vix, viy, vjx, vjy, r, side, a, b, si, sj
):
    """`jvo.Params.responsibility` = 0.5: i's rows have the apex (v_i + v_j)/2, and j's rows are
    the same lines with flipped normals. New velocities that satisfy the same side for both
    (i's row m, j's row m of its own VO) give a relative velocity whose ray misses the disc: the
    pair is collision-free at constant velocity though each moved only half-way."""
    p_rel = np.array([px, py])
    assume(np.linalg.norm(p_rel) > r * 1.001)
    v_i, v_j = np.array([vix, viy]), np.array([vjx, vjy])
    apex = 0.5 * (v_i + v_j)
    rows_i = geometry.vo_halfplanes(jnp.asarray(p_rel), jnp.asarray(apex), r, jnp.array([1.0, 0.0]))
    rows_j = geometry.vo_halfplanes(jnp.asarray(-p_rel), jnp.asarray(apex), r, jnp.array([-1.0, 0.0]))
    n_i, c_i = np.asarray(rows_i[0])[side], np.asarray(rows_i[1])[side]
    n_j, c_j = np.asarray(rows_j[0])[side], np.asarray(rows_j[1])[side]
    np.testing.assert_allclose(n_j, -n_i, atol=1e-12)  # the mirrored side is the same line
    tangent = np.array([-n_i[1], n_i[0]])
    new_i = apex + a * n_i + si * tangent  # satisfies n_i · v ≥ c_i
    new_j = apex + b * n_j + sj * tangent  # satisfies n_j · v ≥ c_j
    assert n_i @ new_i >= c_i - 1e-9 and n_j @ new_j >= c_j - 1e-9
    w = new_i - new_j
    assume(a + b > 1e-6)
    d_min, _ = _ray_hits_disc(p_rel, w, r)
    assert d_min >= r * (1 - 1e-9)


def test_overlap_and_coincidence_give_finite_separating_rows():
    for p_rel in ([0.1, 0.0], [0.0, 0.0], [1e-12, -1e-12]):
        normals, offsets, overlap = geometry.vo_halfplanes(
            jnp.asarray(p_rel), jnp.array([1.0, 2.0]), 0.4, jnp.array([-1.0, 0.0]), t_cut=1.0
        )
        assert bool(overlap)
        assert np.all(np.isfinite(normals)) and np.all(np.isfinite(offsets))
        p_hat = (
            np.asarray(p_rel) / np.linalg.norm(p_rel)
            if np.linalg.norm(p_rel) > 1e-9
            else (np.array([-1.0, 0.0]))
        )
        # Both cone rows collapse onto "separate": p̂ · (v_i − v_j) ≥ 0.
        np.testing.assert_allclose(np.asarray(normals[:2]), np.stack([p_hat, p_hat]), atol=1e-4)


def test_vo_kernel_vmaps_like_a_loop():
    rng = np.random.default_rng(1)
    p, v = rng.normal(size=(50, 2)) * 3, rng.normal(size=(50, 2))
    fb = np.tile([1.0, 0.0], (50, 1))
    n_b, c_b, o_b = jax.vmap(geometry.vo_halfplanes)(p, v, np.full(50, 0.4), fb)
    for t in range(50):
        n_1, c_1, o_1 = geometry.vo_halfplanes(p[t], v[t], 0.4, fb[t])
        np.testing.assert_allclose(n_b[t], n_1, rtol=1e-13)
        np.testing.assert_allclose(c_b[t], c_1, rtol=1e-13)
        assert bool(o_b[t]) == bool(o_1)


def test_ttc_filter_keeps_threats_and_drops_far_agents():
    pos = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0], [0.5, 0.5]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    radii = np.full(4, 0.2)
    mask, ttc = geometry.neighbour_mask(
        pos,
        vel,
        radii,
        "ttc",
        horizon_time=3.0,
        sensing_radius=1.0,
        k_nearest=2,
        ttc_margin=0.1,
        near_radius=1.0,
    )
    mask = np.asarray(mask)
    assert mask[0, 1] and mask[1, 0]  # head-on, meet at t = 2.5 s < 3 s
    assert not mask[0, 2]  # parallel, 5 m apart
    assert mask[0, 3]  # already within 1 m
    np.testing.assert_allclose(np.asarray(ttc)[0, 1], 2.5)
    assert not mask.diagonal().any()
    mask_k, _ = geometry.neighbour_mask(
        pos,
        vel,
        radii,
        "knn",
        horizon_time=3.0,
        sensing_radius=1.0,
        k_nearest=2,
        ttc_margin=0.1,
        near_radius=1.0,
    )
    assert np.asarray(mask_k).sum(axis=1).tolist() == [2, 2, 2, 2]
