"""Hypothesis properties of the DS modulation and the planner."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from pipeline.planning import DSPlanner, ModulationConfig, PlannerConfig, linear_ds, modulated_field
from pipeline.planning.modulation import ellipse_gamma
from pipeline.types import Obstacles, RobotState, Target

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])
finite = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)
axis = st.floats(0.05, 3.0)
angle = st.floats(-4.0, 4.0)
MODES = st.sampled_from(["default", "continuous"])


@settings(max_examples=150, **SETTINGS)
@given(
    cx=finite, cy=finite, a=axis, b=axis, th=angle, phi=st.floats(0.0, 2 * np.pi),
    fx=finite, fy=finite, mode=MODES, tail=st.booleans(),
)
def test_boundary_inward_normal_component_is_nonpositive(cx, cy, a, b, th, phi, fx, fy, mode, tail):
    c = np.array([cx, cy])
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    x = c + R @ np.array([a * np.cos(phi), b * np.sin(phi)])
    cfg = ModulationConfig(mode=mode, tail_effect=tail, max_speed_mps=1e9)
    res = modulated_field(x[None], np.array([[fx, fy]]), c[None], [[a, b]], [th], config=cfg)
    _, n, _ = ellipse_gamma(x, c[None], [[a, b]], [th])
    inward = -(res.velocity[0] @ n[0, 0])
    assert inward <= 1e-9 * max(1.0, np.hypot(fx, fy))


@settings(max_examples=100, **SETTINGS)
@given(
    a=axis, b=axis, th=angle, far=st.floats(3.5, 1e3), dir_=st.floats(0, 2 * np.pi),
    ax_=finite, ay=finite, mode=MODES,
)
def test_far_away_field_equals_original_ds(a, b, th, far, dir_, ax_, ay, mode):
    cfg = ModulationConfig(mode=mode, influence_radius_m=3.0, max_speed_mps=1e9)
    x = (far + max(a, b)) * np.array([np.cos(dir_), np.sin(dir_)])
    f = linear_ds(x[None], [ax_, ay])
    res = modulated_field(x[None], f, [[0.0, 0.0]], [[a, b]], [th], config=cfg)
    np.testing.assert_allclose(res.velocity, f, rtol=1e-12, atol=1e-12)


@settings(max_examples=60, **SETTINGS)
@given(a=axis, b=axis, th=angle, dist=st.floats(1e3, 1e5), dir_=st.floats(0, 2 * np.pi))
def test_modulation_vanishes_with_distance_without_influence_cutoff(a, b, th, dist, dir_):
    cfg = ModulationConfig(influence_radius_m=np.inf, max_speed_mps=1e12)
    x = dist * np.array([np.cos(dir_), np.sin(dir_)])
    f = linear_ds(x[None], [0.0, 0.0]) + np.array([0.3 * dist, 0.0])
    res = modulated_field(x[None], f, [[0.0, 0.0]], [[a, b]], [th], config=cfg)
    rel = np.hypot(*(res.velocity[0] - f[0])) / np.hypot(*f[0])
    assert rel < 10.0 * max(a, b) / dist


def _separated_scene(rng, n_obs):
    """n_obs ellipses whose bounding circles are ≥ 0.3 m apart, an attractor and starts outside."""
    centers, axes = [], []
    tries = 0
    while len(centers) < n_obs and tries < 500:
        tries += 1
        c = rng.uniform(-3, 3, 2)
        ax = rng.uniform(0.2, 1.0, 2)
        if all(np.hypot(*(c - c2)) > ax.max() + a2.max() + 0.3 for c2, a2 in zip(centers, axes)):
            centers.append(c)
            axes.append(ax)
    centers, axes = np.array(centers), np.array(axes)
    angles = rng.uniform(-np.pi, np.pi, len(centers))

    def clear(p, pad):
        g, _, _ = ellipse_gamma(p, centers, axes + pad, angles)
        return np.all(g >= 1.0, axis=1)

    attractor = None
    for _ in range(200):
        p = rng.uniform(-4, 4, (1, 2))
        if clear(p, 0.3)[0]:
            attractor = p[0]
            break
    starts = rng.uniform(-6, 6, (60, 2))
    starts = starts[clear(starts, 0.05)][:16]
    return centers, axes, angles, attractor, starts


def _integrate_field(x0, attractor, centers, axes, angles, cfg, t_end_s=30.0):
    """The modulated field integrated from every start at once with an adaptive step (RK45,
    scipy ``solve_ivp``), stopped when a path crosses an obstacle boundary (Γ = 1) or all are
    within 0.02 m of the attractor.  Returns (end positions, min Γ over the steps, entered).

    A fixed explicit Euler step is not a test of the continuous DS: at the 2 m/s saturation a
    0.02 s step moves 4 cm, and a path that grazes a 0.2 m wide ellipse (continuous min Γ 1.0075)
    jumps across its boundary."""
    m = len(x0)

    def rhs(_t, y):
        p = y.reshape(m, 2)
        return modulated_field(p, linear_ds(p, attractor), centers, axes, angles,
                               config=cfg).velocity.ravel()

    def entered(_t, y):  # changes sign where a path crosses a boundary
        return float(ellipse_gamma(y.reshape(m, 2), centers, axes, angles)[0].min()) - 1.0

    def converged(_t, y):
        return float(np.max(np.hypot(*(y.reshape(m, 2) - attractor).T))) - 0.02

    entered.terminal = converged.terminal = True
    sol = solve_ivp(rhs, (0.0, t_end_s), np.asarray(x0, float).ravel(), method="RK45",
                    rtol=1e-6, atol=1e-8, events=(entered, converged))
    min_gamma = min(entered(0.0, y) for y in sol.y.T) + 1.0
    return sol.y[:, -1].reshape(m, 2), min_gamma, sol.t_events[0].size > 0


@settings(max_examples=50, **SETTINGS)
@given(seed=st.integers(0, 2**32 - 1), n_obs=st.integers(1, 3), mode=MODES)
@example(seed=14263, n_obs=1, mode="default")  # grazes a thin ellipse: min Γ 1.0075
def test_integrated_field_never_enters_and_converges_to_attractor(seed, n_obs, mode):
    rng = np.random.default_rng(seed)
    centers, axes, angles, attractor, x = _separated_scene(rng, n_obs)
    if attractor is None or len(x) == 0:
        return
    cfg = ModulationConfig(mode=mode, max_speed_mps=2.0, influence_radius_m=3.0)
    end, min_gamma, entered = _integrate_field(x, attractor, centers, axes, angles, cfg)
    assert not entered and min_gamma >= 1.0, f"a trajectory entered an obstacle (min Γ {min_gamma})"
    err = np.hypot(*(end - attractor).T)
    assert np.max(err) < 0.05, f"not converged: {np.sort(err)[-3:]}"


def test_integration_detects_a_path_through_an_obstacle():
    """The check above is not vacuous: without modulation (no obstacle within the influence
    radius) the linear DS runs straight through an obstacle and the integration says so."""
    centers, axes, angles = np.array([[0.0, 0.0]]), np.array([[0.3, 0.6]]), np.array([0.4])
    starts, attractor = np.array([[-3.0, 0.1], [-2.0, -0.2]]), np.array([3.0, 0.0])
    off = ModulationConfig(mode="default", max_speed_mps=2.0, influence_radius_m=1e-9)
    _, min_gamma, entered = _integrate_field(starts, attractor, centers, axes, angles, off)
    assert entered and min_gamma <= 1.0 + 1e-6
    on = ModulationConfig(mode="default", max_speed_mps=2.0, influence_radius_m=3.0)
    end, min_gamma, entered = _integrate_field(starts, attractor, centers, axes, angles, on)
    assert not entered and min_gamma > 1.0
    assert np.max(np.hypot(*(end - attractor).T)) < 0.05


obstacle_rows = st.lists(
    st.tuples(finite, finite, st.floats(0.0, 20.0), st.floats(0.0, 20.0), angle,
              st.floats(-5, 5), st.floats(-5, 5), st.floats(-3, 3), st.floats(0.0, 2.0)),
    min_size=0, max_size=8,
)


@settings(max_examples=150, **SETTINGS)
@given(
    rows=obstacle_rows, rx=finite, ry=finite, tx=finite, ty=finite,
    tvx=st.floats(-5, 5), tvy=st.floats(-5, 5), use_target=st.booleans(),
    gx=finite, gy=finite,
    mode=st.sampled_from(["default", "continuous", "reference_compat"]),
    attractor=st.sampled_from(["target", "side", "local", "goal"]),
    vmax=st.floats(0.05, 3.0),
)
def test_planner_output_is_finite_and_saturated_for_any_finite_input(
    rows, rx, ry, tx, ty, tvx, tvy, use_target, gx, gy, mode, attractor, vmax
):
    if rows:
        arr = np.array(rows)
        obs = Obstacles(center=arr[:, 0:2], axes_m=arr[:, 2:4], angle_rad=arr[:, 4],
                        velocity=arr[:, 5:7], angular_velocity_radps=arr[:, 7], margin_m=arr[:, 8])
    else:
        obs = Obstacles()
    target = Target(position=[tx, ty], velocity=[tvx, tvy], track_id=1, visible=True) if use_target else None
    planner = DSPlanner(PlannerConfig(mode=mode, attractor=attractor, max_speed_mps=vmax))
    for k in range(2):
        out = planner.step(RobotState(t_s=0.05 * k, pose=[rx, ry, 0.0]), obs, target, np.array([gx, gy]), 0.05 * k)
        assert np.all(np.isfinite(out.xi_dot))
        assert np.hypot(*out.xi_dot) <= vmax * (1 + 1e-12)
        assert out.status in ("ok", "inside", "no_target", "fallback")


@settings(max_examples=60, **SETTINGS)
@given(rows=obstacle_rows, nan_row=st.integers(0, 7), rx=finite, ry=finite)
def test_nan_obstacles_are_dropped_not_propagated(rows, nan_row, rx, ry):
    rows = list(rows) + [(np.nan, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)]
    arr = np.array(rows, dtype=float)
    k = nan_row % len(arr)
    arr[k, 0] = np.nan
    obs = Obstacles(center=arr[:, 0:2], axes_m=arr[:, 2:4], angle_rad=arr[:, 4],
                    velocity=arr[:, 5:7], angular_velocity_radps=arr[:, 7], margin_m=arr[:, 8])
    out = DSPlanner().step(RobotState(t_s=0.0, pose=[rx, ry, 0.0]), obs, None, np.array([1.0, 2.0]), 0.0)
    assert np.all(np.isfinite(out.xi_dot)) and np.hypot(*out.xi_dot) <= 0.5 + 1e-12
    assert np.isnan(out.gamma[k]) and out.weights[k] == 0.0


@settings(max_examples=150, **SETTINGS)
@given(
    c1=st.tuples(st.floats(-3, 3), st.floats(-3, 3)), c2=st.tuples(st.floats(-3, 3), st.floats(-3, 3)),
    a1=st.tuples(st.floats(0.05, 2.0), st.floats(0.05, 2.0)), a2=st.tuples(st.floats(0.05, 2.0), st.floats(0.05, 2.0)),
    t1=angle, t2=angle,
)
def test_exact_ellipse_overlap_agrees_with_dense_sampling(c1, c2, a1, a2, t1, t2):
    from pipeline.planning.reference_points import _pair_overlap_exact, ellipse_matrices

    c1, c2, a1, a2 = map(np.asarray, (c1, c2, a1, a2))
    exact = _pair_overlap_exact(c1[None], a1[None], np.array([t1]), c2[None], a2[None], np.array([t2]))[0]
    th = np.linspace(0, 2 * np.pi, 20000, endpoint=False)
    R = np.array([[np.cos(t1), -np.sin(t1)], [np.sin(t1), np.cos(t1)]])
    A1, A2 = ellipse_matrices([a1, a2], [t1, t2])
    boundary = np.stack([a1[0] * np.cos(th), a1[1] * np.sin(th)], 1) @ R.T + c1
    d = boundary - c2
    qmin = np.min(np.einsum("ni,ij,nj->n", d, A2, d))
    contained = (c1 - c2) @ A2 @ (c1 - c2) <= 1 or (c2 - c1) @ A1 @ (c2 - c1) <= 1
    if contained or qmin < 0.995:
        assert exact
    elif qmin > 1.005:
        assert not exact


@settings(max_examples=80, **SETTINGS)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 30), spread=st.floats(0.5, 6.0))
def test_shared_reference_point_inside_union_of_each_cluster(seed, n, spread):
    from pipeline.planning import cluster_reference_points, pairwise_overlap
    from pipeline.planning.reference_points import points_in_ellipses

    rng = np.random.default_rng(seed)
    c = rng.uniform(-spread, spread, (n, 2))
    ax = rng.uniform(0.05, 1.5, (n, 2))
    ang = rng.uniform(-np.pi, np.pi, n)
    refs, labels = cluster_reference_points(c, ax, ang)
    inside = points_in_ellipses(refs, c, ax, ang, tol=1e-9)
    for lab in np.unique(labels):
        members = np.flatnonzero(labels == lab)
        assert np.all(refs[members] == refs[members[0]])
        assert inside[members[0], members].any()
    i, j, ov = pairwise_overlap(c, ax, ang)
    assert np.all(labels[i[ov]] == labels[j[ov]])
    # members of different clusters never overlap
    assert not np.any(ov & (labels[i] != labels[j]))


wide = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e300, max_value=1e300)


@settings(max_examples=120, **SETTINGS)
@given(rx=wide, ry=wide, tx=wide, ty=wide, tvx=wide, tvy=wide, gx=wide, gy=wide,
       cx=wide, cy=wide, a=st.floats(1e-300, 1e300), use_target=st.booleans(),
       mode=st.sampled_from(["default", "continuous", "reference_compat"]),
       attractor=st.sampled_from(["target", "side", "local", "goal"]))
def test_planner_output_finite_and_bounded_for_extreme_finite_values(
    rx, ry, tx, ty, tvx, tvy, gx, gy, cx, cy, a, use_target, mode, attractor
):
    import warnings

    obs = Obstacles(center=[[cx, cy]], axes_m=[[a, a]], velocity=[[tvy, tvx]])
    target = Target(position=[tx, ty], velocity=[tvx, tvy], track_id=2, visible=True) if use_target else None
    planner = DSPlanner(PlannerConfig(mode=mode, attractor=attractor))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        out = planner.step(RobotState(t_s=0.0, pose=[rx, ry, 0.0]), obs, target, np.array([gx, gy]), 0.0)
    assert np.all(np.isfinite(out.xi_dot)) and np.hypot(*out.xi_dot) <= 0.5 * (1 + 1e-12)
