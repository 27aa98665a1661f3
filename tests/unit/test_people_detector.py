"""Simulated people detector: 10 Hz, misses, false positives, noise (thesis §3.1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.types import PeopleDetections
from sim.people_detector import PeopleDetectorConfig, SimulatedPeopleDetector

ROBOT = np.array([1.0, -2.0, 0.3])


def _ring(n=10, r=3.0):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return ROBOT[:2] + r * np.column_stack([np.cos(a), np.sin(a)])


def test_runs_at_10_hz_and_repeats_the_last_list_in_between():
    det = SimulatedPeopleDetector(PeopleDetectorConfig(), np.random.default_rng(0))
    people = _ring()
    outs = [det.step(k * 0.05, ROBOT, people) for k in range(200)]  # 20 Hz control for 10 s
    assert all(isinstance(o, PeopleDetections) for o in outs)
    fresh = [o.fresh for o in outs]
    assert sum(fresh) == 100
    assert fresh[:4] == [True, False, True, False]
    for a, b in zip(outs[::2], outs[1::2]):
        assert not b.fresh and b.t_s == a.t_s
        np.testing.assert_array_equal(a.positions, b.positions)
    # At the physics rate too: one cycle per 0.1 s exactly, without drift.
    det.reset()
    n = sum(det.step(k * 0.002, ROBOT, people).fresh for k in range(5000))
    assert n == 100


def test_false_positive_rate_matches_configuration():
    cfg = PeopleDetectorConfig(false_positive_rate=0.3, min_range_m=0.5, max_range_m=6.0)
    det = SimulatedPeopleDetector(cfg, np.random.default_rng(1))
    cycles = 20000
    fps = []
    for k in range(cycles):
        out = det.step(k * 0.1, ROBOT, np.zeros((0, 2)))
        assert out.fresh
        fps.append(out.positions)
    fps = np.vstack(fps)
    lam = cfg.false_positive_rate * cycles
    assert abs(len(fps) - lam) < 4 * math.sqrt(lam)
    r = np.linalg.norm(fps - ROBOT[:2], axis=1)
    assert r.min() >= 0.5 and r.max() <= 6.0
    # Uniform in area: P(r² < (r_min² + r_max²)/2) = 1/2.
    frac = np.mean(r**2 < 0.5 * (0.25 + 36.0))
    assert abs(frac - 0.5) < 4 * math.sqrt(0.25 / len(fps))


def test_miss_rate_and_noise_match_configuration():
    cfg = PeopleDetectorConfig(miss_rate=0.15, false_positive_rate=0.0, position_noise_m=0.05)
    det = SimulatedPeopleDetector(cfg, np.random.default_rng(2))
    people = _ring(10)
    cycles = 5000
    hits = 0
    errors = []
    for k in range(cycles):
        out = det.step(k * 0.1, ROBOT, people)
        truth = det.last_truth
        assert np.all(truth >= 0)
        hits += len(truth)
        errors.append(out.positions - people[truth])
    trials = cycles * len(people)
    p = cfg.miss_rate
    misses = trials - hits
    assert abs(misses - p * trials) < 4 * math.sqrt(trials * p * (1 - p))
    err = np.vstack(errors)
    assert np.all(np.abs(err.std(axis=0) / 0.05 - 1.0) < 0.03)
    assert np.all(np.abs(err.mean(axis=0)) < 4 * 0.05 / math.sqrt(len(err)))


def test_only_present_visible_people_in_range_are_reported():
    cfg = PeopleDetectorConfig(miss_rate=0.0, false_positive_rate=0.0, position_noise_m=0.0,
                               max_range_m=6.0)
    det = SimulatedPeopleDetector(cfg, np.random.default_rng(3))
    people = np.array([[2.0, -2.0], [7.5, -2.0], [np.nan, np.nan], [1.0, 0.0], [1.0, -4.0]])
    visible = np.array([True, True, True, False, True])
    out = det.step(0.0, ROBOT, people, visible)
    assert sorted(det.last_truth.tolist()) == [0, 4]
    got = out.positions[np.argsort(det.last_truth)]
    np.testing.assert_allclose(got, people[[0, 4]])


def test_field_of_view_limits_detections_and_false_positives():
    cfg = PeopleDetectorConfig(miss_rate=0.0, false_positive_rate=2.0, fov_rad=math.pi / 2)
    det = SimulatedPeopleDetector(cfg, np.random.default_rng(4))
    behind = ROBOT[:2] - 2.0 * np.array([math.cos(ROBOT[2]), math.sin(ROBOT[2])])
    for k in range(200):
        out = det.step(k * 0.1, ROBOT, behind[None])
        assert np.all(det.last_truth == -1)
        rel = out.positions - ROBOT[:2]
        bearing = (np.arctan2(rel[:, 1], rel[:, 0]) - ROBOT[2] + np.pi) % (2 * np.pi) - np.pi
        assert np.all(np.abs(bearing) <= math.pi / 4 + 1e-9)


def test_same_seed_same_detections():
    people = _ring()
    a = SimulatedPeopleDetector(PeopleDetectorConfig(), np.random.default_rng(9))
    b = SimulatedPeopleDetector(PeopleDetectorConfig(), np.random.default_rng(9))
    for k in range(50):
        np.testing.assert_array_equal(a.step(k * 0.1, ROBOT, people).positions,
                                      b.step(k * 0.1, ROBOT, people).positions)


@pytest.mark.parametrize("bad", [dict(rate_hz=0.0), dict(miss_rate=1.5),
                                 dict(false_positive_rate=-1.0), dict(min_range_m=7.0)])
def test_bad_configuration_is_rejected(bad):
    with pytest.raises(ValueError):
        PeopleDetectorConfig(**bad)
