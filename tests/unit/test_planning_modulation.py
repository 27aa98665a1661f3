"""Unit tests of the vectorised modulation (thesis §5.2-5.8, Alg. 2-3)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.planning import ModulationConfig, linear_ds, modulated_field, modulated_velocity
from pipeline.planning.modulation import ellipse_gamma

FREE = ModulationConfig(max_speed_mps=1e9, influence_radius_m=np.inf)


def _boundary_point(center, axes, angle, phi):
    c, s = np.cos(angle), np.sin(angle)
    loc = np.array([axes[0] * np.cos(phi), axes[1] * np.sin(phi)])
    return np.asarray(center) + np.array([[c, -s], [s, c]]) @ loc


def test_linear_ds_with_moving_attractor_matches_eq_5_29():
    f = linear_ds([[1.0, 2.0]], [0.0, 0.0], [1.0, 0.0], gain=3.0)
    np.testing.assert_allclose(f, [[-2.0, -6.0]])


def test_no_obstacles_returns_saturated_original_ds():
    cfg = ModulationConfig(max_speed_mps=0.5)
    res = modulated_velocity([3.0, 4.0], [-3.0, -4.0], np.zeros((0, 2)), np.zeros((0, 2)), [], config=cfg)
    np.testing.assert_allclose(res.velocity, [-0.3, -0.4])


def test_gamma_is_one_on_boundary_and_proportional_outside():
    center, axes, ang = [1.0, 3.0], [0.5, 2.0], np.pi / 6
    phis = np.linspace(0, 2 * np.pi, 17)
    pts = np.array([_boundary_point(center, axes, ang, p) for p in phis])
    g, n, dist = ellipse_gamma(pts, [center], [axes], [ang])
    np.testing.assert_allclose(g[:, 0], 1.0, atol=1e-12)
    np.testing.assert_allclose(dist[:, 0], 0.0, atol=1e-12)
    far = np.asarray(center) + 3.0 * (pts - center)  # 3× along the ray from the centre
    g3, _, _ = ellipse_gamma(far, [center], [axes], [ang])
    np.testing.assert_allclose(g3[:, 0], 9.0, rtol=1e-12)  # (3)^{2h}, h = 1 (Eq. 5.11)


def test_gamma_variant_c_of_eq_5_30():
    g1, _, _ = ellipse_gamma([[3.0, 0.0]], [[0.0, 0.0]], [[1.0, 1.0]], [0.0], h=1, c=1.0)
    g3, _, _ = ellipse_gamma([[3.0, 0.0]], [[0.0, 0.0]], [[1.0, 1.0]], [0.0], h=1, c=4.0)
    assert g1[0, 0] == pytest.approx(9.0)
    assert g3[0, 0] == pytest.approx((9.0 - 1.0) / 4.0 + 1.0)


def test_reference_point_off_centre_gives_ray_from_reference():
    # circle radius 1 at the origin, reference (0.5, 0): the ray from ξr to (2, 0) meets x = 1
    g, _, _ = ellipse_gamma([[2.0, 0.0]], [[0.0, 0.0]], [[1.0, 1.0]], [0.0], ref_points=[[0.5, 0.0]])
    assert g[0, 0] == pytest.approx((1.5 / 0.5) ** 2)


def test_boundary_velocity_is_tangent_for_inward_flow():
    center, axes, ang = np.array([1.0, 3.0]), np.array([0.5, 2.0]), np.pi / 6
    for phi in np.linspace(0.1, 6.2, 13):
        x = center + (1.0 + 1e-9) * (_boundary_point(center, axes, ang, phi) - center)
        _, n, _ = ellipse_gamma(x, [center], [axes], [ang])
        f = -1.3 * n[0, 0] + 0.4 * np.array([-n[0, 0, 1], n[0, 0, 0]])  # heading into it
        v = modulated_velocity(x, f, [center], [axes], [ang], config=FREE).velocity
        assert v @ n[0, 0] == pytest.approx(0.0, abs=1e-7)
        # exactly on the boundary (Γ may round below 1): never an inward component
        x0 = _boundary_point(center, axes, ang, phi)
        v0 = modulated_velocity(x0, f, [center], [axes], [ang], config=FREE).velocity
        assert v0 @ n[0, 0] >= -1e-9


def test_moving_obstacle_boundary_velocity_matches_obstacle_normal_velocity():
    center, axes = np.array([0.0, 0.0]), np.array([1.0, 0.6])
    vel, om = np.array([0.3, -0.2]), 0.5
    x = (1.0 + 1e-9) * _boundary_point(center, axes, 0.0, 2.0)
    _, n, _ = ellipse_gamma(x, [center], [axes], [0.0])
    n = n[0, 0]
    u = vel + om * np.array([-x[1], x[0]])  # ω × (x − c), counter-clockwise ω
    f = -2.0 * n
    res = modulated_velocity(x, f, [center], [axes], [0.0], None, [vel], [om], config=FREE)
    # in the obstacle frame the flow is tangent: (v − u)·n = 0 (Eq. 5.13)
    assert (res.velocity - u) @ n == pytest.approx(0.0, abs=1e-7)


def test_far_field_equals_original_ds():
    x = np.array([40.0, 0.0])
    f = np.array([-1.0, 0.2])
    cfg = ModulationConfig(max_speed_mps=10.0, influence_radius_m=3.0)
    v = modulated_velocity(x, f, [[0.0, 0.0]], [[0.5, 0.5]], [0.0], config=cfg).velocity
    np.testing.assert_array_equal(v, f)


def test_weights_sum_to_one_and_favour_the_closest_obstacle():
    centers = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 5.0]])
    axes = np.full((3, 2), 0.5)
    res = modulated_velocity([1.0, 0.0], [-1.0, 0.0], centers, axes, np.zeros(3), config=FREE)
    assert res.weights.sum() == pytest.approx(1.0)
    assert np.argmax(res.weights) == 0
    g = res.gamma
    # Eq. 5.17 product form equals the normalised 1/(Γ − 1)
    prod = np.array([np.prod(np.delete(g - 1, k)) for k in range(3)])
    np.testing.assert_allclose(res.weights, prod / prod.sum(), rtol=1e-12)


def test_inside_point_is_repelled_outward():
    res = modulated_velocity([0.2, 0.1], [-1.0, 0.0], [[0.0, 0.0]], [[1.0, 1.0]], [0.0])
    assert res.inside
    assert res.velocity @ np.array([0.2, 0.1]) > 0
    assert np.hypot(*res.velocity) <= 0.5 + 1e-12


def test_saturation_after_modulation():
    cfg = ModulationConfig(max_speed_mps=0.5)
    x = _boundary_point([0, 0], [0.3, 2.0], 0.0, 0.05) * 1.01
    res = modulated_velocity(x, [-5.0, 0.3], [[0, 0]], [[0.3, 2.0]], [0.0], config=cfg)
    assert np.hypot(*res.velocity) == pytest.approx(0.5)


def test_continuous_mode_is_continuous_across_influence_radius_and_boundary():
    cfg = ModulationConfig(mode="continuous", max_speed_mps=1e9, influence_radius_m=2.0)
    centers, axes = np.array([[0.0, 0.0], [0.0, 3.0]]), np.array([[1.0, 1.0], [0.8, 0.8]])
    xs = np.linspace(-0.5, 4.5, 20001)
    pts = np.stack([xs, np.full_like(xs, 0.4)], 1)
    f = linear_ds(pts, [-6.0, 0.3])
    v = modulated_field(pts, f, centers, axes, np.zeros(2), config=cfg).velocity
    jumps = np.max(np.abs(np.diff(v, axis=0)), axis=1)
    assert jumps.max() < 0.05  # step 2.5e-4 m: a continuous field moves little
    cfg_d = ModulationConfig(mode="default", max_speed_mps=1e9, influence_radius_m=2.0)
    v_d = modulated_field(pts, f, centers, axes, np.zeros(2), config=cfg_d).velocity
    assert np.max(np.abs(np.diff(v_d, axis=0))) > 0.05  # the default mode has the jumps


def test_attractor_as_extra_obstacle_pulls_towards_original_direction():
    x, f = np.array([1.6, 0.0]), np.array([-1.0, 0.5])
    base = modulated_velocity(x, f, [[0, 0]], [[1.0, 1.0]], [0.0], config=FREE).velocity
    cfg = ModulationConfig(max_speed_mps=1e9, influence_radius_m=np.inf, attractor_as_obstacle=True)
    with_att = modulated_velocity(x, f, [[0, 0]], [[1.0, 1.0]], [0.0], config=cfg, attractor=[1.0, 0.5]).velocity

    def ang(a, b):
        return np.arccos(a @ b / np.hypot(*a) / np.hypot(*b))

    assert ang(with_att, f) < ang(base, f)


def test_field_matches_single_point_evaluation():
    rng = np.random.default_rng(3)
    centers = rng.uniform(-3, 3, (6, 2))
    axes = rng.uniform(0.2, 0.6, (6, 2))
    ang = rng.uniform(0, 3, 6)
    vel = rng.normal(size=(6, 2))
    om = rng.normal(size=6)
    pts = rng.uniform(-4, 4, (30, 2))
    f = linear_ds(pts, [1.0, 1.0], [0.2, 0.0])
    res = modulated_field(pts, f, centers, axes, ang, None, vel, om)
    for k in range(30):
        one = modulated_velocity(pts[k], f[k], centers, axes, ang, None, vel, om)
        np.testing.assert_allclose(one.velocity, res.velocity[k], atol=1e-14)


@pytest.mark.parametrize("mode", ["default", "continuous"])
@pytest.mark.parametrize("tail", [True, False])
@pytest.mark.parametrize("att_obs", [True, False])
def test_single_point_fast_path_equals_batched_field(mode, tail, att_obs):
    rng = np.random.default_rng(5)
    cfg = ModulationConfig(mode=mode, tail_effect=tail, attractor_as_obstacle=att_obs, gamma_c=2.0,
                           influence_radius_m=2.5, max_speed_mps=0.7)
    for trial in range(40):
        n = int(rng.integers(1, 8))
        centers = rng.uniform(-3, 3, (n, 2))
        axes = rng.uniform(0.2, 1.2, (n, 2))
        ang = rng.uniform(-3, 3, n)
        refs = centers + rng.uniform(-0.5, 0.5, (n, 2))
        vel = rng.normal(size=(n, 2))
        om = rng.normal(size=n)
        pts = rng.uniform(-4, 4, (10, 2))
        xa = rng.uniform(-2, 2, 2)
        f = linear_ds(pts, xa, [0.2, 0.0])
        res = modulated_field(pts, f, centers, axes, ang, refs, vel, om, cfg, xa)
        for k in range(10):
            one = modulated_velocity(pts[k], f[k], centers, axes, ang, refs, vel, om, cfg, xa)
            np.testing.assert_allclose(one.velocity, res.velocity[k], atol=1e-12)
            np.testing.assert_allclose(one.gamma, res.gamma[k], rtol=1e-12)
            np.testing.assert_allclose(one.weights, res.weights[k], atol=1e-12)
            assert one.inside == res.inside[k]


def test_thesis_loop_baseline_equals_vectorised_default_in_thesis_settings():
    from pipeline.planning.baseline import loop_modulated_velocity

    rng = np.random.default_rng(0)
    cfg = ModulationConfig(tail_effect=True, obstacle_velocity_decay=False, influence_radius_m=np.inf,
                           max_speed_mps=1e9, min_basis_cos=0.0)
    checked = 0
    for _ in range(60):
        n = int(rng.integers(1, 6))
        c = rng.uniform(-5, 5, (n, 2))
        a = rng.uniform(0.2, 1, (n, 2))
        th = rng.uniform(-3, 3, n)
        vel = rng.normal(size=(n, 2))
        om = rng.normal(size=n)
        x = rng.uniform(-7, 7, 2)
        g, _, _ = ellipse_gamma(x, c, a, th)
        if g.min() < 1.05:
            continue
        f = -(x - rng.uniform(-1, 1, 2))
        v1 = modulated_velocity(x, f, c, a, th, None, vel, om, config=cfg).velocity
        obs = [dict(center=c[k], axes=a[k], angle=th[k], lin_vel=vel[k], ang_vel=om[k]) for k in range(n)]
        np.testing.assert_allclose(v1, loop_modulated_velocity(x, f, obs), atol=1e-8)
        checked += 1
    assert checked > 30
