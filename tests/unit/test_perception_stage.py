"""The Perception stage: contracts, bad inputs, determinism, enlargement, crowd precision/recall."""

import dataclasses

import numpy as np
import pytest

from pipeline.perception import METHODS, DetectionEvaluator, Perception, PerceptionConfig
from pipeline.perception.enlargement import enlarge_radius
from experiments.tooling.synthetic_scans import SyntheticCrowd
from pipeline.types import Obstacles, RobotState, Scan, Target
from tests.unit.perception_synth import FOUR_PEOPLE, people, robot_at, scene, synth_scans

DT = 0.05


def _finite_output(out):
    for obs in (out.obstacles, out.raw_obstacles, out.tracks):
        for name in ("center", "velocity", "axes_m", "angle_rad", "margin_m"):
            assert np.isfinite(getattr(obs, name)).all(), name
    assert np.isfinite(out.target.position).all() and np.isfinite(out.target.velocity).all()
    assert np.isfinite(out.points_world).all()
    assert isinstance(out.status, str)


def _scan(ranges, n=None, t=0.0):
    ranges = np.asarray(ranges, float)
    n = ranges.shape[0]
    return Scan(t_s=t, sensor="front", mount_pose=np.zeros(3),
                angles_rad=np.linspace(-np.pi, np.pi, n, endpoint=False), ranges_m=ranges)


def _feed(per, scans_fn, n=5, pose=(0.0, 0.0, 0.0), ppl=None):
    out = None
    for k in range(n):
        out = per.step(scans_fn(k), robot_at(pose, k * DT), ppl, k * DT)
        _finite_output(out)
    return out


@pytest.mark.parametrize("method", METHODS)
def test_each_method_runs_in_the_stage_and_tracks_four_people(method):
    scans, robot = scene(FOUR_PEOPLE)
    ppl = people(FOUR_PEOPLE)
    per = Perception(PerceptionConfig(method=method, enlargement="none"), seed=1)
    out = None
    for k in range(5):
        out = per.step(scans, RobotState(t_s=k * DT, pose=robot.pose), ppl, k * DT)
        _finite_output(out)
    assert out.n_detections >= 4 if method != "gmm_approach1" else out.n_detections == 4
    assert len(out.tracks) == 4


def test_bad_inputs_give_valid_empty_outputs_and_say_so():
    per = Perception()
    cases = [
        ([], (0.0, 0.0, 0.0), "empty_scan"),
        ([_scan(np.full(360, np.inf))], (0.0, 0.0, 0.0), "empty_scan"),
        ([_scan(np.full(360, np.nan))], (0.0, 0.0, 0.0), "empty_scan"),
        ([_scan(np.r_[2.0, np.full(359, np.inf)])], (0.0, 0.0, 0.0), None),
        ([_scan(np.ones(360))], (np.nan, 0.0, 0.0), "bad_pose"),
        (None, (0.0, 0.0, 0.0), "empty_scan"),
    ]
    for k, (scans, pose, status) in enumerate(cases):
        out = per.step(scans, RobotState(t_s=k * DT, pose=pose), None, k * DT)
        _finite_output(out)
        if status is not None:
            assert out.status == status
    out = per.step([_scan(np.ones(360))], None, None, float("nan"))
    _finite_output(out)
    assert out.status == "bad_pose"


@pytest.mark.parametrize("method", METHODS)
def test_2000_points_and_nan_mixed_scans_are_handled(method):
    rng = np.random.default_rng(0)
    r = rng.uniform(0.1, 3.5, 1000)
    r[rng.uniform(size=1000) < 0.2] = np.nan
    r[rng.uniform(size=1000) < 0.2] = np.inf
    scans = [_scan(r), dataclasses.replace(_scan(r[::-1].copy()), mount_pose=np.array([-0.5, 0.0, np.pi]))]
    per = Perception(PerceptionConfig(method=method))
    out = per.step(scans, robot_at((0.0, 0.0, 0.0)), people([[1.0, 1.0]]), 0.0)
    _finite_output(out)


