"""Social-force pedestrians, on the numpy path and the compiled kernels: goals, no overlap,
robot awareness, obstacles."""

from __future__ import annotations

import numpy as np
import pytest

from sim.crowd.geometry import capsule_surface_distance
from sim.crowd.social_force import SocialForceConfig, SocialForceMotion
from sim.crowd.spawn import CrowdSpec, spawn_crowd
from sim.pedestrians import CrowdContext


@pytest.fixture(autouse=True, params=["numpy", "numba"])
def kernels(request, monkeypatch):
    """Every test here runs on both paths: the numpy reference and the compiled kernels."""
    monkeypatch.setenv("QOLO_KERNELS", request.param)
    return request.param

DT = 0.01


def _ctx(t, pos, vel, radii, robot_xy=(1e3, 1e3), robot_v=(0.0, 0.0), visible=True,
         walls=None, circles=None):
    rx, ry = robot_xy
    seg = np.array([[rx + 0.05, ry], [rx - 0.50, ry]])
    return CrowdContext(
        t_s=t, dt_s=DT, positions=pos, velocities=vel, radii=radii,
        robot_pose=np.array([rx, ry, 0.0]), robot_velocity=np.asarray(robot_v, float),
        robot_segment=seg, robot_radius_m=0.4, robot_visible=visible,
        walls=np.zeros((0, 2, 2)) if walls is None else walls,
        circles=np.zeros((0, 3)) if circles is None else circles,
    )


def _run(model, steps, robot_path=None, visible=True, walls=None, circles=None):
    pos = model.initial_positions()
    vel = np.zeros_like(pos)
    radii = model.radii
    traj = [pos]
    for k in range(steps):
        t = k * DT
        robot_xy, robot_v = ((1e3, 1e3), (0.0, 0.0)) if robot_path is None else robot_path(t)
        pos, vel = model.step(_ctx(t, pos, vel, radii, robot_xy, robot_v, visible, walls, circles))
        traj.append(pos)
    return np.array(traj)


def test_pedestrians_reach_their_goals_in_an_empty_world():
    starts = np.array([[0.0, 0.0], [0.0, 3.0], [5.0, -2.0]])
    goals = np.array([[8.0, 0.0], [-4.0, 3.0], [5.0, 6.0]])
    m = SocialForceMotion(np.arange(3), starts, goals, SocialForceConfig(preferred_speed_mps=1.0),
                          np.full(3, 0.3))
    traj = _run(m, 1500)
    assert np.all(np.linalg.norm(traj[-1] - goals, axis=1) < 0.3)
    assert np.all(m.arrived)
    # Walks at about the preferred speed, never above the cap 1.3 v0.
    speed = np.linalg.norm(np.diff(traj, axis=0), axis=-1) / DT
    assert speed.max() <= 1.3 + 1e-6
    assert 0.9 < np.median(speed[100:400]) < 1.1


def test_dense_crowd_never_overlaps_over_60_s():
    rng = np.random.default_rng(3)
    spec = CrowdSpec(layout="random_crossing", density_ppsm=1.0, region=(-3.0, -3.0, 3.0, 3.0))
    s, g = spawn_crowd(spec, rng)
    p = len(s)
    assert p == 36
    m = SocialForceMotion(np.arange(p), s, g,
                          SocialForceConfig(preferred_speed_mps=1.0, on_goal="swap"),
                          np.full(p, 0.3))
    traj = _run(m, 6000)
    d = np.linalg.norm(traj[:, :, None] - traj[:, None, :], axis=-1) + 9.0 * np.eye(p)
    assert d.min() > 0.6 - 1e-3  # centre distance >= sum of radii - 1 mm: no real overlap
    assert np.all(np.isfinite(traj))
    assert m.goals_reached.sum() > p  # the crowd keeps moving, it does not jam


def _crossing_min_distance(visible: bool) -> float:
    # Ten people walking left in two lanes (one on the robot line); the robot drives right through them at 0.6 m/s.
    starts = np.array([[x, y] for x in (2.0, 3.0, 4.0, 5.0, 6.0) for y in (0.0, 1.0)])
    goals = starts - np.array([12.0, 0.0])
    m = SocialForceMotion(np.arange(10), starts, goals, SocialForceConfig(preferred_speed_mps=1.0),
                          np.full(10, 0.3))

    def robot(t):
        return (-3.0 + 0.6 * t, 0.0), (0.6, 0.0)

    traj = _run(m, 1000, robot_path=robot, visible=visible)
    ts = np.arange(traj.shape[0]) * DT
    robot_x = -3.0 + 0.6 * ts
    seg = np.stack([np.column_stack([robot_x + 0.05, 0 * ts]),
                    np.column_stack([robot_x - 0.50, 0 * ts])], axis=1)
    s = capsule_surface_distance(traj, np.full(10, 0.3), seg[:, None], 0.4)
    return float(s.min())


