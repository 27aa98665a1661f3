"""Tracking (Hungarian association, birth/death, stable IDs) and the velocity filters."""

import numpy as np
import pytest

from pipeline.perception import Perception, PerceptionConfig
from pipeline.perception.common import Detections
from pipeline.perception.tracking import MultiTargetTracker, TrackerConfig, associate
from pipeline.perception.velocity import (
    finite_difference,
    kalman_init_cov,
    kalman_predict,
    kalman_update,
    linear_weight_velocity,
    linear_weights,
)
from tests.unit.perception_synth import robot_at, synth_scans

DT = 0.05


def test_associate_respects_gates():
    pred = np.array([[0.0, 0.0], [5.0, 0.0]])
    det = np.array([[5.1, 0.0], [0.2, 0.0], [9.0, 9.0]])
    r, c = associate(pred, det, np.array([0.5, 0.5]))
    assert dict(zip(r.tolist(), c.tolist())) == {0: 1, 1: 0}
    r, c = associate(pred, det, np.array([0.1, 0.5]))
    assert dict(zip(r.tolist(), c.tolist())) == {1: 0}


def test_track_is_confirmed_after_m_hits_and_dies_after_t_misses():
    cfg = TrackerConfig(confirm_hits=3, max_misses=4)
    tr = MultiTargetTracker(cfg)
    det = Detections.circles([[1.0, 1.0]], 0.25)
    for k in range(3):
        ts = tr.step(det, k * DT)
    assert ts.confirmed.tolist() == [True]
    tid = int(ts.track_id[0])
    for k in range(3, 3 + 4):
        ts = tr.step(Detections.empty(), k * DT)
    assert ts.track_id.tolist() == [tid]
    ts = tr.step(Detections.empty(), 8 * DT)
    assert len(ts) == 0


def test_single_spurious_detection_never_confirms():
    tr = MultiTargetTracker()
    tr.step(Detections.circles([[2.0, 0.0]], 0.25), 0.0)
    for k in range(1, 5):
        ts = tr.step(Detections.empty(), k * DT)
    assert len(ts) == 0


@pytest.mark.parametrize("vf", ["kalman", "linear_weight", "finite_difference"])
def test_velocity_filters_recover_constant_velocity(vf):
    tr = MultiTargetTracker(TrackerConfig(velocity_filter=vf))
    v = np.array([0.8, -0.3])
    rng = np.random.default_rng(0)
    for k in range(40):
        z = np.array([1.0, 2.0]) + v * k * DT + rng.normal(0, 0.005, 2)
        ts = tr.step(Detections.circles(z[None], 0.25), k * DT)
    tol = 0.1 if vf == "kalman" else (0.1 if vf == "linear_weight" else 0.25)
    assert np.allclose(ts.velocity[0], v, atol=tol)


def test_tracks_keep_ids_when_two_people_cross():
    """Two people walk across each other's path in front of the robot (one occludes the other)."""
    per = Perception(PerceptionConfig())
    pose = (0.0, 0.0, 0.0)
    a0, va = np.array([1.2, -1.5]), np.array([0.0, 1.0])
    b0, vb = np.array([2.2, 1.5]), np.array([0.0, -1.0])
    ids_a, ids_b = [], []
    for k in range(61):
        t = k * DT
        a, b = a0 + va * t, b0 + vb * t
        scans = synth_scans(pose, np.array([a, b]), 0.25, n_beams=360, t_s=t,
                            noise_sigma_m=0.01, rng=np.random.default_rng(k))
        out = per.step(scans, robot_at(pose, t), None, t)
        tr = out.tracks
        if len(tr) == 0:
            continue
        for p, ids in ((a, ids_a), (b, ids_b)):
            d = np.hypot(*(tr.center - p).T)
            if d.min() < 0.3:
                ids.append(int(tr.track_id[np.argmin(d)]))
    assert len(ids_a) > 45 and len(ids_b) > 45
    assert len(set(ids_a)) == 1 and len(set(ids_b)) == 1
    assert ids_a[0] != ids_b[0]


def test_linear_weights_eq_7_41_sum_to_one_and_favour_recent():
    w = linear_weights(15)
    assert w.shape == (16,)
    assert w.sum() == pytest.approx(1.0)
    assert w[0] == 0.0 and np.all(np.diff(w) > 0)


def test_linear_weight_velocity_full_buffer_matches_eq_7_39():
    rng = np.random.default_rng(1)
    h = rng.normal(size=(3, 16, 2))
    v = linear_weight_velocity(h, np.full(3, 16))
    assert np.allclose(v, np.einsum("t,ntk->nk", linear_weights(15), h))
    # A single sample is returned as is.
    assert np.allclose(linear_weight_velocity(h, np.array([1, 1, 1])), h[:, -1])


def test_finite_difference_eq_7_38():
    assert np.allclose(finite_difference([[1.0, 2.0]], [[0.9, 2.1]], 0.05), [[2.0, -2.0]])


def test_kalman_predict_update_shapes_and_convergence():
    pos, vel, cov = np.zeros((2, 2)), np.zeros((2, 2)), kalman_init_cov(2)
    for k in range(50):
        pos, vel, cov = kalman_predict(pos, vel, cov, DT)
        z = np.array([[1.0, 0.0], [0.0, -0.5]]) * (k + 1) * DT
        pos, vel, cov = kalman_update(pos, vel, cov, z)
    assert np.allclose(vel, [[1.0, 0.0], [0.0, -0.5]], atol=0.05)
    assert np.all(np.linalg.eigvalsh(cov) > 0)


def test_tracks_outside_the_view_live_longer_than_occluded_ones():
    cfg = TrackerConfig(max_misses=20, out_of_view_max_misses=40)
    for where, survives in (((3.5, 0.0), True), ((1.0, 0.0), False)):
        tr = MultiTargetTracker(cfg)
        for k in range(4):
            tr.step(Detections.circles([where], 0.25), k * DT, (0.0, 0.0), 3.0)
        for k in range(4, 4 + 30):
            ts = tr.step(Detections.empty(), k * DT, (0.0, 0.0), 3.0)
        assert (len(ts) == 1) == survives
