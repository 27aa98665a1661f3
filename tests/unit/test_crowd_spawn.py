"""Crowd spawning: no overlaps, density → count, clear zone around the robot."""

from __future__ import annotations

import numpy as np
import pytest

from sim.crowd.spawn import (
    MAX_CROWD_PEOPLE,
    CrowdSpec,
    SpawnError,
    crowd_capacity,
    crowd_count,
    spawn_crowd,
)


def _min_pairwise(x):
    d = np.linalg.norm(x[:, None] - x[None], axis=-1) + 1e9 * np.eye(len(x))
    return d.min()


@pytest.mark.parametrize("seed", range(5))
def test_circle_crossing_matches_crowdnav(seed):
    spec = CrowdSpec(layout="circle_crossing", robot_start=(0.0, -4.0), robot_goal=(0.0, 4.0))
    s, g = spawn_crowd(spec, np.random.default_rng(seed))
    assert s.shape == g.shape == (5, 2)
    r = np.linalg.norm(s, axis=1)
    assert np.all(np.abs(r - 4.0) <= 0.5 * np.sqrt(2) + 1e-9)
    # Goals are across the circle (opposite side, up to the jitter).
    assert np.all(np.linalg.norm(s + g, axis=1) <= np.sqrt(2) + 1e-9)
    assert _min_pairwise(s) >= 0.7 and _min_pairwise(g) >= 0.7
    assert np.all(np.linalg.norm(s - [0.0, -4.0], axis=1) >= 1.3)
    assert np.all(np.linalg.norm(g - [0.0, 4.0], axis=1) >= 1.3)


@pytest.mark.parametrize("density", [0.15, 0.65, 1.0])
def test_random_crossing_count_matches_density_without_overlap(density):
    spec = CrowdSpec(layout="random_crossing", density_ppsm=density, region=(-4, -4, 4, 4),
                     robot_start=(0.0, 0.0), clear_radius_m=1.0)
    s, g = spawn_crowd(spec, np.random.default_rng(7))
    assert len(s) == crowd_count(spec) == round(density * 64)
    assert _min_pairwise(s) >= spec.separation_m - 1e-12
    assert _min_pairwise(g) >= spec.separation_m - 1e-12
    assert np.all(np.abs(s) <= 4.0 - 0.3 + 1e-12)
    assert np.all(np.linalg.norm(s, axis=1) >= 1.3)


def test_corridor_has_two_counter_flows_inside_the_walls():
    spec = CrowdSpec(layout="corridor", density_ppsm=0.65, corridor_width_m=4.0,
                     corridor_length_m=12.0, center=(6.0, 0.0))
    s, g = spawn_crowd(spec, np.random.default_rng(2))
    assert len(s) == round(0.65 * 48)
    assert np.all(np.abs(s[:, 1]) <= 2.0 - 0.3 + 1e-12)
    assert np.all(np.abs(g[:, 1]) <= 2.0 - 0.3 + 1e-12)
    assert np.all((s[:, 0] >= 0.0) & (s[:, 0] <= 12.0))
    heading = np.sign(g[:, 0] - s[:, 0])
    assert (heading > 0).sum() >= 5 and (heading < 0).sum() >= 5
    assert _min_pairwise(s) >= spec.separation_m - 1e-12


def test_same_seed_same_crowd():
    spec = CrowdSpec(layout="random_crossing", count=20)
    a = spawn_crowd(spec, np.random.default_rng(11))
    b = spawn_crowd(spec, np.random.default_rng(11))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_a_density_beyond_the_layout_capacity_is_refused_when_the_spec_is_built():
    with pytest.raises(ValueError, match=r"density_ppsm: 12 people do not fit .* at most 6"):
        CrowdSpec(layout="random_crossing", density_ppsm=3.0, region=(-1, -1, 1, 1))
    with pytest.raises(ValueError, match=r"count: .* do not fit"):
        CrowdSpec(layout="circle_crossing", count=500)