def test_same_seed_same_outputs():
    crowd_a, crowd_b = SyntheticCrowd(6, seed=4), SyntheticCrowd(6, seed=4)
    for method in ("segments", "kmeans", "gmm"):
        pa, pb = Perception(PerceptionConfig(method=method), seed=7), Perception(PerceptionConfig(method=method), seed=7)
        for k in range(4):
            fa, fb = crowd_a.frame(k * DT), crowd_b.frame(k * DT)
            crowd_a.advance(DT)
            crowd_b.advance(DT)
            oa = pa.step(fa.scans, fa.robot, fa.people, k * DT)
            ob = pb.step(fb.scans, fb.robot, fb.people, k * DT)
            assert np.array_equal(oa.obstacles.center, ob.obstacles.center)
            assert np.array_equal(oa.obstacles.track_id, ob.obstacles.track_id)


def test_enlargement_eq_8_4_and_8_11():
    assert enlarge_radius(0.25, "linear", 0.3, 0.2) == pytest.approx(0.25 * 1.1 + 0.5)
    assert enlarge_radius(0.25, "sqrt", 0.3, 0.2) == pytest.approx(0.5 + 0.5)
    assert enlarge_radius(0.25, "none") == pytest.approx(0.25)
    assert np.isfinite(enlarge_radius(np.array([np.nan, -1.0]), "sqrt")).all()
    with pytest.raises(ValueError):
        enlarge_radius(0.2, "cubic")


def test_obstacles_are_enlarged_and_raw_are_not():
    scans, robot = scene(FOUR_PEOPLE)
    per = Perception(PerceptionConfig(robot_radius_m=0.3, safety_margin_m=0.2))
    for k in range(4):
        out = per.step(scans, RobotState(t_s=k * DT, pose=robot.pose), None, k * DT)
    assert len(out.obstacles) == len(out.raw_obstacles) == 4
    assert np.allclose(out.obstacles.axes_m, out.raw_obstacles.axes_m * 1.1 + 0.5)
    assert np.allclose(out.raw_obstacles.axes_m, 0.25, atol=0.05)
    assert np.all(np.diff(np.sort(out.obstacles.track_id)) > 0)


def test_config_rejects_unknown_names():
    with pytest.raises(ValueError):
        PerceptionConfig(method="magic")
    with pytest.raises(ValueError):
        PerceptionConfig(velocity_filter="none")
    with pytest.raises(ValueError):
        PerceptionConfig(enlargement="huge")


def test_evaluator_counts_precision_recall_switches_and_target_loss():
    ev = DetectionEvaluator(match_radius_m=0.5, analysis_rad_m=3.0)
    gt = np.array([[1.0, 0.0], [0.0, 2.0], [10.0, 0.0]])
    ids = np.array([5, 6, 7])
    tracks = Obstacles.circles([[1.05, 0.0], [-2.0, -2.0]], 0.25, track_id=[1, 2])
    tgt = Target(position=[0.0, 2.1], track_id=3, visible=True, confidence=1.0)
    ev.update((0.0, 0.0, 0.0), tracks, gt, ids, None, tgt, 6)
    s = ev.summary()
    assert s["precision"] == pytest.approx(2 / 3)  # track 2 is a false positive
    assert s["recall"] == pytest.approx(1.0)  # pedestrian 7 is outside analysis_rad
    assert s["centroid_error_m"] == pytest.approx(0.075)
    assert s["target_lost_frames"] == 0
    tracks2 = Obstacles.circles([[1.0, 0.05]], 0.25, track_id=[9])
    ev.update((0.0, 0.0, 0.0), tracks2, gt, ids, np.array([True, False, True]), None, 6)
    s = ev.summary()
    assert s["id_switches"] == 1
    assert s["target_lost_frames"] == 1
    assert s["frames"] == 2
    assert s["recall"] == pytest.approx(3 / 3)


def test_default_detector_tracker_precision_recall_in_a_crowd():
    """10 walking people, 2×360 beams, σ = 1 cm: precision and recall ≥ 0.95 within analysis_rad."""
    crowd = SyntheticCrowd(10, seed=11, half_size_m=3.5, speed_mps=1.0, robot_velocity=(0.3, 0.0))
    per = Perception()
    ev = DetectionEvaluator()
    for k in range(100):  # 5 s
        t = k * DT
        f = crowd.frame(t, n_beams=360, noise_sigma_m=0.01)
        crowd.advance(DT)
        out = per.step(f.scans, f.robot, f.people, t)
        if k >= 5:  # after the M-hit confirmation of the first frames
            ev.update(f.robot.pose, out.tracks, f.gt_positions, f.gt_ids, f.gt_visible, out.target, None)
    s = ev.summary()
    assert s["n_gt"] > 300
    assert s["precision"] >= 0.95, s
    assert s["recall"] >= 0.95, s
    assert s["centroid_error_m"] < 0.05, s


