"""Same seed → identical metrics.json (apart from wall-clock fields); different seed → different noise."""

import json

import numpy as np

from experiments.config import parse_scenario
from experiments.runner import run_episode

TIMING_KEYS = {"compute", "realtime_factor", "wall_time_s"}

SCENARIO = {
    "name": "determinism",
    "duration_s": 3.0,
    "robot": {"start": [0.0, 0.0, 0.0]},
    "goal": {"position": [4.0, 0.5]},
    "pedestrians": [{"start": [2.0, 1.5], "motion": "constant_velocity", "velocity": [0.0, -0.3]}],
    "obstacles": [{"shape": "circle", "center": [2.5, -1.0], "radius_m": 0.3}],
    "sim": {"lidar": {"range_noise_std_m": 0.02}, "noise": {"pose_std": [0.03, 0.03, 0.04],
                                                              "input_frac": 0.05}},
    "pipeline": {"control": {"controller": "go_to_goal"}, "planning": {"attractor": "goal"}},
}


def _run(tmp_path, seed, tag):
    sc = parse_scenario(SCENARIO, "<test>")
    res = run_episode(sc, seed=seed, out_dir=tmp_path / tag, rerun=False)
    m = json.loads((res.out_dir / "metrics.json").read_text())
    traj = np.load(res.out_dir / "trajectory.npz")
    m = {k: v for k, v in m.items() if k not in TIMING_KEYS}
    return m, traj


def test_same_seed_gives_identical_metrics(tmp_path):
    a, ta = _run(tmp_path, 7, "a")
    b, tb = _run(tmp_path, 7, "b")
    assert a == b
    assert np.array_equal(ta["pose"], tb["pose"])


def test_different_seed_gives_different_noise(tmp_path):
    _, ta = _run(tmp_path, 7, "a")
    _, tc = _run(tmp_path, 8, "c")
    assert not np.array_equal(ta["pose_estimate"], tc["pose_estimate"])


def test_metrics_have_per_class_clearance_and_path_efficiency(tmp_path):
    m, _ = _run(tmp_path, 7, "k")
    assert set(m["min_clearance_by_class_m"]) == {"scripted"}
    assert m["min_clearance_by_class_m"]["scripted"] > 0
    assert m["pedestrian_path_efficiency"]["tracks"] == 1
    assert abs(m["pedestrian_path_efficiency"]["mean"] - 1.0) < 1e-6  # a straight walker
