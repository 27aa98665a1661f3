"""Per-step crowd measures (density around the robot, discomfort) and pedestrians' path efficiency."""

from __future__ import annotations

import numpy as np
import pytest

from sim.crowd.metrics import path_efficiency


def _meter(discomfort_m=0.2):
    from experiments.config import MetricsConfig
    from experiments.metrics import StepMeter

    return StepMeter(MetricsConfig(discomfort_m=discomfort_m))


def _measure(meter, pos, radii, target_index=-1, pose=(0.0, 0.0, 0.0)):
    pos = np.asarray(pos, float)
    act = np.all(np.isfinite(pos), axis=1)
    return meter.measure(np.asarray(pose), pos, np.asarray(radii, float), act, target_index,
                         None if target_index < 0 else np.zeros(2), np.zeros(0), np.zeros(0))


def test_density_counts_present_people_within_the_radius():
    m = _measure(_meter(), [[1.0, 0.0], [0.0, 2.4], [3.0, 0.0], [np.nan, np.nan]], [0.3] * 4)
    assert m.density_2_5m == pytest.approx(2 / (np.pi * 2.5**2))
    assert m.density_5m == pytest.approx(3 / (np.pi * 25.0))


def test_discomfort_uses_the_capsule_surface_distance_and_excludes_the_target():
    meter = _meter()
    # Beside the rear disc (x = -0.5) at surface distances 0.5, 0.15, 0.1 and absent.
    flags = [_measure(meter, [[-0.5, y]], [0.3]).discomfort for y in (1.2, 0.85, 0.8, np.nan)]
    assert flags == [False, True, True, False]
    m = _measure(meter, [[-0.5, 0.8]], [0.3])
    assert m.clearance_pedestrians_m == pytest.approx(0.1)
    # the same person as the target: its clearance is reported apart, no discomfort
    m = _measure(meter, [[-0.5, 0.8]], [0.3], target_index=0)
    assert not m.discomfort and m.clearance_target_m == pytest.approx(0.1)
    assert m.clearance_pedestrians_m == np.inf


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
