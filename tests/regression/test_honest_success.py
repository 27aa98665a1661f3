"""``success`` only for something that happened, and because of the robot (followed in the band,
by the controller's own commands, moving when the task needed it); clearances are true distances;
obstacles MuJoCo cannot represent are refused instead of vanishing."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from experiments.config import (
    GoalSpec,
    MetricsConfig,
    load_scenario,
    parse_scenario,
    resolve_scenario,
    with_overrides,
)
from experiments.episode import Episode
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
# the static target 1 m to the robot's right: the robot starts on its following point
BESIDE = {
    "name": "honest_beside",
    "duration_s": 4.0,
    "robot": {"start": [0.0, 0.0, 0.0]},
    "target": {"start": [0.0, -1.0], "motion": "static"},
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


def _record(rec: MetricsRecorder, meter: StepMeter, k: int, pose, target_xy, visible,
            status: str = "ok") -> None:
    active = np.array([target_xy is not None])
    pos = np.array([target_xy if target_xy is not None else (np.nan, np.nan)], float)
    m = meter.measure(np.asarray(pose, float), pos, np.array([0.3]), active, 0,
                      np.zeros(2) if target_xy is not None else None, np.zeros(0, int),
                      np.zeros(0, int))
    rec.record(k * 0.05, pose, (0.0, 0.0), status, m, 0.0, np.inf, {}, visible)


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
    """Both LIDARs off: the target is never seen, the robot brakes on its following point beside a
    static target, where the following error alone would pass."""
    sc = _scenario(BESIDE, sim={"lidar": {"enabled": []}})
    m = run_episode(sc, out_dir=tmp_path / "run", rerun=False).metrics
    assert m["target"]["visibility_ratio"] == 0.0
    assert m["target"]["p95_error_m"] <= 0.75 and m["target"]["band_share"] == 1.0
    assert m["success"] is False
    seen = run_episode(_scenario(BESIDE), out_dir=tmp_path / "seen", rerun=False).metrics
    assert seen["target"]["visibility_ratio"] > 0.5 and seen["success"] is True
    assert seen["control"]["fallback_share"] == 0.0


def _followed(rec: MetricsRecorder, meter: StepMeter, errors_m, statuses=None) -> dict:
    """A robot wiggling 0.1 m (it moves) with a static target seen on every step, placed for the
    robot to be ``errors_m[k]`` from its following point (1 m to the target's left)."""
    for k, e in enumerate(errors_m):
        x = 0.1 * (k % 2)
        _record(rec, meter, k, (x, 0.0, 0.0), (x, -1.0 - e), True,
                statuses[k] if statuses is not None else "ok")
    return rec.summary("s", 0, 1.0, 1.0)


def test_target_seen_all_run_but_never_in_the_band_is_not_a_success():
    """The p95 error (1.8 m) is inside 3·band + offset, the target present and seen on every step,
    but the robot was never within the band: it did not follow."""
    m = _followed(_recorder(True), StepMeter(MetricsConfig()), [1.8] * 40)
    assert m["target"]["p95_error_m"] == pytest.approx(1.8)
    assert m["target"]["band_share"] == 0.0 and m["target"]["time_in_band_s"] == 0.0
    assert m["motion"]["path_length_m"] > 1.0 and m["success"] is False


@pytest.mark.parametrize("min_band_share, success", [(0.25, True), (0.3, True), (0.35, False)])
def test_following_success_needs_the_documented_share_of_steps_in_the_band(min_band_share, success):
    cfg = dataclasses.replace(MetricsConfig(), min_band_share=min_band_share)
    rec = MetricsRecorder(cfg, 0.05, has_target=True)
    m = _followed(rec, StepMeter(cfg), [0.2] * 12 + [1.8] * 28)  # in the band on 12 of 40 steps
    assert m["target"]["band_share"] == pytest.approx(0.3)
    assert m["success"] is success


def test_fallback_share_counts_brake_and_fallback_steps_and_bounds_success():
    statuses = ["ok"] * 20 + ["fallback"] * 10 + ["brake"] * 10
    m = _followed(_recorder(True), StepMeter(MetricsConfig()), [0.1] * 40, statuses)
    assert m["control"]["fallback_share"] == pytest.approx(0.5) == m["solver_failures"] / m["steps"]
    assert m["success"] is True  # half the steps the controller's own: max_fallback_share = 0.5
    m = _followed(_recorder(True), StepMeter(MetricsConfig()), [0.1] * 40, statuses[1:] + ["brake"])
    assert m["control"]["fallback_share"] > 0.5 and m["success"] is False
    # the bound stays below 1: a run braking on every step is never a success
    cfg = dataclasses.replace(MetricsConfig(), max_fallback_share=0.999)
    m = _followed(MetricsRecorder(cfg, 0.05, has_target=True), StepMeter(cfg), [0.1] * 40,
                  ["brake"] * 40)
    assert m["control"]["fallback_share"] == 1.0 and m["success"] is False
    from experiments.schema import ScenarioError

    with pytest.raises(ScenarioError, match=r"metrics\.max_fallback_share"):
        _scenario(FOLLOW, metrics={"max_fallback_share": 1.0})


def test_robot_that_stood_still_while_the_target_moved_away_is_not_a_success():
    """In the band for the first half (the target beside it), then the target stands 1.5 m off:
    with a band share that passes, standing still was not following."""
    cfg = dataclasses.replace(MetricsConfig(), min_band_share=0.25)
    rec, meter = MetricsRecorder(cfg, 0.05, has_target=True), StepMeter(cfg)
    for k in range(40):
        _record(rec, meter, k, (0.0, 0.0, 0.0), (0.0, -1.0) if k < 20 else (0.0, -2.5), True)
    m = rec.summary("s", 0, 1.0, 1.0)
    assert m["target"]["band_share"] == 0.5 and m["motion"]["path_length_m"] == 0.0
    assert m["success"] is False
    # the same target with a robot that moved (0.1 m wiggles): the task was done by the robot
    rec, meter = MetricsRecorder(cfg, 0.05, has_target=True), StepMeter(cfg)
    assert _followed(rec, meter, [0.0] * 20 + [1.5] * 20)["success"] is True


# The probes: each of them was reported a success before the robot had to have done the task.
NO_OWN_COMMAND = {
    "solver_too_slow": {"pipeline": {"model_solve_ms": 1000.0}},
    "solver_fails_all_run": {"faults": {"solver": [{"kind": "fail", "start_s": 0.0,
                                                    "duration_s": 100.0}]}},
}


@pytest.mark.parametrize("fault", sorted(NO_OWN_COMMAND))
def test_controller_that_never_commands_is_not_a_success(fault, tmp_path):
    """On its following point beside a static target the task looks done, but every command was
    a brake: not the robot's doing."""
    m = run_episode(_scenario(BESIDE, **NO_OWN_COMMAND[fault]), out_dir=tmp_path / "run",
                    rerun=False).metrics
    assert m["command_status"] == {"brake": m["steps"]}
    assert m["control"]["fallback_share"] == 1.0
    assert m["target"]["band_share"] == 1.0 and m["target"]["visibility_ratio"] > 0.5
    assert m["success"] is False


FROZEN = [("duration_s", 4.0), ("robot.v_max_mps", 1e-6), ("robot.v_min_mps", -1e-6),
          ("robot.omega_max_radps", 1e-6)]


@pytest.mark.parametrize("overrides, own_commands", [
    (FROZEN, True),
    (FROZEN[:1] + [("pipeline.model_solve_ms", 1000.0)], False),
    (FROZEN[:1] + [("faults.solver", [{"kind": "fail", "start_s": 0.0, "duration_s": 100.0}])], False),
], ids=["frozen_robot", "solver_too_slow", "solver_fails_all_run"])
def test_robot_that_never_moved_after_a_walking_target_is_not_a_success(overrides, own_commands):
    """The demo for 4 s: the target present and seen, its p95 error (≈ 2.9 m) inside the old
    bound, the robot never moved.  The frozen robot's controller commands on every step: without
    the band condition (``min_band_share = 0``) the motion condition alone refuses it."""
    base = load_scenario(resolve_scenario("demo_crowd_follow"), overrides)
    runs = [base, with_overrides(base, {"metrics.min_band_share": 0.0})] if own_commands else [base]
    for sc in runs:
        ep = Episode(sc)
        ep.reset()
        ep.run()
        m = ep.summary()
        t = m["target"]
        assert t["present_ratio"] == 1.0 and t["visibility_ratio"] > 0.5
        assert t["p95_error_m"] <= 3 * 0.75 + 1.0  # the conditions a success needed before
        assert m["motion"]["path_length_m"] < 1e-3 and m["collisions"] == 0
        assert (m["control"]["fallback_share"] == 0.0) is own_commands
        assert m["success"] is False


@pytest.mark.slow
def test_demo_robot_too_slow_to_reach_the_band_is_not_a_success():
    """``robot.v_max_mps = 0.4`` (below the target's top speed): it trails the target all run."""
    sc = load_scenario(resolve_scenario("demo_crowd_follow"), [("robot.v_max_mps", 0.4)])
    ep = Episode(sc)
    ep.reset()
    ep.run()
    m = ep.summary()
    t = m["target"]
    assert t["present_ratio"] == 1.0 and t["visibility_ratio"] > 0.5 and m["collisions"] == 0
    assert t["p95_error_m"] <= 3 * 0.75 + 1.0  # the conditions a success needed before
    assert t["band_share"] < MetricsConfig().min_band_share
    assert m["success"] is False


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
