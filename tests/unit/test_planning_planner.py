"""Unit tests of DSPlanner (attractor modes, statuses, bad input)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.planning import DSPlanner, LocalAttractor, PlannerConfig, side_attractor
from pipeline.planning.attractor import project_equilibrium_outside
from pipeline.types import Obstacles, RobotState, Target


def _robot(x=0.0, y=0.0):
    return RobotState(t_s=0.0, pose=[x, y, 0.0])


def _target(pos=(5.0, 0.0), vel=(0.3, 0.0)):
    return Target(position=pos, velocity=vel, track_id=3, confidence=1.0, visible=True)


def test_no_target_and_no_goal_gives_zero_velocity():
    out = DSPlanner().step(_robot(), Obstacles(), None, None, 0.0)
    assert out.status == "no_target"
    np.testing.assert_array_equal(out.xi_dot, 0.0)
    unacquired = Target(position=[1.0, 1.0])
    assert DSPlanner().step(_robot(), Obstacles(), unacquired, None, 0.0).status == "no_target"


def test_goal_used_when_target_missing():
    out = DSPlanner().step(_robot(), Obstacles(), None, np.array([10.0, 0.0]), 0.0)
    assert out.status == "ok"
    np.testing.assert_allclose(out.xi_dot, [0.5, 0.0])
    np.testing.assert_allclose(out.attractor, [10.0, 0.0])


def test_side_attractor_is_on_geometric_left_of_target_heading():
    xa = side_attractor([0.0, 0.0], [1.0, 0.0], "left", 0.8)
    np.testing.assert_allclose(xa, [0.0, 0.8], atol=1e-15)
    xa = side_attractor([0.0, 0.0], [1.0, 0.0], "right", 0.8)
    np.testing.assert_allclose(xa, [0.0, -0.8], atol=1e-15)


def test_planner_side_mode_targets_the_side_point_with_target_velocity():
    p = DSPlanner(PlannerConfig(attractor="side", side="right"))
    out = p.step(_robot(0.0, -3.0), Obstacles(), _target(), None, 0.0)
    # Alg. 4 puts ξa on the enlarged target (r_max = 0.8, Eq. 8.1); seen from the target (moving
    # with ξ̇a) that is the DS equilibrium, so §5.9 pushes it out by the clearance (0.05 m)
    np.testing.assert_allclose(out.attractor, [5.0, -0.85], atol=1e-5)
    np.testing.assert_allclose(out.attractor_velocity, [0.3, 0.0])
    far = DSPlanner(PlannerConfig(attractor="side", side="right", side_offset_m=1.2))
    np.testing.assert_allclose(far.step(_robot(0.0, -3.0), Obstacles(), _target(), None, 0.0).attractor, [5.0, -1.2])
    assert out.gamma.shape == (1,)  # the target obstacle (Eq. 8.1)
    assert out.status == "ok"


def test_target_mode_projects_equilibrium_out_of_the_target_obstacle():
    p = DSPlanner(PlannerConfig(attractor="target"))
    out = p.step(_robot(0.0, 0.0), Obstacles(), _target(vel=(0.0, 0.0)), None, 0.0)
    # equilibrium = attractor (no velocity) is pushed to the enlarged radius 0.8 + clearance,
    # towards the robot (§5.9 case d)
    assert out.diagnostics["attractor_projected"] == 1.0
    assert np.hypot(*(out.attractor - [5.0, 0.0])) == pytest.approx(0.85, rel=1e-3)
    assert out.attractor[0] < 5.0


def test_projection_case_d_equilibrium_on_reference_point():
    xa, moved = project_equilibrium_outside(
        [0.0, 0.0], [1.0, 0.0], 1.0, [[1.0, 0.0]], [[0.6, 0.6]], [0.0], [[1.0, 0.0]], [-3.0, 0.0], 0.05
    )
    assert moved
    eq = xa + [1.0, 0.0]
    assert np.hypot(*(eq - [1.0, 0.0])) == pytest.approx(0.65, rel=1e-4)


def test_nan_obstacle_is_dropped_not_propagated():
    obs = Obstacles(center=[[np.nan, 1.0], [2.0, 0.2]], axes_m=[[0.5, 0.5], [0.4, 0.4]],
                    velocity=[[0.0, 0.0], [np.nan, 0.0]])
    out = DSPlanner().step(_robot(), obs, None, np.array([6.0, 0.0]), 0.0)
    assert np.all(np.isfinite(out.xi_dot))
    assert np.isnan(out.gamma[0]) and np.isfinite(out.gamma[1])
    assert out.weights[0] == 0.0


def test_inside_obstacle_status_and_outward_push():
    obs = Obstacles.circles([[0.3, 0.0]], 1.0)
    out = DSPlanner().step(_robot(), obs, None, np.array([6.0, 0.0]), 0.0)
    assert out.status == "inside"
    assert out.xi_dot[0] < 0  # away from the centre at +x
    assert np.hypot(*out.xi_dot) <= 0.5 + 1e-12


def test_margin_is_added_to_axes():
    obs = Obstacles.circles([[2.0, 0.0]], 0.5, margin_m=[0.6])
    out = DSPlanner().step(_robot(0.95, 0.0), obs, None, np.array([6.0, 0.0]), 0.0)
    assert out.status == "inside"  # 1.05 from the centre < 0.5 + 0.6


def test_perception_copy_of_target_is_replaced_by_target_obstacle():
    obs = Obstacles(center=[[5.0, 0.0], [2.0, 3.0]], axes_m=[[0.3, 0.3], [0.3, 0.3]], track_id=[3, 7])
    out = DSPlanner().step(_robot(), obs, _target(), None, 0.0)
    assert out.gamma.shape == (3,)
    assert np.isnan(out.gamma[0])  # the copy (same track id) is not used twice
    assert np.isfinite(out.gamma[1]) and np.isfinite(out.gamma[2])


def test_local_attractor_swings_back_away_from_obstacle_and_returns():
    la = LocalAttractor(k_attr=3.0, k_rep=5.0, max_theta_dot=1.5)
    heading = np.array([1.0, 0.0])
    la.update([0.0, 0.0], heading, "left", 0.8, np.zeros((0, 2)), 0.05)
    # an obstacle just ahead of the rest point (0, 0.8) pushes the attractor backwards (CCW)
    for _ in range(40):
        xa, theta = la.update([0.0, 0.0], heading, "left", 0.8, [[0.5, 1.0]], 0.05)
    assert theta > 0.05 and xa[0] < 0.0
    assert np.hypot(*xa) == pytest.approx(0.8)
    for _ in range(200):
        xa, theta = la.update([0.0, 0.0], heading, "left", 0.8, np.zeros((0, 2)), 0.05)
    assert abs(theta) < 1e-3
    # never ahead of the rest position
    for _ in range(40):
        xa, theta = la.update([0.0, 0.0], heading, "left", 0.8, [[-0.5, 1.0]], 0.05)
    assert theta >= 0.0


def test_local_mode_planner_runs_and_reset_clears_state():
    p = DSPlanner(PlannerConfig(attractor="local"))
    obs = Obstacles.circles([[5.3, 1.1]], 0.3)
    for k in range(20):
        out = p.step(_robot(0.0, 2.0), obs, _target(), None, 0.05 * k)
    assert np.all(np.isfinite(out.xi_dot))
    assert p._local.theta_a is not None
    p.reset()
    assert p._local.theta_a is None


def test_field_vectorised_and_bounded():
    p = DSPlanner(PlannerConfig(max_speed_mps=0.5))
    obs = Obstacles(center=[[3.5, 0.1], [7, -1], [2, 0]], axes_m=[[0.3, 0.4], [0.3, 0.7], [0.7, 0.3]])
    xs, ys = np.meshgrid(np.linspace(-1, 11, 40), np.linspace(-3, 3, 20))
    pts = np.stack([xs.ravel(), ys.ravel()], 1)
    v = p.field(pts, obs, [10.0, 0.0], [0.0, 0.0])
    assert v.shape == pts.shape
    assert np.all(np.isfinite(v)) and np.all(np.hypot(v[:, 0], v[:, 1]) <= 0.5 + 1e-12)


@pytest.mark.parametrize("mode", ["default", "continuous", "reference_compat"])
def test_all_modes_reach_the_goal_around_thesis_ellipses(mode):
    obs = Obstacles(center=[[3.5, 0.1], [7, -1], [2, 0]], axes_m=[[0.3, 0.4], [0.3, 0.7], [0.7, 0.3]])
    p = DSPlanner(PlannerConfig(mode=mode))
    x = np.array([0.0, -0.5])
    for k in range(700):
        out = p.step(RobotState(t_s=0.05 * k, pose=[x[0], x[1], 0.0]), obs, None, np.array([10.0, 0.0]), 0.05 * k)
        assert out.status == "ok"
        x = x + 0.05 * out.xi_dot
    assert np.hypot(*(x - [10.0, 0.0])) < 0.05


def test_config_validation():
    with pytest.raises(ValueError):
        PlannerConfig(mode="fast")
    with pytest.raises(ValueError):
        PlannerConfig(attractor="nowhere")
    with pytest.raises(ValueError):
        PlannerConfig(side="up")


def test_goal_mode_keeps_target_as_obstacle():
    p = DSPlanner(PlannerConfig(attractor="goal"))
    out = p.step(_robot(), Obstacles(), _target(pos=(3.0, 0.0)), np.array([8.0, 0.0]), 0.0)
    np.testing.assert_allclose(out.attractor, [8.0, 0.0])
    assert out.gamma.shape == (1,) and np.isfinite(out.gamma[0])


def test_enlarge_obstacles_adds_robot_radius_and_safety_margin():
    from pipeline.planning.planner import enlarged_axes

    np.testing.assert_allclose(enlarged_axes([[0.3, 0.4]], 0.3, 0.2), [[0.8, 0.9]])  # Eq. 5.32
    obs = Obstacles.circles([[0.9, 0.0]], 0.5)
    plain = DSPlanner().step(_robot(), obs, None, np.array([6.0, 0.0]), 0.0)
    grown = DSPlanner(PlannerConfig(enlarge_obstacles=True)).step(_robot(), obs, None, np.array([6.0, 0.0]), 0.0)
    assert plain.status == "ok" and grown.status == "inside"  # 0.9 < 0.5 + 0.3 + 0.2


def test_planner_tracks_constant_velocity_target_on_its_side_without_touching_it():
    p = DSPlanner(PlannerConfig(attractor="side", side="left"))
    x, xt, vt, dt = np.array([-5.0, -4.0]), np.array([-6.0, -4.0]), np.array([0.3, 0.0]), 0.05
    for k in range(400):
        tgt = Target(position=xt, velocity=vt, track_id=1, visible=True, radius_m=0.3)
        out = p.step(RobotState(t_s=k * dt, pose=[x[0], x[1], 0.0]), Obstacles(), tgt, None, k * dt)
        x, xt = x + dt * out.xi_dot, xt + dt * vt
        if k > 20:
            assert np.hypot(*(x - xt)) > 0.6  # target radius 0.3 + robot radius 0.3
    np.testing.assert_allclose(x - xt, [0.0, 0.85], atol=0.05)  # on the geometric left


def test_nan_robot_pose_or_target_velocity_is_handled():
    out = DSPlanner().step(RobotState(t_s=0.0, pose=[np.nan, 0.0, 0.0]), Obstacles(), _target(), None, 0.0)
    assert out.status == "fallback"
    np.testing.assert_array_equal(out.xi_dot, 0.0)
    out = DSPlanner().step(_robot(), Obstacles(), _target(vel=(np.nan, 0.0)), None, 0.0)
    assert out.status == "ok" and np.all(np.isfinite(out.xi_dot))
    nan_target = Target(position=[np.nan, 0.0], track_id=1, visible=True)
    assert DSPlanner().step(_robot(), Obstacles(), nan_target, None, 0.0).status == "no_target"


def test_obstacle_velocities_switch_off_plans_as_if_the_walkers_stood_still():
    """use_obstacle_velocities = false: the detected obstacles are static in Eq. 5.13-5.14 (the
    thesis's ch. 8 planner), while the target obstacle keeps the target's velocity."""
    moving = Obstacles(center=[[0.9, 0.3]], axes_m=[[0.6, 0.6]], velocity=[[0.0, -0.6]],
                       angular_velocity_radps=[0.5])
    still = Obstacles(center=[[0.9, 0.3]], axes_m=[[0.6, 0.6]])
    goal = np.array([1.5, 0.0])
    on = DSPlanner().step(_robot(), moving, None, goal, 0.0).xi_dot
    off = DSPlanner(PlannerConfig(use_obstacle_velocities=False))
    np.testing.assert_array_equal(off.step(_robot(), moving, None, goal, 0.0).xi_dot,
                                  DSPlanner().step(_robot(), still, None, goal, 0.0).xi_dot)
    assert np.linalg.norm(on - off.step(_robot(), moving, None, goal, 0.0).xi_dot) > 1e-3
    np.testing.assert_array_equal(off.field([[0.0, 0.0]], moving, goal),
                                  DSPlanner().field([[0.0, 0.0]], still, goal))
    # the target obstacle (Eq. 8.1) is not a detected obstacle: its velocity is still used
    robot = _robot(4.0, -1.2)
    tgt = _target(vel=(0.0, 0.5))
    np.testing.assert_array_equal(off.step(robot, None, tgt, None, 0.0).xi_dot,
                                  DSPlanner().step(robot, None, tgt, None, 0.0).xi_dot)
