"""The reference social-navigation metric set (``nav.*``) on hand-computable cases, and the
threshold profile: recorded in every metrics.json and never mixed by the aggregation."""

from __future__ import annotations

import dataclasses
import json
import textwrap

import numpy as np
import pytest

from experiments.aggregate import check_threshold_profiles
from experiments.config import MetricsConfig
from experiments.metrics import MetricsRecorder, StepMeter
from experiments.navmetrics import (
    NAV_THRESHOLDS,
    command_fluency,
    failure_to_progress,
    nav_summary,
    profile_hash,
    threshold_profile,
    time_to_collision,
)
from experiments.schema import ScenarioError
from experiments.sweep import load_sweep, run_sweep

DT = 0.05


def _nav(positions, goal=None, success=False, collisions=None, goal_reached=None, cmd=None,
         cmd_jerk=None, obstacle=None, surface=None, target_index=-1, ttc=None, path_m=None):
    p = np.asarray(positions, float)
    t = p.shape[0]
    path = float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if path_m is None else path_m
    return nav_summary(
        success=success, collisions=collisions or {}, goal_reached=goal_reached, has_task=True,
        positions=p, goal=None if goal is None else np.asarray(goal, float), path_m=path, dt_s=DT,
        cmd=np.zeros((t, 2)) if cmd is None else np.asarray(cmd, float),
        cmd_jerk=np.zeros((max(t - 2, 0), 2)) if cmd_jerk is None else np.asarray(cmd_jerk, float),
        obstacle_clearance_m=np.full(t, np.inf) if obstacle is None else np.asarray(obstacle, float),
        surface_m=np.full((t, 1), np.inf) if surface is None else np.asarray(surface, float),
        target_index=target_index, ttc_s=np.full(t, np.inf) if ttc is None else np.asarray(ttc, float))


def test_velocity_acceleration_jerk_of_a_constant_acceleration_are_exact():
    t = np.arange(40) * DT
    p = np.stack([0.5 * 2.0 * t**2, np.zeros_like(t)], axis=1)  # a = 2 m/s² along x
    m = _nav(p)
    # the velocity's finite differences are the mid-interval speeds 2·(k + ½)·dt
    assert m["velocity_min_mps"] == pytest.approx(2.0 * 0.5 * DT)
    assert m["velocity_max_mps"] == pytest.approx(2.0 * 38.5 * DT)
    assert m["velocity_avg_mps"] == pytest.approx(2.0 * 19.5 * DT)
    for k in ("min", "avg", "max"):
        assert m[f"acceleration_{k}_mps2"] == pytest.approx(2.0)
        assert m[f"jerk_{k}_mps3"] == pytest.approx(0.0, abs=1e-6)


def test_stalled_time_counts_the_steps_below_the_stall_speed():
    still = np.zeros((11, 2))  # 10 intervals standing still
    moving = np.stack([np.arange(1, 21) * 0.05, np.zeros(20)], axis=1)  # 1 m/s
    m = _nav(np.vstack([still, moving]))
    assert m["stalled_time_s"] == pytest.approx(10 * DT)


def test_failure_to_progress_counts_the_windows_without_enough_progress():
    # 6 s standing 3 m from the goal: windows of 100 steps, 120 steps → 21 windows, all failed
    assert failure_to_progress(np.full(120, 3.0), DT, 5.0, 0.1) == 21
    # closing at 1 m/s: each 5 s window gains 4.95 m
    assert failure_to_progress(10.0 - np.arange(120) * DT, DT, 5.0, 0.1) == 0
    # shorter than one window: nothing to judge
    assert failure_to_progress(np.full(50, 3.0), DT, 5.0, 0.1) == 0


def test_spl_is_success_times_the_shortest_over_the_travelled_path():
    p = np.array([[0.0, 0.0], [3.0, 4.0]])  # straight line 5 m
    assert _nav(p, goal=[3.0, 4.0], success=True, path_m=10.0)["spl"] == pytest.approx(0.5)
    assert _nav(p, goal=[3.0, 4.0], success=True, path_m=5.0)["spl"] == pytest.approx(1.0)
    assert _nav(p, goal=[3.0, 4.0], success=False, path_m=5.0)["spl"] == 0.0
    assert _nav(p)["spl"] is None  # following: no goal, no SPL


