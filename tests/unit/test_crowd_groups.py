"""Pedestrian groups: spawning in groups of k with a shared goal, the group forces of Moussaïd et
al. 2010 (attraction to the centre of mass, gaze) in both kernel paths, group goal changes, bad
input, the group-intrusion metric on a constructed case and the crowd_groups scenario."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from experiments.cli import main
from experiments.metrics import FOOTPRINT_RADIUS_M, capsule_point_distance
from experiments.social_metrics import group_discs, group_intrusion_summary
from pipeline.types import QOLO_FOOTPRINT
from sim.crowd import build_crowd
from sim.crowd.social_force import SocialForceConfig, SocialForceMotion
from sim.crowd.spawn import CrowdSpec, group_ids, spawn_crowd
from sim.pedestrians import CrowdContext

DT = 0.05
NO_WALLS = np.zeros((0, 2, 2))
NO_CIRCLES = np.zeros((0, 3))


def _ctx(k, pos, vel, radii, robot_xy=(50.0, 50.0), visible=False, walls=NO_WALLS,
         circles=NO_CIRCLES):
    x, y = robot_xy
    return CrowdContext(
        t_s=k * DT, dt_s=DT, positions=pos, velocities=vel, radii=radii,
        robot_pose=np.array([x, y, 0.0]), robot_velocity=np.array([0.3, 0.1, 0.0]),
        robot_segment=np.array([[x + 0.05, y], [x - 0.5, y]]), robot_radius_m=0.4,
        robot_visible=visible, walls=walls, circles=circles,
    )


def _walk(model, steps, **ctx):
    pos = model.initial_positions()
    vel = np.zeros_like(pos)
    radii = model.radii
    out = []
    for k in range(steps):
        pos, vel = model.step(_ctx(k, pos, vel, radii, **ctx))
        out.append(np.hstack([pos, vel]))
    return np.array(out)


def _spread(traj, groups):
    """Largest member distance from its group's centre (steps, groups)."""
    pos = traj[..., :2]
    cols = []
    for g in range(groups.max() + 1):
        mem = pos[:, groups == g]
        cols.append(np.linalg.norm(mem - mem.mean(axis=1, keepdims=True), axis=-1).max(axis=1))
    return np.column_stack(cols)


def _grouped_crowd(monkeypatch, kernels="numpy", on_goal="new_goal", **kw):
    monkeypatch.setenv("QOLO_KERNELS", kernels)
    spec = CrowdSpec(model="social_force", layout="random_crossing", density_ppsm=0.3,
                     group_size=3, region=(-4.0, -4.0, 4.0, 4.0), on_goal=on_goal, **kw)
    return build_crowd(spec, 0, np.random.default_rng(0))[0]


# ------------------------------------------------------------------ spawning
@pytest.mark.parametrize("layout", ["random_crossing", "circle_crossing", "corridor"])
def test_groups_spawn_side_by_side_with_a_shared_goal(layout):
    spec = CrowdSpec(layout=layout, count=11, group_size=3, region=(-5.0, -5.0, 5.0, 5.0))
    starts, goals = spawn_crowd(spec, np.random.default_rng(1))
    gid = group_ids(spec)
    assert starts.shape == goals.shape == (11, 2)
    assert gid.tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3]  # the last group keeps who is left
    sep = spec.separation_m
    d = np.linalg.norm(starts[:, None] - starts[None], axis=-1) + 1e9 * np.eye(11)
    assert d.min() >= sep - 1e-9  # members of different groups are no closer than within one
    for g in range(4):
        s, e = starts[gid == g], goals[gid == g]
        way = (e - s) / np.linalg.norm(e - s, axis=1, keepdims=True)
        # Every member walks the same translation: the group's goal, at its place in the line.
        np.testing.assert_allclose(e - s, np.broadcast_to((e - s)[0], s.shape), atol=1e-9)
        # Neighbours separation_m apart, across the walking direction (a line abreast).
        np.testing.assert_allclose(np.linalg.norm(np.diff(s, axis=0), axis=1), sep, atol=1e-9)
        np.testing.assert_allclose(np.diff(s, axis=0) @ way[0], 0.0, atol=1e-9)


def test_without_groups_the_spawn_is_unchanged_and_everyone_is_alone():
    spec = CrowdSpec(layout="random_crossing", count=9)
    a = spawn_crowd(spec, np.random.default_rng(3))
    b = spawn_crowd(CrowdSpec(layout="random_crossing", count=9, group_size=1),
                    np.random.default_rng(3))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    model, _ = build_crowd(spec, 0, np.random.default_rng(3))
    assert model.n_groups == 0 and (model.groups == -1).all()