def test_walls_can_be_passed_on_as_static_untracked_ellipses():
    from pipeline.perception.segmentation import SegmentationConfig

    walls = np.array([[-2.5, 2.0, 2.5, 2.0]])
    centers = np.array([[1.5, 0.0]])
    scans, robot = scene(centers, walls=walls)
    cfg = PerceptionConfig(enlargement="none")  # emit_walls is the default
    per = Perception(cfg)
    for k in range(4):
        out = per.step(scans, RobotState(t_s=k * DT, pose=robot.pose), None, k * DT)
    static = out.raw_obstacles.track_id == -1
    assert static.sum() >= 1
    # The ellipse's near face lies on the wall, its body behind it.
    near_face = out.raw_obstacles.center[static, 1] - out.raw_obstacles.axes_m[static, 1]
    assert np.all(np.abs(near_face - 2.0) < 0.05)
    assert np.all(out.raw_obstacles.center[static, 1] > 2.0)
    assert np.all(out.raw_obstacles.axes_m[static, 0] > 0.5)
    assert len(out.tracks) == 1  # walls are not tracks
    # emit_walls=False: walls are dropped.
    per = Perception(PerceptionConfig(segmentation=SegmentationConfig(emit_walls=False)))
    for k in range(4):
        out = per.step(scans, RobotState(t_s=k * DT, pose=robot.pose), None, k * DT)
    assert np.all(out.raw_obstacles.track_id >= 0)


def test_bench_cases_give_timings_and_quality_per_method():
    from experiments.tooling.perception_cases import detector_callables, make_case, run_bench

    case = make_case(n_beams=90, n_frames=6)
    calls = detector_callables(case)
    assert {"segments", "dbscan", "kmeans", "lof", "gmm_cold", "gmm_approach2"} <= set(calls)
    for fn in calls.values():
        fn()
    rows = run_bench(beams=(90,), methods=("segments", "kmeans"), n_frames=6, n_calls=2)
    stage = [r for r in rows if r["name"].startswith("stage:")]
    assert [r["name"] for r in stage] == ["stage:segments", "stage:kmeans"]
    assert all(r["median_ms"] > 0 and 0.0 <= r["precision"] <= 1.0 for r in stage)


def test_single_thread_context_is_reusable():
    from pipeline.perception.common import SingleThread

    st = SingleThread(True)
    for _ in range(2):
        with st():
            pass
    with SingleThread(False)():
        pass


def test_evaluator_velocity_error_when_ground_truth_velocities_are_given():
    ev = DetectionEvaluator()
    tracks = Obstacles.circles([[1.0, 0.0]], 0.25, velocity=[[1.0, 0.0]], track_id=[0])
    ev.update((0.0, 0.0, 0.0), tracks, [[1.0, 0.0]], [3], None, None, None, gt_velocities=[[1.0, 0.5]])
    assert ev.summary()["velocity_error_mps"] == pytest.approx(0.5)


def test_default_detector_in_a_corridor_does_not_report_wall_fragments():
    """People walking in a 4.4 m wide corridor: wall pieces seen between them are not people."""
    walls = np.array([[-20, 2.2, 20, 2.2], [-20, -2.2, 20, -2.2]])
    crowd = SyntheticCrowd(10, seed=6, half_size_m=3.0, walls=walls, robot_velocity=(0.3, 0.0))
    crowd.pos[:, 1] = np.clip(crowd.pos[:, 1], -1.7, 1.7)
    per = Perception()
    ev = DetectionEvaluator()
    for k in range(60):
        f = crowd.frame(k * DT, n_beams=360)
        crowd.advance(DT)
        crowd.pos[:, 1] = np.clip(crowd.pos[:, 1], -1.7, 1.7)
        out = per.step(f.scans, f.robot, f.people, k * DT)
        if k >= 5:
            ev.update(f.robot.pose, out.tracks, f.gt_positions, f.gt_ids, f.gt_visible, None, None)
    s = ev.summary()
    assert s["precision"] >= 0.95, s
    assert s["recall"] >= 0.95, s
