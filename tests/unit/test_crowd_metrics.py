"""Crowd metrics: density around the robot, discomfort, pedestrians' path efficiency."""

from __future__ import annotations

import numpy as np
import pytest

from sim.crowd.metrics import crowd_density, density_around, discomfort, path_efficiency


def test_density_counts_present_people_within_the_radius():
    pos = np.array([[[1.0, 0.0], [0.0, 2.4], [3.0, 0.0], [np.nan, np.nan]]])
    d = density_around(np.zeros((1, 2)), pos, 2.5)
    assert d[0] == pytest.approx(2 / (np.pi * 2.5**2))
    out = crowd_density(np.zeros((1, 2)), pos)
    assert out["r5"]["mean_ppsm"] == pytest.approx(3 / (np.pi * 25.0))


def test_discomfort_uses_the_capsule_surface_distance():
    seg = np.array([[[0.05, 0.0], [-0.5, 0.0]]] * 4)
    # Beside the rear disc at surface distances 0.5, 0.15, 0.1 and absent.
    y = np.array([1.2, 0.85, 0.8, np.nan])
    pos = np.stack([np.full(4, -0.5), y], axis=-1)[:, None, :]
    out = discomfort(seg, 0.4, pos, np.array([0.3]))
    assert out["steps"] == 2
    assert out["frequency"] == pytest.approx(2 / 3)
    assert out["min_distance_m"] == pytest.approx(0.1)


def test_path_efficiency_is_one_for_straight_paths_and_splits_reused_bodies():
    t = np.linspace(0.0, 1.0, 11)
    straight = np.column_stack([4 * t, 0 * t])
    zigzag = np.column_stack([4 * t, (np.arange(11) % 2).astype(float)])
    traj = np.stack([straight, zigzag, np.full((11, 2), np.nan)], axis=1)
    eff = path_efficiency(traj)
    np.testing.assert_allclose(eff, [1.0, 4.0 / (10 * np.sqrt(1.16))])
    ids = np.zeros((11, 3), dtype=int)
    ids[6:, 0] = 7  # the first body is a second person from step 6 on
    assert len(path_efficiency(traj, ids)) == 3


def test_closest_point_on_segment_properties():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from sim.crowd.geometry import closest_point_on_segment

    coord = st.floats(-10, 10, allow_nan=False)

    @settings(max_examples=200, deadline=None)
    @given(coord, coord, coord, coord, coord, coord, st.floats(0, 1))
    def check(px, py, ax, ay, bx, by, u):
        p, a, b = np.array([px, py]), np.array([ax, ay]), np.array([bx, by])
        c = closest_point_on_segment(p, a, b)
        q = a + u * (b - a)  # any point of the segment is at least as far
        # 1e-6: rounding in near-degenerate segments (|b - a| ~ 1e-8) reaches ~6e-8.
        assert np.linalg.norm(p - c) <= np.linalg.norm(p - q) + 1e-6

    check()