def test_bad_group_settings_are_refused():
    with pytest.raises(ValueError, match="crowd.group_size"):
        CrowdSpec(group_size=0)
    with pytest.raises(ValueError, match="crowd.group_size: groups need model = social_force"):
        CrowdSpec(model="orca", group_size=2)
    with pytest.raises(ValueError, match="crowd.group_gaze_ps"):
        CrowdSpec(group_gaze_ps=-1.0)
    with pytest.raises(ValueError, match="corridor_width_m: must exceed a group's width"):
        CrowdSpec(layout="corridor", group_size=4, corridor_width_m=2.0)


def test_a_bad_group_size_is_one_line_naming_the_key_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "runs"
    assert main(["run", "crowd_groups", "--set", "crowd.group_size=9", "--no-rerun", "--quiet",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "crowd_groups.toml" in err[0] and "crowd.group_size" in err[0]
    assert not out.exists()


# ------------------------------------------------------------------ forces
@pytest.mark.parametrize("on_goal", ["stop", "swap", "new_goal"])
def test_group_terms_compiled_equal_the_numpy_reference(on_goal, monkeypatch):
    ref = _walk(_grouped_crowd(monkeypatch, "numpy", on_goal), 200)
    got = _walk(_grouped_crowd(monkeypatch, "numba", on_goal), 200)
    # Round-off only (numpy's vectorised exp / arccos and libm's differ in the last bit).
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)


def test_group_terms_compiled_equal_numpy_among_walls_circles_and_the_robot(monkeypatch):
    walls = np.array([[[-6.0, 4.5], [6.0, 4.5]], [[4.5, -6.0], [4.5, 6.0]]])
    circles = np.array([[0.5, 0.5, 0.4]])
    ctx = dict(robot_xy=(0.0, -1.0), visible=True, walls=walls, circles=circles)
    ref = _walk(_grouped_crowd(monkeypatch, "numpy"), 120, **ctx)
    got = _walk(_grouped_crowd(monkeypatch, "numba"), 120, **ctx)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)


def test_group_members_stay_together_and_drift_apart_without_the_group_forces(monkeypatch):
    model = _grouped_crowd(monkeypatch)
    together = _spread(_walk(model, 400), model.groups)[-100:].mean()
    loose = _grouped_crowd(monkeypatch, group_gaze_ps=0.0, group_attraction_mps2=0.0)
    apart = _spread(_walk(loose, 400), loose.groups)[-100:].mean()
    # Attraction acts beyond (k - 1)/2 = 1 m from the centre: members stay about there.
    assert together < 1.2
    assert apart > 1.5 * together


def _file(gaze, attraction):
    """Two people of one group one behind the other, walking +x to goals 20 m ahead."""
    cfg = SocialForceConfig(preferred_speed_mps=1.0, group_gaze_ps=gaze,
                            group_attraction_mps2=attraction)
    starts = np.array([[1.5, 0.0], [0.0, 0.0]])
    return SocialForceMotion([0, 1], starts, starts + [20.0, 0.0], cfg, np.full(2, 0.3),
                             groups=np.array([7, 7]))


def test_the_gaze_term_slows_the_member_ahead_of_its_group(monkeypatch):
    monkeypatch.setenv("QOLO_KERNELS", "numpy")
    free = _walk(_file(0.0, 0.0), 40)[-1]
    gazing = _walk(_file(4.0, 0.0), 40)[-1]
    # The leader has the group's centre behind it (beyond its 90° vision field) and slows down.
    assert gazing[0, 2] < free[0, 2] - 0.2
    assert gazing[0, 0] - gazing[1, 0] < free[0, 0] - free[1, 0] - 0.2


def test_attraction_pulls_a_member_back_toward_its_group_only_beyond_the_threshold(monkeypatch):
    monkeypatch.setenv("QOLO_KERNELS", "numpy")
    cfg = SocialForceConfig(preferred_speed_mps=1.0, group_gaze_ps=0.0, evasion_gain=0.0,
                            group_attraction_mps2=3.0, ped_strength_mps2=0.0)
    starts = np.array([[0.0, 0.0], [0.0, 3.0], [0.0, 0.9]])  # a far pair, and a near one
    goals = starts + [20.0, 0.0]
    far = SocialForceMotion([0, 1], starts[:2], goals[:2], cfg, np.full(2, 0.3),
                            groups=np.array([0, 0]))
    y = _walk(far, 10)[-1][:, 1]
    assert y[0] > 0.05 and y[1] < 3.0 - 0.05  # 1.5 m from the centre > 0.5 m: pulled in
    near = SocialForceMotion([0, 1], starts[[0, 2]], goals[[0, 2]], cfg, np.full(2, 0.3),
                             groups=np.array([0, 0]))
    y = _walk(near, 10)[-1][:, 1]
    np.testing.assert_allclose(y, [0.0, 0.9], atol=1e-9)  # 0.45 m < 0.5 m: no attraction


