"""Each detection method finds the obstacles of synthetic scans (ray–circle intersection)."""

import numpy as np
import pytest

from pipeline.perception.common import cov_to_ellipse
from pipeline.perception.dbscan import detect_dbscan
from pipeline.perception.gmm import (
    GMMConfig,
    detect_gmm,
    detect_gmm_approach,
    fuse_components,
    mirror_points,
)
from pipeline.perception.kmeans import KMeansConfig, change_labels, detect_kmeans, fuse_centroids
from pipeline.perception.lof import lof_inlier_mask, remove_outliers
from pipeline.perception.scan_points import ScanPoints, scans_to_points
from pipeline.perception.segmentation import detect_segments, detect_segments_array
from tests.unit.perception_synth import FOUR_PEOPLE, nearest_errors, scene

# The thesis' clustering methods place the centroid at the mean of the *visible* arc, which is
# about π/4·r ≈ 0.2 m in front of a person's centre (the LIDAR sees its near side only).
THESIS_TOL_M = 0.25


def _points(centers=FOUR_PEOPLE, pose=(0.0, 0.0, 0.0), **kw):
    scans, robot = scene(centers, pose, **kw)
    return scans_to_points(scans, robot.pose)


def test_scan_points_are_on_the_circles_in_world_frame():
    pose = (1.0, -2.0, 0.7)
    centers = FOUR_PEOPLE + np.array([1.0, -2.0])
    sp = _points(centers, pose, noise=0.0)
    d = np.hypot(sp.points[:, None, 0] - centers[None, :, 0], sp.points[:, None, 1] - centers[None, :, 1])
    assert len(sp) > 50
    assert np.allclose(d.min(axis=1), 0.25, atol=1e-6)
    assert set(np.unique(sp.sensor)) == {0, 1}


def test_scan_points_are_cropped_to_analysis_radius():
    sp = _points(np.array([[1.5, 0.0], [4.5, 0.0]]), noise=0.0)
    assert len(sp) > 0
    assert np.hypot(sp.points[:, 0], sp.points[:, 1]).max() <= 3.0


def test_scan_points_shrink_moves_points_towards_sensor_eq_7_30():
    scans, robot = scene(np.array([[2.0, 0.0]]), noise=0.0)
    sp0 = scans_to_points(scans, robot.pose)
    sp1 = scans_to_points(scans, robot.pose, shrink_m=0.5)
    assert sp1.ranges_m.shape == sp0.ranges_m.shape
    assert np.hypot(*sp1.points.mean(0)) == pytest.approx(np.hypot(*sp0.points.mean(0)) - 0.5, abs=0.05)


@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (3.0, 1.0, 2.5)])
def test_segments_find_four_people_within_5cm(pose):
    centers = FOUR_PEOPLE + np.asarray(pose[:2])
    sp = _points(centers, pose)
    det = detect_segments(sp)
    assert len(det) == 4
    assert nearest_errors(det.center, centers).max() < 0.05
    assert np.allclose(det.axes_m, 0.25, atol=0.06)


def test_segments_find_people_seen_with_720_beams():
    det = detect_segments(_points(n_beams=720))
    assert len(det) == 4
    assert nearest_errors(det.center, FOUR_PEOPLE).max() < 0.05


def test_segments_merge_a_person_split_by_an_occluding_pole():
    person, pole = np.array([2.5, 0.0]), np.array([1.2, 0.0])
    scans, robot = scene(np.array([person, pole]), radii=np.array([0.25, 0.03]))
    det = detect_segments(scans_to_points(scans, robot.pose))
    err = nearest_errors(det.center, person[None])
    assert err[0] < 0.05
    # The person is one detection, not two halves.
    assert np.sum(np.hypot(*(det.center - person).T) < 0.5) == 1


def test_segments_separate_two_people_side_by_side():
    centers = np.array([[2.0, 0.28], [2.0, -0.28]])
    det = detect_segments(_points(centers))
    assert len(det) == 2
    assert nearest_errors(det.center, centers).max() < 0.05