def test_capacity_bounds_every_layout_and_the_shipped_crowds_fit():
    for layout in ("circle_crossing", "corridor", "random_crossing"):
        cap = crowd_capacity(CrowdSpec(layout=layout, count=0))
        assert 1 <= cap <= MAX_CROWD_PEOPLE
        CrowdSpec(layout=layout, count=cap)  # the bound itself is accepted


def test_an_unplaceable_crowd_fails_fast_with_the_key_to_change():
    # Within capacity, but the robot's clear zone covers the whole region: nothing fits.
    spec = CrowdSpec(layout="random_crossing", count=3, region=(-1, -1, 1, 1),
                     robot_start=(0.0, 0.0), clear_radius_m=5.0)
    with pytest.raises(SpawnError, match="could only place 0 of 3") as info:
        spawn_crowd(spec, np.random.default_rng(0))
    assert info.value.key == "crowd.count"


def test_bad_spec_is_rejected():
    with pytest.raises(ValueError, match="layout"):
        CrowdSpec(layout="spiral")
    with pytest.raises(ValueError, match="model"):
        CrowdSpec(model="boids")


@pytest.mark.parametrize("model", ["social_force", "orca", "replay"])
def test_build_crowd_gives_a_motion_model_with_its_rows(model):
    from sim.crowd import build_crowd
    from sim.pedestrians import CrowdContext

    spec = CrowdSpec(model=model, count=6, robot_start=(0.0, -4.0), max_pedestrians=8)
    m, radii = build_crowd(spec, 2, np.random.default_rng(0))  # the shipped ETH/UCY files
    p = len(radii)
    assert p == (8 if model == "replay" else 6)
    np.testing.assert_array_equal(m.indices, 2 + np.arange(p))
    pos0 = m.initial_positions()
    assert pos0.shape == (p, 2)
    allpos = np.vstack([np.zeros((2, 2)), pos0])
    ctx = CrowdContext(t_s=0.0, dt_s=0.01, positions=allpos, velocities=np.zeros_like(allpos),
                       radii=np.r_[0.25, 0.25, radii], robot_pose=np.array([0.0, -4.0, 0.0]),
                       robot_velocity=np.zeros(2),
                       robot_segment=np.array([[0.05, -4.0], [-0.5, -4.0]]),
                       robot_radius_m=0.4, robot_visible=True)
    pos, vel = m.step(ctx)
    assert pos.shape == vel.shape == (p, 2)
    m.reset(np.random.default_rng(1))


def test_corridor_crowd_stays_between_its_walls_and_keeps_flowing():
    from sim.crowd import SocialForceConfig, SocialForceMotion, corridor_walls
    from sim.pedestrians import CrowdContext

    spec = CrowdSpec(layout="corridor", count=16, corridor_width_m=3.0, corridor_length_m=10.0,
                     on_goal="swap")
    walls = corridor_walls(spec)
    assert walls.shape == (2, 2, 2)
    s, g = spawn_crowd(spec, np.random.default_rng(4))
    m = SocialForceMotion(np.arange(16), s, g, SocialForceConfig(on_goal="swap"),
                          np.full(16, 0.3))
    pos, vel = m.initial_positions(), np.zeros((16, 2))
    for k in range(2000):
        ctx = CrowdContext(t_s=k * 0.01, dt_s=0.01, positions=pos, velocities=vel,
                           radii=m.radii, robot_pose=np.array([50.0, 50.0, 0.0]),
                           robot_velocity=np.zeros(2),
                           robot_segment=np.array([[50.05, 50.0], [49.5, 50.0]]),
                           robot_radius_m=0.4, robot_visible=True, walls=walls)
        pos, vel = m.step(ctx)
        assert np.all(np.abs(pos[:, 1]) <= 1.5 - 0.3 + 1e-9)
    assert m.goals_reached.sum() >= 8