def test_pedestrians_keep_more_distance_from_a_visible_robot():
    d_visible = _crossing_min_distance(True)
    d_invisible = _crossing_min_distance(False)
    assert d_invisible < 0.0  # CrowdNav-style: they walk through the robot
    assert d_visible > 0.0
    assert d_visible > d_invisible + 0.3


def test_pedestrians_stay_out_of_walls_and_circles():
    walls = np.array([[[-1.0, 1.5], [10.0, 1.5]], [[-1.0, -1.5], [10.0, -1.5]]])
    circles = np.array([[4.0, 0.0, 0.3]])
    starts = np.array([[0.0, 0.0], [0.0, 0.6]])
    goals = np.array([[9.0, 0.0], [9.0, 0.0]])
    m = SocialForceMotion(np.arange(2), starts, goals, SocialForceConfig(preferred_speed_mps=1.0),
                          np.full(2, 0.3))
    traj = _run(m, 2000, walls=walls, circles=circles)
    assert np.all(np.abs(traj[..., 1]) <= 1.5 - 0.3 + 1e-9)
    dc = np.linalg.norm(traj - circles[0, :2], axis=-1)
    assert dc.min() >= 0.6 - 1e-9
    assert np.all(traj[-1, :, 0] > 7.0)  # got past the pillar


@pytest.mark.parametrize("mode", ["swap", "new_goal"])
def test_continuous_crowd_modes_keep_walking(mode):
    starts = np.array([[0.0, 0.0]])
    goals = np.array([[3.0, 0.0]])
    m = SocialForceMotion([0], starts, goals,
                          SocialForceConfig(preferred_speed_mps=1.0, on_goal=mode),
                          np.array([0.3]), goal_region=(-3.0, -3.0, 3.0, 3.0),
                          rng=np.random.default_rng(0))
    _run(m, 3000)
    assert m.goals_reached[0] >= 3
    assert not m.arrived[0]


def test_other_models_pedestrians_are_obstacles():
    # Row 0 is a static pedestrian of another model standing on row 1's path.
    m = SocialForceMotion([1], np.array([[-3.0, 0.05]]), np.array([[3.0, 0.0]]),
                          SocialForceConfig(preferred_speed_mps=1.0), np.array([0.3]))
    pos = np.array([[0.0, 0.0], [-3.0, 0.05]])
    vel = np.zeros_like(pos)
    radii = np.full(2, 0.3)
    dmin = np.inf
    for k in range(800):
        own, v = m.step(_ctx(k * DT, pos, vel, radii))
        pos = pos.copy()
        pos[1] = own[0]
        dmin = min(dmin, np.linalg.norm(pos[1] - pos[0]))
    assert dmin >= 0.6 - 1e-9
    assert pos[1, 0] > 2.5


def test_bad_on_goal_is_rejected():
    with pytest.raises(ValueError, match="on_goal"):
        SocialForceConfig(on_goal="teleport")


def test_pedestrian_spawned_inside_a_visible_robot_is_pushed_out_at_once():
    m = SocialForceMotion([0], np.array([[0.1, 0.05]]), np.array([[5.0, 0.0]]),
                          SocialForceConfig(preferred_speed_mps=1.0), np.array([0.3]))
    pos, vel = m.step(_ctx(0.0, m.initial_positions(), np.zeros((1, 2)), m.radii, (0.0, 0.0)))
    seg = np.array([[0.05, 0.0], [-0.5, 0.0]])
    assert capsule_surface_distance(pos, m.radii, seg, 0.4)[0] >= -1e-9
    assert np.all(np.isfinite(vel))
    # An invisible robot is ignored: no push.
    m.reset(np.random.default_rng(0))
    pos, _ = m.step(_ctx(0.0, m.initial_positions(), np.zeros((1, 2)), m.radii, (0.0, 0.0),
                         visible=False))
    assert capsule_surface_distance(pos, m.radii, seg, 0.4)[0] < -0.5


def test_same_seed_same_crowd_motion():
    spec = CrowdSpec(layout="random_crossing", count=15, region=(-3.0, -3.0, 3.0, 3.0))

    def run(seed):
        rng = np.random.default_rng(seed)
        s, g = spawn_crowd(spec, rng)
        m = SocialForceMotion(np.arange(15), s, g, SocialForceConfig(on_goal="new_goal"),
                              np.full(15, 0.3), goal_region=spec.region, rng=rng)
        return _run(m, 500)

    np.testing.assert_array_equal(run(5), run(5))