def test_segments_reject_walls_but_keep_people():
    walls = np.array([[-2.5, 2.6, 2.5, 2.6], [2.7, -2.5, 2.7, 2.5]])
    centers = np.array([[1.5, 0.5], [-1.0, -1.0]])
    det = detect_segments(_points(centers, walls=walls))
    assert len(det) == 2
    assert nearest_errors(det.center, centers).max() < 0.05


def test_segments_on_bare_point_array():
    sp = _points()
    det = detect_segments_array(sp.points)
    assert len(det) == 4
    assert nearest_errors(det.center, FOUR_PEOPLE).max() < 0.06


def test_dbscan_finds_four_people_within_5cm():
    sp = _points()
    det = detect_dbscan(sp.points, sp.viewpoints)
    assert len(det) == 4
    assert nearest_errors(det.center, FOUR_PEOPLE).max() < 0.05


@pytest.mark.parametrize("shape", ["spherical", "full", "diag"])
def test_kmeans_finds_four_obstacles_within_thesis_tolerance(shape):
    det, cen, labels = detect_kmeans(_points().points, KMeansConfig(shape=shape), seed=0)
    assert len(det) == 4
    assert nearest_errors(det.center, FOUR_PEOPLE).max() < THESIS_TOL_M
    assert np.all(det.axes_m > 0.0) and np.all(det.axes_m < 0.6)


def test_kmeans_spherical_radius_is_max_distance_eq_7_37():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.1]])
    det, _, _ = detect_kmeans(pts, KMeansConfig(n_clusters=1, min_points=1), seed=0)
    c = pts.mean(0)
    assert det.axes_m[0, 0] == pytest.approx(np.hypot(*(pts - c).T).max())


def test_kmeans_is_deterministic_for_a_seed():
    pts = _points().points
    a = detect_kmeans(pts, seed=3)[0]
    b = detect_kmeans(pts, seed=3)[0]
    assert np.array_equal(a.center, b.center)


def test_fuse_centroids_alg_11_links_labels():
    c = np.array([[0.0, 0.0], [0.3, 0.0], [5.0, 5.0]])
    fused, link = fuse_centroids(c, 0.7)
    assert fused.shape == (2, 2)
    assert link.tolist() == [0, 0, 1]
    assert np.allclose(fused[0], [0.15, 0.0])


def test_change_labels_alg_12_thesis_example():
    old = np.array([[1.0, 0.0], [3.0, 3.0], [-5.0, 4.0]])
    new = np.array([[1.1, 0.0], [-5.2, 3.9], [2.7, 3.1]])
    out, perm, labels = change_labels(new, old, 3, labels=np.array([0, 1, 2, 1]))
    assert np.allclose(out, [[1.1, 0.0], [2.7, 3.1], [-5.2, 3.9]])
    assert perm.tolist() == [0, 2, 1]
    assert labels.tolist() == [0, 2, 1, 2]


def test_change_labels_pads_with_inf():
    out, perm, _ = change_labels(np.array([[1.0, 1.0]]), np.array([[5.0, 5.0], [1.0, 1.1]]), 4)
    assert out.shape == (4, 2)
    assert np.allclose(out[1], [1.0, 1.0])
    assert np.isinf(out[[0, 2, 3]]).all()


@pytest.mark.parametrize("cov_type", ["full", "diag", "spherical"])
def test_gmm_finds_four_obstacles_within_thesis_tolerance(cov_type):
    det, model = detect_gmm(_points().points, GMMConfig(covariance_type=cov_type), seed=0)
    assert len(det) == 4
    assert nearest_errors(det.center, FOUR_PEOPLE).max() < THESIS_TOL_M


def test_gmm_warm_start_reuses_the_model():
    pts = _points().points
    _, m1 = detect_gmm(pts, seed=0)
    det, m2 = detect_gmm(pts, seed=0, model=m1)
    assert m2 is m1 and len(det) == 4