def test_outcome_is_one_of_success_collision_failure_to_progress_timeout_failure():
    stuck = np.zeros((120, 2))
    assert _nav(stuck, goal=[3.0, 0.0], success=True)["outcome"] == "success"
    coll = _nav(stuck, goal=[3.0, 0.0], collisions={"person": 1})
    assert coll["outcome"] == "collision" and not coll["timeout"]
    assert _nav(stuck, goal=[3.0, 0.0])["outcome"] == "failure_to_progress"
    closing = np.stack([np.arange(120) * DT, np.zeros(120)], axis=1)
    slow = _nav(closing, goal=[30.0, 0.0], goal_reached=False)
    assert slow["outcome"] == "timeout" and slow["timeout"] and slow["failure_to_progress"] == 0
    assert _nav(closing, goal=[3.0, 0.0], goal_reached=True)["outcome"] == "failure"


def test_clearing_distance_and_space_compliance():
    p = np.zeros((4, 2))
    surf = np.array([[0.3, 2.0], [0.6, 0.1], [1.0, 2.0], [0.2, 0.2]])  # column 1 is the target
    m = _nav(p, obstacle=[1.0, 0.5, 2.0, 1.5], surface=surf, target_index=1)
    assert m["clearing_distance_min_m"] == 0.5 and m["clearing_distance_avg_m"] == 1.25
    assert m["space_compliance"] == pytest.approx(2 / 4)  # steps 0 and 3: 0.3, 0.2 < 0.5 m
    assert _nav(p)["clearing_distance_min_m"] is None  # no obstacles


def test_time_to_collision_of_a_person_walking_at_the_front_and_at_the_side():
    pose = np.array([0.0, 0.0, 0.0])  # footprint axis x ∈ [−0.50, 0.05], radius 0.40
    pts = np.array([[5.0, 0.0], [-0.2, 5.0], [5.0, 0.0], [0.0, 0.6]])
    vel = np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, 0.0], [0.0, 0.0]])
    ttc = time_to_collision(pose, np.zeros(2), pts, vel, np.full(4, 0.25))
    # front: contact when the centre is at 0.05 + 0.40 + 0.25 = 0.70; side: at y = 0.65
    assert ttc[0] == pytest.approx(4.30) and ttc[1] == pytest.approx(4.35)
    assert ttc[2] == np.inf and ttc[3] == 0.0  # walking away; already touching
    # the robot driving at a standing person: the same 4.30 s
    moving = time_to_collision(pose, np.array([1.0, 0.0]), pts[:1], np.zeros((1, 2)), np.array([0.25]))
    assert moving[0] == pytest.approx(4.30)


def test_command_fluency_and_relative_jerk_follow_crowdbot():
    assert command_fluency(np.tile([0.5, 0.2], (10, 1))) == pytest.approx(1.0)
    # v jumps by its maximum every step while ω holds: F_v = 0, F_ω = 1 → 0
    assert command_fluency(np.array([[1.0, 0.5], [0.0, 0.5], [1.0, 0.5]])) == pytest.approx(0.0)
    # v ramps 0 → 1 in 4 steps of 0.25: F_v = 1 − 0.25 = 0.75
    ramp = np.stack([np.linspace(0, 1, 5), np.zeros(5)], axis=1)
    assert command_fluency(ramp) == pytest.approx(0.75)
    assert command_fluency(np.zeros((5, 2))) is None
    p = np.zeros((10, 2))
    jerk = np.tile([3.0, 4.0], (8, 1))  # ‖j‖ = 5 on 8 steps of a 10-step episode
    expected = 5.0 * 8 * DT / (10 * DT) / NAV_THRESHOLDS.relative_jerk_baseline
    assert _nav(p, cmd_jerk=jerk)["relative_jerk"] == pytest.approx(expected)


def _run_recorder(walls, contacts_obs_per_step, contacts_peds_per_step):
    cfg = MetricsConfig()
    meter = StepMeter(cfg, goal=np.array([5.0, 0.0]), walls=walls)
    rec = MetricsRecorder(config=cfg, dt_s=DT, goal=np.array([5.0, 0.0]))
    ped = np.array([[3.0, 0.0]])
    for k, (obs, peds) in enumerate(zip(contacts_obs_per_step, contacts_peds_per_step)):
        pose = np.array([k * 0.05, 0.0, 0.0])
        m = meter.measure(pose, ped, np.array([0.25]), np.array([True]), -1, None,
                          np.array(peds, np.int64), np.array(obs, np.int64),
                          robot_twist=np.array([1.0, 0.0]), ped_velocities=np.zeros((1, 2)))
        rec.record(k * DT, pose, (1.0, 0.0), "ok", m, 0.0, 1.0, {}, None)
    return rec.summary("s", 0, 1.0, 1.0)


