"""Fault injection: every fault class has a defined behaviour, never a crash or a NaN command.

Sensor faults (LIDAR dropout, NaN/inf ranges, spikes, timestamp jitter, frozen scan, detector
false positives, missed target, pose jumps), compute faults (solver failure / NaN / exception,
deadline overrun, stage exceptions) and world faults (pedestrian inside the robot, pedestrians
pushing it, pinned against a wall, target through a wall or out of range) run the shipped
``fault_*`` scenarios in closed loop and assert what the robot does.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np
import pytest

from experiments.config import load_scenario, resolve_scenario
from experiments.fault_injector import FaultInjector
from experiments.faults import (
    FalsePositivesFault,
    FaultsConfig,
    FrozenScanFault,
    LidarDropoutFault,
    MissedTargetFault,
    NanRangesFault,
    PoseJumpFault,
    RangeSpikesFault,
    TimestampJitterFault,
    parse_faults,
)
from experiments.episode import Hook, Observation
from experiments.runner import run_episode
from experiments.wiring import build_policy
from pipeline.types import PeopleDetections, RobotLimits, RobotState, Scan, Target

LIM = RobotLimits()


class _Recorder(Hook):
    """Episode hook that keeps, per step, the command and what perception said."""

    def __init__(self, stack):
        self.stack = stack
        self.rows = []

    def on_decision(self, obs, decision):
        cmd, info = decision.command, decision.info
        tgt = obs.ground_truth.target()
        pts = info.get("scan_points")
        self.rows.append(dict(
            t=obs.t_s, v=cmd.v_mps, w=cmd.omega_radps, status=cmd.status.value,
            perception=info["perception_status"], stack=info["status"],
            visible=bool(info["target_visible"]), track=info["target_track_id"],
            est=None if info["target_position"] is None else np.array(info["target_position"]),
            truth=None if tgt is None else np.array(tgt.position),
            points_finite=pts is None or bool(np.all(np.isfinite(pts))),
        ))


def _run(name, tmp_path, duration_s=None):
    sc = load_scenario(resolve_scenario(name))
    if duration_s is not None:
        sc = dataclasses.replace(sc, duration_s=duration_s)
    pol = build_policy(sc, sc.seed)
    rec = _Recorder(pol.stack)
    res = run_episode(sc, out_dir=tmp_path / name, rerun=False, policy=pol, hooks=[rec])
    _assert_safe(rec.rows, res.metrics)
    return rec.rows, res.metrics


def _assert_safe(rows, m):
    """Every command finite, within Table 6.1, with a valid status; metrics consistent."""
    assert rows
    for r in rows:
        assert math.isfinite(r["v"]) and math.isfinite(r["w"]), r
        assert LIM.v_min_mps - 1e-9 <= r["v"] <= LIM.v_max_mps + 1e-9, r
        assert abs(r["w"]) <= LIM.omega_max_radps + 1e-9, r
        assert r["status"] in ("ok", "fallback", "brake"), r
        assert r["points_finite"], r
    assert m["steps"] == len(rows)
    assert m["collisions"] == m["collisions_pedestrians"] + m["collisions_obstacles"]
    assert sum(m["command_status"].values()) == len(rows)
    assert m["solver_failures"] == len(rows) - m["command_status"].get("ok", 0)
    if "faults" in m:
        assert m["faults"]["nonfinite_commands"] == 0


def _window(rows, t0, t1):
    return [r for r in rows if t0 - 1e-9 <= r["t"] < t1 - 1e-9]


def _n(rows, t0, t1):
    return len(_window(rows, t0, t1))


def _close(r, tol=0.7):
    return r["est"] is not None and r["truth"] is not None and \
        float(np.linalg.norm(r["est"] - r["truth"])) <= tol


# ------------------------------------------------------------------------------ sensor faults
def test_lidar_dropout_sector_whole_sensor_and_recovery(tmp_path):
    rows, m = _run("fault_lidar_dropout", tmp_path, duration_s=9.0)
    f = m["faults"]
    assert f["windows"]["lidar_dropout"] == 3  # sector, whole, rear (first period)
    assert f["injected_steps"]["lidar_dropout"] > 60
    # front sector blind: the rear LIDAR and the rest of the front one keep the target tracked
    sector = _window(rows, 1.0, 3.0)
    assert all(r["perception"] != "empty_scan" for r in sector)
    assert all(r["track"] >= 0 for r in sector)
    # no scan message at all: perception says so every step, the target is coasted, not seen
    blind = _window(rows, 4.0, 5.5)
    assert blind and all(r["perception"] == "empty_scan" for r in blind)
    assert not any(r["visible"] for r in blind)
    # back: the same person is tracked again within 2 s
    after = _window(rows, 5.5, 7.5)
    assert any(r["visible"] and _close(r) for r in after)


def test_nan_inf_ranges_and_spikes_are_filtered(tmp_path):
    rows, m = _run("fault_corrupt_ranges", tmp_path, duration_s=11.0)
    f = m["faults"]
    assert f["injected_steps"]["nan_ranges"] == _n(rows, 1.0, 6.0)
    assert f["injected_steps"]["range_spikes"] == _n(rows, 6.0, 11.0)
    # NaN/inf beams never reach the scan points (checked in _assert_safe) nor the detector
    for r in _window(rows, 1.0, 11.0):
        assert r["perception"] not in ("detector_error", "error"), r
    # 30 % of the beams corrupt: the target is still tracked most of the time
    nan_w = _window(rows, 1.5, 6.0)
    assert np.mean([r["visible"] for r in nan_w]) >= 0.8
    spk = _window(rows, 6.0, 11.0)
    assert np.mean([r["visible"] for r in spk]) >= 0.8
    assert m["collisions_obstacles"] == 0


def test_timestamp_jitter_and_frozen_scan(tmp_path):
    rows, m = _run("fault_stale_sensors", tmp_path, duration_s=10.0)
    f = m["faults"]
    assert f["injected_steps"]["timestamp_jitter"] == _n(rows, 1.0, 6.0)
    assert f["injected_steps"]["frozen_scan"] == _n(rows, 7.0, 9.0)
    # jitter: the stack keeps solving normally and keeps the target
    jit = _window(rows, 1.0, 6.0)
    assert all(r["status"] == "ok" for r in jit)
    assert np.mean([r["visible"] for r in jit]) >= 0.8
    # frozen scans: no error; the estimate stays finite
    frozen = _window(rows, 7.0, 9.0)
    assert all(r["perception"] not in ("detector_error", "error") for r in frozen)
    assert all(r["est"] is not None and np.all(np.isfinite(r["est"])) for r in frozen)


@pytest.fixture(scope="module")
def detector_run(tmp_path_factory):
    return _run("fault_detector", tmp_path_factory.mktemp("detector"))


def test_false_positive_burst_does_not_steal_target_and_missed_target_is_reported(detector_run):
    rows, m = detector_run
    f = m["faults"]
    assert f["injected_steps"]["false_positives"] == _n(rows, 0.0, 3.0)
    assert f["injected_steps"]["missed_target"] == _n(rows, 9.5, 12.5)
    # 15 fake people a step during acquisition: the real target is still the one acquired
    acq = _window(rows, 1.0, 3.0)
    assert np.mean([_close(r) for r in acq]) >= 0.9
    assert all(_close(r) for r in _window(rows, 8.0, 9.5))
    # missed for 3 s: perception reports it occluded, then lost; never seen; the robot slows
    missed = _window(rows, 9.6, 12.5)
    assert all(not r["visible"] for r in missed)
    assert {r["perception"] for r in missed} <= {"target_occluded", "target_lost", "no_target"}
    assert any(r["perception"] == "target_lost" for r in missed)
    before = np.median([abs(r["v"]) for r in _window(rows, 8.0, 9.5)])
    assert min(abs(r["v"]) for r in missed) <= 0.5 * before


def test_missed_target_reacquires_the_same_person(detector_run):
    rows, _ = detector_run
    after = _window(rows, 12.5, 15.0)
    assert any(r["visible"] and _close(r) for r in after)
    assert not any(r["visible"] and not _close(r, 1.0) for r in after)


# Was a finding (the bystander crossing 1.3 m away was adopted within 1 s and followed); fixed in
# pipeline/perception/target_choice.py: re-acquisition gated on the predicted position and velocity,
# confirmed by several people detections, never onto a track seen together with the target.
def test_missed_target_with_bystander_is_not_swapped(tmp_path):
    rows, m = _run("fault_missed_target_bystander", tmp_path, duration_s=10.5)
    tid = _window(rows, 1.0, 5.0)[0]["track"]
    assert tid >= 0 and all(r["track"] == tid for r in _window(rows, 1.0, 5.0))
    missed = _window(rows, 5.1, 8.0)
    assert not any(r["visible"] and _close(r) for r in missed)  # the injector hides the target
    assert not any(r["visible"] for r in missed)  # ... and nobody else is taken for it
    assert {r["track"] for r in missed} == {tid}  # still looking for the same person
    assert {r["perception"] for r in missed} <= {"target_occluded", "target_lost"}
    # after the miss: the real target is re-acquired (a new track on it), nobody else
    after = _window(rows, 8.0, 10.5)
    assert any(r["visible"] and _close(r, 0.3) for r in _window(rows, 8.0, 9.0))
    assert not any(r["visible"] and not _close(r, 0.7) for r in after)


def test_pose_jump_and_nan_pose(tmp_path):
    rows, m = _run("fault_pose_jump", tmp_path, duration_s=11.0)
    f = m["faults"]
    assert f["injected_steps"]["pose_jump"] >= 50
    # NaN pose estimate: perception says bad_pose, the controller refuses the state (never "ok"):
    # it follows the shifted previous plan while it lasts (N = 20 steps), then brakes
    nan_w = _window(rows, 7.0, 8.5)
    assert len(nan_w) > 20  # longer than the N = 20 plan
    assert all(r["perception"] == "bad_pose" for r in nan_w)
    assert all(r["status"] in ("fallback", "brake") for r in nan_w)
    st = [r["status"] for r in nan_w]
    assert st[0] == "fallback" and st[-1] == "brake"
    brake = [abs(r["v"]) for r in nan_w if r["status"] == "brake"]
    assert all(b <= a + 1e-9 for a, b in zip(brake, brake[1:])) and brake[-1] < brake[0]
    # 1 m jump: bounded commands (in _assert_safe) and normal solving again 1 s later
    assert all(r["status"] == "ok" for r in _window(rows, 4.5, 7.0))
    assert all(r["status"] == "ok" for r in _window(rows, 9.0, 9.5))


# ------------------------------------------------------------------------------ compute faults
def test_solver_failure_nan_exception_and_overrun_fall_back_and_are_counted(tmp_path, caplog):
    caplog.set_level(logging.INFO)
    rows, m = _run("fault_solver", tmp_path, duration_s=11.0)
    f = m["faults"]
    assert f["injected_steps"]["deadline_overrun"] == _n(rows, 8.0, 9.0)
    for t0, t1 in ((3.0, 4.0), (5.0, 6.0), (8.0, 9.0)):  # fail, exception, overrun: every step
        w = _window(rows, t0, t1)
        assert w and all(r["status"] in ("fallback", "brake") for r in w), (t0, t1)
    nan_w = _window(rows, 4.0, 5.0)
    assert sum(r["status"] != "ok" for r in nan_w) >= 3  # probability 0.5
    # the deadline is judged on the modelled compute time: exactly the injected 80 ms overruns count,
    # however loaded the machine is (wall-clock misses are reported apart, under compute)
    assert m["pipeline"]["fault_counts"]["deadline"] == _n(rows, 8.0, 9.0)
    assert m["solver_failures"] >= 60
    # the fallback brakes when no shifted plan is left: speed falls at most at the accel limit
    for a, b in zip(rows, rows[1:]):
        if b["status"] == "brake":
            assert abs(b["v"]) <= abs(a["v"]) + 1e-9
            assert abs(b["v"] - a["v"]) <= LIM.accel_max_mps2 * 0.05 + 1e-9
    # and solving resumes afterwards
    assert all(r["status"] == "ok" for r in _window(rows, 9.5, 11.0))
    # logged once per episode, not per step
    raised = [r for r in caplog.records if "solve raised" in r.getMessage()
              and r.levelno >= logging.WARNING]
    assert len(raised) == 1


def test_stage_exceptions_give_safe_commands_counted_and_logged_once(tmp_path, caplog):
    caplog.set_level(logging.WARNING)
    rows, m = _run("fault_stage_exceptions", tmp_path, duration_s=10.0)
    counts = m["pipeline"]["fault_counts"]
    for stage in ("perception", "planning", "control"):
        t0 = {"perception": 2.0, "planning": 5.0, "control": 8.0}[stage]
        assert abs(counts[stage] - _n(rows, t0, t0 + 1.0)) <= 1, counts
        logged = [r for r in caplog.records if f"pipeline {stage} failed" in r.getMessage()]
        assert len(logged) == 1, stage
    assert m["faults"]["stack_fault_counts"] == counts
    for t0, t1 in ((2.0, 3.0), (5.0, 6.0), (8.0, 9.0)):
        w = _window(rows, t0, t1)
        assert all(r["stack"] in ("fallback", "brake") and r["status"] != "ok" for r in w)
    # planning failure → zero desired velocity; control failure → bounded brake: both slow down
    for t0, t1 in ((5.0, 6.0), (8.0, 9.0)):
        sp = [abs(r["v"]) for r in _window(rows, t0, t1)]
        assert sp[-1] <= 0.05 + 1e-9 or sp[-1] < sp[0]
    ctrl = _window(rows, 8.0, 9.0)
    assert all(r["status"] == "brake" for r in ctrl)
    assert m["command_status"].get("fallback", 0) + m["command_status"].get("brake", 0) >= 58


# ------------------------------------------------------------------------------ world faults
def _events(contacts):
    prev_p, prev_o, n_p, n_o = set(), set(), 0, 0
    for p, o, _ in contacts:
        n_p += len(p - prev_p)
        n_o += len(o - prev_o)
        prev_p, prev_o = p, o
    return n_p, n_o


def _run_world(name, tmp_path_factory):
    """Run with a spy on the raw contacts (and the chassis' up-axis z) the runner sees."""
    from sim import constants as C
    from sim.world import World

    contacts = []
    orig = World.contacts

    def spy(self):
        c = orig(self)
        up = float(self.data.xmat[self.model.body(C.BASE_BODY).id].reshape(3, 3)[2, 2])
        contacts.append(({int(i) for i in c.pedestrians}, {int(i) for i in c.obstacles}, up))
        return c

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(World, "contacts", spy)
        d = tmp_path_factory.mktemp(name)
        rows, m = _run(name, d)
    return rows, m, contacts, d / name


@pytest.fixture(scope="module")
def inside_run(tmp_path_factory):
    return _run_world("fault_ped_inside_robot", tmp_path_factory)


@pytest.fixture(scope="module")
def push_run(tmp_path_factory):
    return _run_world("fault_peds_push_robot", tmp_path_factory)


@pytest.fixture(scope="module")
def pinned_run(tmp_path_factory):
    return _run_world("fault_pinned_wall", tmp_path_factory)


def test_pedestrian_spawned_inside_robot(inside_run):
    rows, m, contacts, _ = inside_run
    assert 0 in contacts[0][0], "the pedestrian starts in contact with the robot: a collision at t=0"
    n_p, n_o = _events(contacts)
    assert m["collisions_pedestrians"] == n_p >= 1  # one per contact onset, not per step
    assert m["collisions_obstacles"] == n_o == 0
    assert m["min_clearance_pedestrians_m"] < 0 and not m["success"]
    # the robot drives out of it (bounded commands, checked in _assert_safe)
    assert any(0 not in p for p, _, _ in contacts[: 100])


def test_pedestrians_pushing_the_robot(push_run):
    rows, m, contacts, out = push_run
    n_p, _ = _events(contacts)
    steps_in_contact = sum(bool(p) for p, _, _ in contacts)
    assert m["collisions_pedestrians"] == n_p >= 1
    assert steps_in_contact > n_p  # a sustained contact is counted once
    assert math.isfinite(m["max_contact_force_n"]) and m["max_contact_force_n"] > 0
    traj = np.load(out / "trajectory.npz")
    assert np.all(np.isfinite(traj["pose"])) and np.all(np.isfinite(traj["command"]))


def test_robot_pinned_against_wall(pinned_run):
    rows, m, contacts, _ = pinned_run
    n_p, n_o = _events(contacts)
    steps_on_wall = sum(bool(o) for _, o, _ in contacts)
    assert m["collisions_obstacles"] == n_o >= 1
    assert m["collisions_pedestrians"] == n_p >= 1
    assert steps_on_wall > n_o  # a sustained contact is one event
    assert math.isfinite(m["max_contact_force_n"])
    assert m["min_clearance_obstacles_m"] > -0.15  # pressed against it, not through it


# Was a finding (mocap pedestrians pushed with 1e5-1e6 N and tipped Qolo over); fixed in sim/world.py
# by soft frictionless pedestrian contacts and by blocking kinematic bodies at the footprint.
@pytest.mark.parametrize("which", ["inside_run", "push_run", "pinned_run"])
def test_robot_stays_upright_under_pedestrian_contact(which, request):
    _, m, contacts, _ = request.getfixturevalue(which)
    assert min(up for _, _, up in contacts) > 0.7
    assert m["max_contact_force_n"] < 5e4


def test_target_walks_through_wall(tmp_path):
    rows, m = _run("fault_target_through_wall", tmp_path)
    assert m["collisions"] == 0
    seq = [r["perception"] for r in rows]
    assert "target_lost" in seq and seq[-1] == "no_target"  # lost, then searching
    assert seq.index("target_lost") < len(seq) - 1 - seq[::-1].index("no_target")
    assert all(abs(r["v"]) <= 0.05 for r in _window(rows, 11.0, 15.0))  # stopped
    traj = np.load(tmp_path / "fault_target_through_wall" / "trajectory.npz")
    assert np.all(traj["pose"][:, 0] < 4.0)  # the robot stays on its side


def test_target_out_of_range(tmp_path):
    rows, m = _run("fault_target_out_of_range", tmp_path, duration_s=10.0)
    late = _window(rows, 3.0, 10.0)
    assert not any(r["visible"] for r in late)
    assert "target_lost" in {r["perception"] for r in late}
    assert rows[-1]["perception"] == "no_target"
    assert all(abs(r["v"]) <= 0.05 for r in _window(rows, 8.0, 10.0))  # braked, searching
    assert m["target"]["lost_frames"] >= len(late)
    assert m["collisions"] == 0


# ------------------------------------------------------------------------------ unit level
def _scan(n=360, r=3.0, sensor="front"):
    ang = -np.pi + 2 * np.pi * np.arange(n) / n
    return Scan(t_s=1.0, sensor=sensor, mount_pose=np.zeros(3), angles_rad=ang,
                ranges_m=np.full(n, r), origin_pose=np.zeros(3))


def _inj(*faults, seed=0):
    return FaultInjector(FaultsConfig(tuple((k, f) for k, f in faults)),
                         np.random.default_rng(seed))


EST = RobotState(t_s=1.0, pose=np.zeros(3))


def _apply(inj, k, t_s, scans, people, est):
    """(scans, people, estimate) after the injector's ``on_observation`` at step ``k``."""
    obs = Observation(k=k, t_s=t_s, truth=est, estimate=est, scans=tuple(scans),
                      people=people, peds=None, ground_truth=None)
    out = inj.on_observation(obs)
    return out.scans, out.people, out.estimate


def test_window_timing_and_probability():
    f = LidarDropoutFault(start_s=1.0, duration_s=0.5, period_s=2.0)
    assert [f.window_index(t) for t in (0.9, 1.0, 1.4, 1.6, 3.1, 5.2)] == [-1, 0, 0, -1, 1, 2]
    assert f.window_index(float("nan")) == -1
    inj = _inj(("nan_ranges", NanRangesFault(probability=0.3, fraction=1.0)))
    hits = sum(bool(np.isnan(_apply(inj, k, 0.05 * k, (_scan(),), None, EST)[0][0].ranges_m).all())
               for k in range(400))
    assert 80 <= hits <= 160
    assert inj.summary()["injected_steps"]["nan_ranges"] == hits


def test_injector_transforms():
    scans = (_scan(), _scan(sensor="rear"))
    s, _, _ = _apply(_inj(("d", LidarDropoutFault(sensors=("front",), sectors=((-0.5, 0.5),)))),
                     0, 1.0, scans, None, EST)
    a = s[0].angles_rad
    assert np.all(np.isinf(s[0].ranges_m[np.abs(a) <= 0.5 - 1e-9]))
    assert np.all(s[0].ranges_m[np.abs(a) > 0.5 + 1e-9] == 3.0) and np.all(s[1].ranges_m == 3.0)
    s, _, _ = _apply(_inj(("d", LidarDropoutFault(remove=True))), 0, 1.0, scans, None, EST)
    assert s == ()
    s, _, _ = _apply(_inj(("s", RangeSpikesFault(fraction=1.0, min_m=0.1, max_m=0.2))),
        0, 1.0, scans, None, EST)
    assert np.all((s[0].ranges_m >= 0.1) & (s[0].ranges_m <= 0.2))
    s, p, e = _apply(_inj(("j", TimestampJitterFault(std_s=10.0, max_s=0.2))),
        0, 1.0, scans, PeopleDetections.empty(1.0), EST)
    assert all(abs(x.t_s - 1.0) <= 0.2 for x in (*s, p, e))
    inj = _inj(("f", FrozenScanFault()))
    first, _, _ = _apply(inj, 0, 1.0, scans, None, EST)
    later, _, _ = _apply(inj, 1, 1.05, (_scan(r=1.0), _scan(r=1.0, sensor="rear")), None, EST)
    assert later[0] is first[0] and later[1] is first[1]
    _, p, _ = _apply(_inj(("fp", FalsePositivesFault(count=7, radius_m=2.0))),
        0, 1.0, scans, PeopleDetections(1.0, positions=[[5.0, 5.0]]), EST)
    assert len(p) == 8 and np.all(np.linalg.norm(p.positions[1:], axis=1) <= 2.0)
    _, _, e = _apply(_inj(("p", PoseJumpFault(mode="nan"))), 0, 1.0, scans, None, EST)
    assert np.all(np.isnan(e.pose))
    inj = _inj(("p", PoseJumpFault(jump_m=1.0, jump_rad=0.2)))
    _, _, e1 = _apply(inj, 0, 1.0, scans, None, EST)
    _, _, e2 = _apply(inj, 1, 1.05, scans, None, EST)
    assert np.hypot(*e1.pose[:2]) == pytest.approx(1.0) and abs(e1.pose[2]) == pytest.approx(0.2)
    assert np.allclose(e1.pose, e2.pose)  # one offset per window


def test_missed_target_masks_returns_and_detections_near_the_estimate():
    class _Out:
        target = Target(position=[3.0, 0.0], track_id=1, visible=True)

    inj = _inj(("m", MissedTargetFault(radius_m=0.5)))

    class _Proxy:
        last = _Out()

    inj._perception = _Proxy()
    scans = (_scan(),)
    s, p, _ = _apply(inj, 0, 1.0, scans, PeopleDetections(1.0, positions=[[3.1, 0.0], [0.0, 3.0]]),
                        EST)
    r = s[0].ranges_m
    ex = np.cos(s[0].angles_rad) * 3.0
    ey = np.sin(s[0].angles_rad) * 3.0
    near = np.hypot(ex - 3.0, ey) <= 0.5
    assert near.any() and np.all(np.isinf(r[near])) and np.all(r[~near] == 3.0)
    assert np.allclose(p.positions, [[0.0, 3.0]])


def test_parse_faults_array_and_table():
    cfg = parse_faults({"solver": [{"kind": "nan"}, {"kind": "fail", "start_s": 2.0}],
                        "frozen_scan": {"duration_s": 1.0}}, "x.toml")
    assert [k for k, _ in cfg.faults] == ["solver", "solver", "frozen_scan"]
    assert cfg.kinds() == ["frozen_scan", "solver"]
