"""LIDAR: analytic ranges to walls and cylinders, occlusion, no self-hits, backends agree."""

import numpy as np
import pytest

from sim import constants as C
from sim.config import LidarConfig, ObstacleSpec, WorldSpec
from sim.pedestrians import PedestrianSpec
from sim.world import World

NOISELESS = LidarConfig(range_noise_std_m=0.0, beams=360)


def _world(obstacles=(), peds=(), lidar=NOISELESS):
    return World(WorldSpec(obstacles=tuple(obstacles), pedestrians=tuple(peds), lidar=lidar),
                 np.random.default_rng(0))


def _front(world):
    return next(s for s in world.scans() if s.sensor == "front")


def test_robot_never_sees_itself_in_an_empty_world():
    world = _world()
    for scan in world.scans():
        assert np.all(np.isinf(scan.ranges_m)), scan.sensor


def test_range_to_a_wall_matches_the_analytic_value():
    # Wall face at x = 3 (thickness 0.2, centred at x = 3.1), robot at the origin facing +x.
    world = _world([ObstacleSpec(shape="wall", start=(3.1, -20), end=(3.1, 20), thickness_m=0.2,
                                 height_m=2.0)])
    scan = _front(world)
    x0 = C.FOOTPRINT_FRONT_X_M - 0.05 + 0.035  # front lidar x in the world (robot at 0, 0)
    a = scan.angles_rad
    sel = np.abs(a) < np.deg2rad(60)
    expected = (3.0 - x0) / np.cos(a[sel])
    assert np.max(np.abs(scan.ranges_m[sel] - expected)) < 1e-3


def test_range_to_a_cylinder_matches_the_analytic_value():
    cx, cy, r = 2.5, 0.7, 0.3
    world = _world([ObstacleSpec(shape="circle", center=(cx, cy), radius_m=r, height_m=2.0)])
    scan = _front(world)
    o = np.array([0.035, 0.0])
    d = np.stack([np.cos(scan.angles_rad), np.sin(scan.angles_rad)], 1)
    oc = o - np.array([cx, cy])
    b = d @ oc
    disc = b**2 - (oc @ oc - r**2)
    t_all = -b - np.sqrt(np.maximum(disc, 0.0))
    hit = (disc > 0) & (t_all > 0)
    t = t_all[hit]
    assert hit.sum() >= 5
    assert np.all(np.isfinite(scan.ranges_m[hit]))
    assert np.max(np.abs(scan.ranges_m[hit] - t)) < 1e-3
    clear_miss = ~hit & ((disc < -0.01) | (t_all < 0))
    assert np.all(np.isinf(scan.ranges_m[clear_miss]))


def test_occluded_pedestrian_is_not_seen():
    near = PedestrianSpec(start=(2.0, 0.0), radius_m=0.25)
    far = PedestrianSpec(start=(4.0, 0.0), radius_m=0.2)  # fully behind the near one
    world = _world(peds=[near, far])
    scan = _front(world)
    finite = scan.ranges_m[np.isfinite(scan.ranges_m)]
    assert finite.size > 0
    assert finite.max() < 2.0  # every return is from the near pedestrian's front face


def test_ranges_beyond_max_range_are_inf():
    world = _world([ObstacleSpec(shape="circle", center=(8.0, 0.0), radius_m=0.5)])
    assert np.all(np.isinf(_front(world).ranges_m))


def test_rangefinder_ring_agrees_with_multiray():
    obstacles = [ObstacleSpec(shape="circle", center=(2.0, 1.0), radius_m=0.4),
                 ObstacleSpec(shape="box", center=(-2.0, -1.5), half_extents=(0.5, 0.3)),
                 ObstacleSpec(shape="ellipse", center=(0.5, -2.5), semi_axes=(0.6, 0.3), angle_rad=0.4)]
    lidar_rf = LidarConfig(range_noise_std_m=0.0, beams=90, backend="rangefinder",
                           sensor_interval_s=0.0)
    lidar_mr = LidarConfig(range_noise_std_m=0.0, beams=90, backend="multiray")
    w_rf = _world(obstacles, lidar=lidar_rf)
    w_mr = _world(obstacles, lidar=lidar_mr)
    for w in (w_rf, w_mr):
        w.advance(0.1)
    for s_rf, s_mr in zip(w_rf.scans(), w_mr.scans()):
        both = np.isfinite(s_rf.ranges_m) & np.isfinite(s_mr.ranges_m)
        assert both.sum() > 10
        # Grazing beams at an object's silhouette may differ; everything else must agree.
        assert np.sum(np.isfinite(s_rf.ranges_m) != np.isfinite(s_mr.ranges_m)) <= 2
        assert np.max(np.abs(s_rf.ranges_m[both] - s_mr.ranges_m[both])) < 1e-3


def test_range_noise_depends_on_the_seed():
    ob = [ObstacleSpec(shape="circle", center=(2.0, 0.0), radius_m=0.5)]
    noisy = LidarConfig(range_noise_std_m=0.02)
    a = World(WorldSpec(obstacles=tuple(ob), lidar=noisy), np.random.default_rng(1)).scans()[0]
    b = World(WorldSpec(obstacles=tuple(ob), lidar=noisy), np.random.default_rng(1)).scans()[0]
    c = World(WorldSpec(obstacles=tuple(ob), lidar=noisy), np.random.default_rng(2)).scans()[0]
    fin = np.isfinite(a.ranges_m)
    assert np.array_equal(a.ranges_m, b.ranges_m)
    assert not np.array_equal(a.ranges_m[fin], c.ranges_m[fin])