def test_collisions_are_split_by_wall_obstacle_and_person_and_sum_to_collisions():
    # obstacle 1 is a wall: contacts with 0 and 1 at step 1 (new), 1 held at step 2, person at 3
    out = _run_recorder(walls=[1], contacts_obs_per_step=[[], [0, 1], [1], []],
                        contacts_peds_per_step=[[], [], [], [0]])
    nav = out["nav"]
    assert (nav["collisions_wall"], nav["collisions_obstacle"], nav["collisions_person"]) == (1, 1, 1)
    assert out["collisions"] == 3 and nav["outcome"] == "collision"
    # the robot drives at 1 m/s at a standing person 3 m ahead (centre): TTC at the first step
    # (3 − 0.70) s, then 0.05 s less per step
    assert nav["time_to_collision_min_s"] == pytest.approx(2.30 - 3 * 0.05)


def test_every_metrics_json_records_its_threshold_profile():
    out = _run_recorder(walls=[], contacts_obs_per_step=[[]] * 3, contacts_peds_per_step=[[]] * 3)
    th = out["thresholds"]
    assert th == threshold_profile(MetricsConfig(), 50.0)
    assert th["nav.personal_space_m"] == 0.5 and th["metrics.intimate_zone_m"] == 0.45
    assert out["threshold_profile"] == profile_hash(th) and len(out["threshold_profile"]) == 12
    other = threshold_profile(dataclasses.replace(MetricsConfig(), personal_zone_m=1.0), 50.0)
    assert profile_hash(other) != out["threshold_profile"]


def _row(thresholds, **extra):
    row = {"status": "ok", "threshold_profile": profile_hash(thresholds)}
    row.update({f"thresholds.{k}": v for k, v in thresholds.items()})
    row.update(extra)
    return row


def test_aggregation_refuses_rows_with_different_threshold_profiles_naming_the_thresholds():
    a = threshold_profile(MetricsConfig(), 50.0)
    b = dict(a, **{"nav.personal_space_m": 1.0})
    check_threshold_profiles([_row(a), _row(a)], "sweep.toml")  # one profile: fine
    with pytest.raises(ScenarioError, match=r"sweep.toml: thresholds: .*nav\.personal_space_m \(0\.5 vs 1\.0\)"):
        check_threshold_profiles([_row(a), _row(b)], "sweep.toml")
    legacy = {"status": "ok"}  # a metrics.json written before profiles existed
    with pytest.raises(ScenarioError, match="nav.personal_space_m"):
        check_threshold_profiles([_row(a), legacy], "sweep.toml")
    # a threshold the sweep varies on purpose is a group key, not a mix
    c = dict(a, **{"metrics.band_m": 1.5})
    check_threshold_profiles([_row(a, **{"param.metrics.band_m": 0.75}),
                              _row(c, **{"param.metrics.band_m": 1.5})], "sweep.toml")


def mixed_profile_cell(params, seed):
    """A sweep cell whose metrics.json was measured with the personal space ``params['ps']``."""
    th = dict(threshold_profile(MetricsConfig(), 50.0), **{"nav.personal_space_m": params["ps"]})
    return {"value": float(seed), "thresholds": th, "threshold_profile": profile_hash(th)}


def test_a_sweep_over_cells_of_two_threshold_profiles_is_refused(tmp_path):
    spec_path = tmp_path / "mix.toml"
    spec_path.write_text(textwrap.dedent("""
        name = "mix"
        kind = "function"
        function = "tests.unit.test_navmetrics:mixed_profile_cell"
        seeds = [0]
        [grid]
        ps = [0.5, 1.0]
    """), encoding="utf-8")
    spec = load_sweep(spec_path)
    with pytest.raises(ScenarioError, match=r"nav\.personal_space_m \(0\.5 vs 1\.0\)"):
        run_sweep(spec, tmp_path / "out", backend="local", workers=0)
    assert not (tmp_path / "out" / "results.csv").exists()
    # the cells themselves are kept: each is a valid, self-describing measurement
    cells = sorted((tmp_path / "out" / "cells").glob("*/metrics.json"))
    assert len(cells) == 2
    assert {json.loads(p.read_text())["thresholds"]["nav.personal_space_m"] for p in cells} == {0.5, 1.0}


def test_the_reference_metrics_and_thresholds_are_not_regression_gates():
    from experiments.regress import DEFAULT_GATES, load_suite

    suite = load_suite("default")
    gated = {g.metric for g in suite.gates}
    # the suite gates exactly the metrics listed in DEFAULT_GATES (plus its own [gates] table):
    # a new metrics.json key never becomes a gate by being written
    assert gated == {g.metric for g in DEFAULT_GATES}
    assert not any(m.startswith(("nav.", "thresholds", "threshold_profile")) for m in gated)
