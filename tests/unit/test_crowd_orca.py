"""ORCA pedestrians, on the numpy path and the compiled kernels: collision-free circle crossing,
robot awareness, LP fallback."""

from __future__ import annotations

import numpy as np
import pytest

from crowd_models.orca import _lp2, _lp3
from sim.crowd.geometry import capsule_surface_distance
from sim.crowd.orca import OrcaConfig, OrcaMotion
from sim.crowd.spawn import CrowdSpec, spawn_crowd
from sim.pedestrians import CrowdContext


@pytest.fixture(autouse=True, params=["numpy", "numba"])
def kernels(request, monkeypatch):
    """Every test here runs on both paths: the numpy reference and the compiled kernels."""
    monkeypatch.setenv("QOLO_KERNELS", request.param)
    return request.param

DT = 0.01
FAR_ROBOT = np.array([[100.05, 100.0], [99.5, 100.0]])


def _run(model, steps, robot_seg=FAR_ROBOT, visible=True, walls=None, circles=None):
    pos = model.initial_positions()
    vel = np.zeros_like(pos)
    traj = [pos]
    for k in range(steps):
        ctx = CrowdContext(
            t_s=k * DT, dt_s=DT, positions=pos, velocities=vel, radii=model.radii,
            robot_pose=np.r_[robot_seg.mean(axis=0), 0.0], robot_velocity=np.zeros(2),
            robot_segment=robot_seg, robot_radius_m=0.4, robot_visible=visible,
            walls=np.zeros((0, 2, 2)) if walls is None else walls,
            circles=np.zeros((0, 3)) if circles is None else circles,
        )
        pos, vel = model.step(ctx)
        traj.append(pos)
    return np.array(traj)


@pytest.mark.parametrize("count,seed", [(5, 0), (5, 1), (10, 2)])
def test_circle_crossing_agents_swap_sides_without_collisions(count, seed):
    spec = CrowdSpec(model="orca", layout="circle_crossing", count=count)
    s, g = spawn_crowd(spec, np.random.default_rng(seed))
    m = OrcaMotion(np.arange(count), s, g, OrcaConfig(), np.full(count, 0.3),
                   rng=np.random.default_rng(seed))
    traj = _run(m, 2000)
    d = np.linalg.norm(traj[:, :, None] - traj[:, None, :], axis=-1) + 9.0 * np.eye(count)
    assert d.min() >= 0.6 - 0.005  # sum of radii, 5 mm tolerance
    assert np.all(m.arrived)
    assert np.all(np.linalg.norm(traj[-1] - g, axis=1) < 0.5)
    speed = np.linalg.norm(np.diff(traj, axis=0), axis=-1) / DT
    assert speed.max() <= 1.0 + 1e-6


def _robot_crossing(visible):
    # The robot stands in the middle of the path of five people.
    seg = np.array([[0.05, 0.0], [-0.5, 0.0]])
    starts = np.array([[-4.0, y] for y in (-0.6, -0.3, 0.0, 0.3, 0.6)])[[2, 0, 4]]
    goals = starts + np.array([8.0, 0.0])
    m = OrcaMotion(np.arange(3), starts, goals, OrcaConfig(), np.full(3, 0.3),
                   rng=np.random.default_rng(0))
    traj = _run(m, 1500, robot_seg=seg, visible=visible)
    return capsule_surface_distance(traj, np.full(3, 0.3), seg, 0.4).min(), m


def test_agents_avoid_a_visible_robot_and_ignore_an_invisible_one():
    d_vis, m_vis = _robot_crossing(True)
    d_inv, _ = _robot_crossing(False)
    assert d_inv < -0.3
    assert d_vis > -0.03  # three-disc approximation of the capsule: within 2.5 cm
    assert np.all(m_vis.arrived)


def test_agents_avoid_static_circles_and_walls():
    circles = np.array([[0.0, 0.0, 0.5]])
    walls = np.array([[[-5.0, 1.2], [5.0, 1.2]]])
    starts = np.array([[-4.0, 0.02], [-4.0, 0.8]])
    goals = np.array([[4.0, 0.0], [4.0, 0.8]])
    m = OrcaMotion(np.arange(2), starts, goals, OrcaConfig(), np.full(2, 0.3),
                   rng=np.random.default_rng(1))
    traj = _run(m, 1500, walls=walls, circles=circles)
    assert np.linalg.norm(traj - circles[0, :2], axis=-1).min() >= 0.8 - 0.01
    assert traj[..., 1].max() <= 1.2 - 0.3 + 0.01
    assert np.all(m.arrived)


def test_linear_program_picks_the_closest_feasible_velocity_and_falls_back():
    # Half-plane y <= 0.5 (points on the left of the direction are allowed, RVO2 convention).
    lines = [(0.0, 0.5, -1.0, 0.0)]
    fail, v = _lp2(lines, 2.0, (0.0, 1.0), False)
    assert fail == len(lines)  # feasible
    np.testing.assert_allclose(v, (0.0, 0.5))
    # Infeasible: y <= -0.5 and y >= 0.5; LP3 minimises the largest violation -> y = 0.
    lines = [(0.0, -0.5, -1.0, 0.0), (0.0, 0.5, 1.0, 0.0)]
    fail, v = _lp2(lines, 2.0, (0.3, 1.0), False)
    assert fail < len(lines)
    v = _lp3(lines, 0, fail, 2.0, v)
    assert abs(v[1]) < 1e-9


def test_bad_configuration_is_rejected():
    with pytest.raises(ValueError):
        OrcaConfig(time_horizon_s=0.0)
    with pytest.raises(ValueError):
        OrcaConfig(on_goal="fly")
