"""Property tests: random (NaN/inf-laden) scans never crash perception nor produce NaN."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pipeline.perception import Perception, PerceptionConfig
from pipeline.perception.segmentation import detect_segments
from pipeline.perception.scan_points import scans_to_points
from pipeline.types import PeopleDetections, RobotState, Scan

_range = st.one_of(
    st.floats(min_value=-1.0, max_value=8.0, allow_nan=False),
    st.just(float("nan")),
    st.just(float("inf")),
    st.just(float("-inf")),
)


def _scans(r1, r2):
    return [
        Scan(t_s=0.0, sensor="front", mount_pose=np.array([0.035, 0.0, 0.0]),
             angles_rad=np.linspace(-np.pi, np.pi, r1.shape[0], endpoint=False), ranges_m=r1),
        Scan(t_s=0.0, sensor="rear", mount_pose=np.array([-0.516, 0.0, np.pi]),
             angles_rad=np.linspace(-np.pi, np.pi, r2.shape[0], endpoint=False), ranges_m=r2),
    ]


def _check(out):
    for obs in (out.obstacles, out.raw_obstacles, out.tracks):
        assert np.isfinite(obs.center).all() and np.isfinite(obs.axes_m).all()
        assert np.isfinite(obs.velocity).all()
    assert np.isfinite(out.target.position).all()
    assert np.isfinite(out.points_world).all()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    r1=arrays(np.float64, st.integers(0, 400), elements=_range),
    r2=arrays(np.float64, st.integers(0, 400), elements=_range),
    pose=st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-10, 10)),
    n_people=st.integers(0, 5),
)
def test_random_scans_give_finite_outputs(r1, r2, pose, n_people):
    per = Perception(PerceptionConfig())
    ppl = PeopleDetections(t_s=0.0, positions=np.tile(np.array(pose[:2]), (n_people, 1)) + 1.0)
    for k in range(3):
        out = per.step(_scans(r1, r2), RobotState(t_s=0.05 * k, pose=np.array(pose)), ppl, 0.05 * k)
        _check(out)


@settings(max_examples=40, deadline=None)
@given(r=arrays(np.float64, st.integers(0, 720), elements=_range))
def test_segment_detector_outputs_are_finite_and_inside_view(r):
    sp = scans_to_points(_scans(r, r[::-1].copy()), (0.0, 0.0, 0.0))
    det = detect_segments(sp)
    assert np.isfinite(det.center).all()
    assert np.all(det.axes_m > 0)
    if len(det):
        assert np.hypot(*det.center.T).max() < 3.0 + 1.0


@settings(max_examples=15, deadline=None)
@given(
    r=arrays(np.float64, st.integers(0, 300), elements=_range),
    method=st.sampled_from(["dbscan", "kmeans", "gmm", "gmm_lof", "gmm_approach2"]),
)
def test_thesis_methods_survive_random_scans(r, method):
    per = Perception(PerceptionConfig(method=method))
    ppl = PeopleDetections(t_s=0.0, positions=np.array([[1.0, 0.0]]))
    out = per.step(_scans(r, r), RobotState(t_s=0.0, pose=np.zeros(3)), ppl, 0.0)
    _check(out)


@settings(max_examples=30, deadline=None)
@given(
    frames=st.lists(
        arrays(np.float64, st.tuples(st.integers(0, 8), st.just(2)),
               elements=st.floats(-5, 5, allow_nan=False)),
        min_size=1, max_size=12),
    vf=st.sampled_from(["kalman", "linear_weight", "finite_difference"]),
    dts=st.lists(st.floats(-0.1, 0.5, allow_nan=False), min_size=12, max_size=12),
)
def test_tracker_ids_stay_unique_and_states_finite(frames, vf, dts):
    from pipeline.perception.common import Detections
    from pipeline.perception.tracking import MultiTargetTracker, TrackerConfig

    tr = MultiTargetTracker(TrackerConfig(velocity_filter=vf))
    t = 0.0
    seen_max = -1
    for k, c in enumerate(frames):
        t += dts[k]
        ts = tr.step(Detections.circles(c, 0.25), t, (0.0, 0.0), 3.0)
        assert len(set(ts.track_id.tolist())) == len(ts)
        assert np.isfinite(ts.position).all() and np.isfinite(ts.velocity).all()
        assert np.all(np.hypot(*ts.velocity.T) <= tr.config.max_speed_mps + 1e-9) if len(ts) else True
        new = ts.track_id[ts.track_id > seen_max]
        seen_max = max(seen_max, int(ts.track_id.max())) if len(ts) else seen_max
        assert np.all(new >= 0)