def test_fuse_components_alg_9_sums_covariances():
    means = np.array([[0.0, 0.0], [0.5, 0.0], [3.0, 0.0]])
    covs = np.stack([np.eye(2) * 0.01] * 3)
    m, c, n = fuse_components(means, covs, 0.7)
    assert n.tolist() == [2, 1]
    assert np.allclose(m[0], [0.25, 0.0])
    assert np.allclose(c[0], np.eye(2) * 0.02)


def test_lof_removes_isolated_points():
    rng = np.random.default_rng(0)
    blob = rng.normal(0, 0.05, (60, 2))
    stray = np.array([[2.0, 2.0], [-2.0, 1.5]])
    mask = lof_inlier_mask(np.concatenate([blob, stray]))
    assert not mask[-2:].any()
    assert mask[:60].mean() > 0.85
    assert remove_outliers(np.zeros((2, 2))).shape == (2, 2)


def test_gmm_approach2_mirrors_points_about_known_centroids():
    assert np.allclose(mirror_points(np.array([[1.0, 2.0]]), [0.0, 0.0]), [[-1.0, -2.0]])
    det = detect_gmm_approach(_points().points, FOUR_PEOPLE + 0.03, approach=2)
    assert len(det) == 4
    assert nearest_errors(det.center, FOUR_PEOPLE).max() < 0.05  # the known centroid, ±noise
    assert np.all(det.axes_m > 0.2) and np.all(det.axes_m < 0.45)


def test_gmm_approach1_models_each_cluster():
    det = detect_gmm_approach(_points().points, FOUR_PEOPLE, approach=1)
    assert len(det) == 4
    assert nearest_errors(det.center, FOUR_PEOPLE).max() < THESIS_TOL_M


def test_cov_to_ellipse_axes_and_angle():
    th = 0.4
    r = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    cov = r @ np.diag([0.04, 0.01]) @ r.T
    axes, ang = cov_to_ellipse(cov[None])
    assert np.allclose(axes[0], np.sqrt(3) * np.array([0.2, 0.1]))
    assert ang[0] == pytest.approx(th)


@pytest.mark.parametrize("fn", [
    lambda p: detect_segments(ScanPoints.from_points(p)),
    lambda p: detect_dbscan(p),
    lambda p: detect_kmeans(p)[0],
    lambda p: detect_gmm(p)[0],
    lambda p: detect_gmm_approach(p, np.array([[1.0, 0.0]]), 1),
    lambda p: detect_gmm_approach(p, np.array([[1.0, 0.0]]), 2),
])
@pytest.mark.parametrize("pts", [np.zeros((0, 2)), np.array([[1.0, 0.0]]), np.array([[1.0, 0.0]] * 5)])
def test_detectors_accept_degenerate_point_sets(fn, pts):
    det = fn(pts)
    assert np.isfinite(det.center).all() and np.isfinite(det.axes_m).all()


def test_gmm_detector_warm_starts_and_resets_every_second():
    from pipeline.perception.gmm import GMMDetector

    sp = _points()
    det = GMMDetector(GMMConfig(reset_period_s=1.0), seed=0)
    det.detect(sp, 0.0, None)
    m0 = det.model
    det.detect(sp, 0.5, None)
    assert det.model is m0  # warm start within T_reset
    det.detect(sp, 1.0, None)
    assert det.model is not m0  # reset after T_reset = 1 s


def test_kmeans_detector_keeps_alg_12_slots_across_frames():
    from pipeline.perception.kmeans import KMeansDetector

    kd = KMeansDetector(KMeansConfig(), seed=0)
    kd.detect(_points(), 0.0, None)
    slots0 = {tuple(np.round(c, 1)): i for i, c in enumerate(kd.old_vect) if np.isfinite(c).all()}
    moved = FOUR_PEOPLE + np.array([0.05, 0.0])
    kd.detect(_points(moved), 0.05, None)
    fin = np.isfinite(kd.old_vect).all(axis=1)
    assert fin.sum() == 4
    # Each person keeps its slot: the slot's centroid moved by ~5 cm only.
    old = np.array([k for k in slots0]), np.array(list(slots0.values()))
    for c, i in zip(*old):
        assert np.hypot(*(kd.old_vect[i] - c)) < 0.15