def test_a_group_takes_its_new_goal_together(monkeypatch):
    monkeypatch.setenv("QOLO_KERNELS", "numpy")
    cfg = SocialForceConfig(preferred_speed_mps=1.0, on_goal="new_goal")
    starts = np.array([[0.0, -0.35], [0.0, 0.35], [5.0, 0.0]])
    goals = starts + [1.0, 0.0]
    model = SocialForceMotion([0, 1, 2], starts, goals, cfg, np.full(3, 0.3),
                              groups=np.array([0, 0, -1]), goal_region=(-8.0, -8.0, 8.0, 8.0),
                              rng=np.random.default_rng(5))
    _walk(model, 40)
    assert model.goals_reached[0] >= 1 and model.goals_reached[0] == model.goals_reached[1]
    # The pair's goals keep their offset: one new goal for the group, each at its place.
    np.testing.assert_allclose(model.goals[1] - model.goals[0], [0.0, 0.7], atol=1e-9)
    assert not np.allclose(model.goals[0], goals[0])


# ------------------------------------------------------------------ the metric
def test_group_space_is_the_circle_through_its_members_and_absent_people_do_not_count():
    pos = np.array([[0.0, -0.5], [0.0, 0.5], [4.0, 4.0], [9.0, 0.0], [np.nan, np.nan]])
    centres, radii = group_discs(pos, np.array([0, 0, -1, 1, 1]))
    np.testing.assert_allclose(centres[0], [0.0, 0.0])
    assert radii[0] == pytest.approx(0.5)
    assert np.isnan(radii[1]) and np.isnan(centres[1]).all()  # one member present: no group


def _drive_past(lateral_m, steps=121, v=0.05 / DT):
    """Seconds inside the group space (and entries) of a robot driving +x at ``v`` at y =
    ``lateral_m`` past a pair standing at (0, ±0.5), from x = -3 m."""
    gid = np.array([0, 0, -1])
    people = np.array([[0.0, -0.5], [0.0, 0.5], [0.0, lateral_m + 0.1]])  # + someone alone
    inside = np.zeros((steps, 1), bool)
    for t in range(steps):
        pose = np.array([-3.0 + v * DT * t, lateral_m, 0.0])
        centres, radii = group_discs(people, gid)
        inside[t] = capsule_point_distance(pose, centres) < radii + FOOTPRINT_RADIUS_M
    return group_intrusion_summary(inside, DT)


def test_group_intrusion_is_the_time_the_footprint_overlaps_the_group_space():
    through = _drive_past(0.0)
    # Axis from x + rear to x + front within 0.5 + 0.4 m of the pair's centre, at 1 m/s.
    reach = 0.5 + FOOTPRINT_RADIUS_M
    expected = (2 * reach + QOLO_FOOTPRINT.front_x_m - QOLO_FOOTPRINT.rear_x_m) / 1.0
    assert through["group_intrusion_s"] == pytest.approx(expected, abs=DT + 1e-9)
    assert through["group_intrusions"] == 1
    assert _drive_past(2.0) == {"group_intrusion_s": 0.0, "group_intrusions": 0}


def test_the_groups_scenario_runs_and_reports_group_intrusion(tmp_path):
    out = tmp_path / "runs"
    assert main(["run", "crowd_groups", "--set", "duration_s=2", "--no-video", "--no-rerun",
                 "--quiet", "--out", str(out)]) == 0
    (run,) = (out / "crowd_groups").iterdir()
    social = json.loads((run / "metrics.json").read_text())["social"]
    assert math.isfinite(social["group_intrusion_s"]) and social["group_intrusion_s"] >= 0.0
    assert isinstance(social["group_intrusions"], int)


def test_a_world_without_people_reports_no_group_intrusion(tmp_path):
    # The thesis's static-ellipse scenario has no pedestrian at all: the group metric is zero,
    # not an error at the end of the run.
    from experiments.config import load_scenario, resolve_scenario
    from experiments.runner import run_episode

    sc = load_scenario(resolve_scenario("thesis_ch6_static_ellipses"), [("duration_s", 0.5)])
    res = run_episode(sc, seed=0, out_dir=tmp_path / "run", video=False, rerun=False,
                      progress=False)
    assert res.metrics["social"]["group_intrusion_s"] == 0.0
    assert res.metrics["social"]["group_intrusions"] == 0
