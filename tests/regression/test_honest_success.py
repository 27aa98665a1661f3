"""``success`` only for something that happened; clearances are true distances; obstacles MuJoCo
cannot represent are refused instead of vanishing."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from experiments.config import GoalSpec, MetricsConfig, parse_scenario
from experiments.metrics import MetricsRecorder, StepMeter
from experiments.runner import run_episode
from sim.config import ObstacleSpec, WorldSpec
from sim.world import World

FOLLOW = {
    "name": "honest_follow",
    "duration_s": 2.0,
    "robot": {"start": [0.0, 0.0, 0.0]},
    "target": {"start": [1.5, 1.0], "motion": "static"},
}
GOAL = {
    "name": "honest_goal",
    "duration_s": 2.0,
    "robot": {"start": [0.0, 0.0, 0.0]},
    "goal": {"position": [5.0, 0.0]},
    "pipeline": {"perception_source": "ground_truth", "control": {"controller": "go_to_goal"},
                 "planning": {"attractor": "goal"}},
}


def _scenario(doc, **sets):
    doc = {**doc, **sets}
    return parse_scenario(doc, "test.toml")


def _recorder(has_target: bool, goal=None, tolerance: float = 0.3) -> MetricsRecorder:
    return MetricsRecorder(MetricsConfig(), 0.05, goal=goal, goal_tolerance_m=tolerance,
                           has_target=has_target)


def _record(rec: MetricsRecorder, meter: StepMeter, k: int, pose, target_xy, visible) -> None:
    active = np.array([target_xy is not None])
    pos = np.array([target_xy if target_xy is not None else (np.nan, np.nan)], float)
    m = meter.measure(np.asarray(pose, float), pos, np.array([0.3]), active, 0,
                      np.zeros(2) if target_xy is not None else None, np.zeros(0, int),
                      np.zeros(0, int))
    rec.record(k * 0.05, pose, (0.0, 0.0), "ok", m, 0.0, np.inf, {}, visible)


def test_target_that_never_exists_is_not_a_success():
    rec, meter = _recorder(True), StepMeter(MetricsConfig())
    for k in range(40):
        _record(rec, meter, k, (0.0, 0.0, 0.0), None, False)
    m = rec.summary("s", 0, 1.0, 1.0)
    assert m["target"]["present_ratio"] == 0.0 and m["target"]["mean_error_m"] is None
    assert m["success"] is False


def test_target_present_and_seen_for_the_documented_share_is_a_success():
    rec, meter = _recorder(True), StepMeter(MetricsConfig())
    for k in range(40):  # the target 1 m beside the robot: on the following point, always seen
        _record(rec, meter, k, (0.0, 0.0, 0.0), (0.0, -1.0), True)
    assert rec.summary("s", 0, 1.0, 1.0)["success"] is True
    # present on only a quarter of the steps (< min_seen_share = 0.5): not followed
    rec, meter = _recorder(True), StepMeter(MetricsConfig())
    for k in range(40):
        _record(rec, meter, k, (0.0, 0.0, 0.0), (0.0, -1.0) if k < 10 else None, True)
    m = rec.summary("s", 0, 1.0, 1.0)
    assert m["target"]["present_ratio"] == pytest.approx(0.25) and m["success"] is False


def test_blind_robot_whose_target_is_lost_all_run_is_not_a_success(tmp_path):
    """Both LIDARs off: the target is never seen, the robot brakes next to a static target whose
    p95 following error alone would pass the band."""
    sc = _scenario(FOLLOW, sim={"lidar": {"enabled": []}})
    m = run_episode(sc, out_dir=tmp_path / "run", rerun=False).metrics
    assert m["target"]["visibility_ratio"] == 0.0
    assert m["target"]["p95_error_m"] <= 3 * 0.75 + 1.0  # the old definition would say success
    assert m["success"] is False
    seen = run_episode(_scenario(FOLLOW), out_dir=tmp_path / "seen", rerun=False).metrics
    assert seen["target"]["visibility_ratio"] > 0.5 and seen["success"] is True


def test_goal_reached_at_the_start_or_with_infinite_tolerance_is_not_a_success(tmp_path):
    sc = _scenario(GOAL)
    inf_tol = dataclasses.replace(sc, goal=GoalSpec(position=(5.0, 0.0), tolerance_m=math.inf))
    m = run_episode(inf_tol, out_dir=tmp_path / "inf", rerun=False).metrics
    assert m["goal"]["reached"] is True and m["goal"]["time_to_goal_s"] == 0.0
    assert m["steps"] == 1 and m["success"] is False
    at_goal = _scenario(GOAL, robot={"start": [5.0, 0.1, 0.0]})
    m = run_episode(at_goal, out_dir=tmp_path / "at", rerun=False).metrics
    assert m["goal"]["time_to_goal_s"] == 0.0 and m["success"] is False
    reached = _scenario(GOAL, goal={"position": [0.6, 0.0]})
    m = run_episode(reached, out_dir=tmp_path / "ok", rerun=False).metrics
    assert m["goal"]["time_to_goal_s"] > 0.0 and m["success"] is True
    # the tolerance is bounded at load time
    from experiments.schema import ScenarioError

    with pytest.raises(ScenarioError, match=r"goal\.tolerance_m"):
        _scenario(GOAL, goal={"position": [5.0, 0.0], "tolerance_m": math.inf})


def test_non_finite_goal_is_never_reached():
    rec, meter = _recorder(False, goal=np.array([np.nan, 0.0])), None
    meter = StepMeter(MetricsConfig(), np.array([np.nan, 0.0]))
    for k in range(5):
        _record(rec, meter, k, (0.0, 0.0, 0.0), None, None)
    m = rec.summary("s", 0, 1.0, 1.0)
    assert m["goal"]["reached"] is False and m["success"] is False


@pytest.mark.parametrize("obstacle, expected", [
    (ObstacleSpec(shape="circle", center=(20.0, 0.0), radius_m=0.5), 20.0 - 0.05 - 0.40 - 0.5),
    (ObstacleSpec(shape="box", center=(-40.0, 0.0), half_extents=(1.0, 1.0)), 40.0 - 0.50 - 0.40 - 1.0),
    (ObstacleSpec(shape="wall", start=(0.0, 15.0), end=(1.0, 15.0), thickness_m=0.2), 15.0 - 0.1 - 0.40),
])
def test_far_obstacle_clearance_is_the_true_distance(obstacle, expected):
    """Beyond 10 m too (``mj_geomDistance`` returns its cap for pairs farther apart than it)."""
    world = World(WorldSpec(obstacles=(obstacle,)), np.random.default_rng(0))
    assert world.obstacle_clearance() == pytest.approx(expected, abs=2e-3)


@pytest.mark.parametrize("kwargs", [
    dict(shape="circle", center=(math.nan, 0.0)),
    dict(shape="circle", center=(3.0, 0.0), radius_m=math.inf),
    dict(shape="box", center=(3.0, 0.0), angle_rad=math.inf),
    dict(shape="wall", start=(-1e300, 0.0), end=(1e300, 0.0)),
])
def test_obstacles_mujoco_cannot_represent_are_refused(kwargs):
    """An obstacle never silently vanishes: the spec itself refuses what MuJoCo cannot hold, so
    no world (scenario file, gym or dm_env) can be built with it."""
    with pytest.raises(ValueError, match=r"must be finite|expected"):
        World(WorldSpec(obstacles=(ObstacleSpec(**kwargs),)), np.random.default_rng(0))
