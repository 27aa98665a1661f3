"""Baseline policies (ORCA, social force, DWA) and the thesis stack behind ``pipeline.policy``:
each drives an ideal unicycle to a goal on a free path and past a standing person without
contact, with finite commands inside the Table 6.1 limits; the DWA keeps to its dynamic window."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pipeline.control import ControlConfig
from pipeline.control.unicycle import UnicycleSim
from pipeline.perception.enlargement import enlarge_obstacles
from pipeline.planning import DSPlanner, PlannerConfig
from pipeline.policy import POLICIES, PoliciesConfig, make_policy
from pipeline.policy.common import Capsules, capsules
from pipeline.policy.config import DsMpcPolicyConfig
from pipeline.policy.governor import footprint_speed_scale
from pipeline.policy.dwa import dynamic_window
from pipeline.stack import Stack, StackConfig
from pipeline.types import QOLO_FOOTPRINT, Obstacles, RobotState, Target

GOAL = np.array([5.0, 0.0])
PERSON_R = 0.25
QOLO_R = 0.40  # Qolo's footprint capsule radius: contact below person radius + this
DT = 0.05


def _drive(name, obstacles, start=(0.0, 0.0, 0.0), seconds=30.0, goal=GOAL):
    """Closed loop on an ideal unicycle: planner (attractor) → policy → command → unicycle.

    Returns the poses (T, 3), the commands (T, 2) and whether the goal was reached (0.3 m)."""
    planning = PlannerConfig(attractor="goal")
    control = ControlConfig()
    planner = DSPlanner(planning)
    policy = make_policy(name, PoliciesConfig(), planning, control)
    sim = UnicycleSim(pose=start, dt_s=DT)
    poses, cmds = [], []
    reached = False
    for k in range(int(seconds / DT)):
        t = k * DT
        state = RobotState(t, sim.pose, sim.twist)
        plan = planner.step(state, obstacles, None, goal, t)
        plan = policy.plan(state, plan, obstacles, None, t)
        cmd = policy.control(state, plan, obstacles, None, t)
        cmds.append((cmd.v_mps, cmd.omega_radps))
        sim.apply(cmd.v_mps, cmd.omega_radps)
        poses.append(sim.pose.copy())
        if np.hypot(*(sim.pose[:2] - goal)) < 0.3:
            reached = True
            break
    return np.array(poses), np.array(cmds), reached


def _person(x=2.5, y=0.05):
    raw = Obstacles.circles([[x, y]], PERSON_R, track_id=[0])
    return enlarge_obstacles(raw, "linear", 0.3, 0.2)  # as perception hands it over (Eq. 8.4)


def _assert_within_limits(cmds):
    lim = ControlConfig().limits
    assert np.all(np.isfinite(cmds))
    assert np.all(cmds[:, 0] <= lim.v_max_mps + 1e-9) and np.all(cmds[:, 0] >= lim.v_min_mps - 1e-9)
    assert np.all(np.abs(cmds[:, 1]) <= lim.omega_max_radps + 1e-9)
    dv = np.abs(np.diff(cmds, axis=0))
    assert np.all(dv[:, 0] <= lim.accel_max_mps2 * DT + 1e-9)
    assert np.all(dv[:, 1] <= lim.ang_accel_max_radps2 * DT + 1e-9)


@pytest.mark.parametrize("name", sorted(POLICIES))
def test_policy_drives_to_the_goal_on_a_free_path(name):
    poses, cmds, reached = _drive(name, Obstacles.empty())
    assert reached, poses[-1]
    _assert_within_limits(cmds)
    # a free straight path: no detour (the baselines cruise at max_ds = 0.5 m/s)
    assert np.max(np.abs(poses[:, 1])) < 0.2


@pytest.mark.parametrize("name", sorted(POLICIES))
def test_policy_passes_a_standing_person_on_the_straight_line_without_contact(name):
    # 5 cm off the line: exactly on it, every reactive method (the DS included) has a saddle
    # point it only leaves through noise, which perception always has
    person = _person()
    poses, cmds, reached = _drive(name, person)
    assert reached, poses[-1]
    _assert_within_limits(cmds)
    gap = np.min(np.linalg.norm(poses[:, :2] - person.center[0], axis=1))
    assert gap > PERSON_R + QOLO_R, gap


# The two baselines that predict with the obstacles' velocities (ORCA's velocity obstacles, DWA's
# moving capsules); social force reacts to distances only and meets a non-reactive walker at
# 0.39 m (centre to centre) here.
@pytest.mark.parametrize("name", ["orca", "dwa"])
def test_baseline_that_predicts_avoids_a_person_walking_head_on(name):
    walker = enlarge_obstacles(
        Obstacles.circles([[6.0, 0.05]], PERSON_R, velocity=[[-0.8, 0.0]], track_id=[0]),
        "linear",
        0.3,
        0.2,
    )
    planning = PlannerConfig(attractor="goal")
    planner = DSPlanner(planning)
    policy = make_policy(name, PoliciesConfig(), planning, ControlConfig())
    sim = UnicycleSim(pose=(0.0, 0.0, 0.0), dt_s=DT)
    goal = np.array([8.0, 0.0])
    gaps = []
    for k in range(int(12.0 / DT)):
        t = k * DT
        c = walker.center + t * walker.velocity  # the tracked obstacle moves as estimated
        obs = dataclasses.replace(walker, center=c)
        state = RobotState(t, sim.pose, sim.twist)
        plan = policy.plan(state, planner.step(state, obs, None, goal, t), obs, None, t)
        cmd = policy.control(state, plan, obs, None, t)
        sim.apply(cmd.v_mps, cmd.omega_radps)
        gaps.append(np.hypot(*(sim.pose[:2] - c[0])))
    assert min(gaps) > PERSON_R + QOLO_R, min(gaps)


def test_dynamic_window_is_what_one_period_at_the_acceleration_limits_reaches():
    control = ControlConfig()
    lim = control.limits
    v_lo, v_hi, w_lo, w_hi = dynamic_window((0.3, 0.5), control, v_cap=0.5)
    assert v_lo == pytest.approx(0.3 - lim.accel_max_mps2 * DT)
    assert v_hi == pytest.approx(0.3 + lim.accel_max_mps2 * DT)
    assert w_lo == pytest.approx(0.5 - lim.ang_accel_max_radps2 * DT)
    assert w_hi == pytest.approx(0.5 + lim.ang_accel_max_radps2 * DT)
    # capped by the cruising speed and by the turn-rate limit; forward only
    assert dynamic_window((0.5, 2.95), control, v_cap=0.5)[1] == pytest.approx(0.5)
    assert dynamic_window((0.5, 2.95), control, v_cap=0.5)[3] == pytest.approx(lim.omega_max_radps)
    assert dynamic_window((0.0, 0.0), control, v_cap=0.5)[0] == 0.0
    # reversing faster than one period can undo: the window is the reachable speed nearest 0
    lo, hi, _, _ = dynamic_window((-0.5, 0.0), control, v_cap=0.5)
    assert lo == hi == pytest.approx(-0.5 + lim.accel_max_mps2 * DT)


def test_dwa_commands_stay_in_the_dynamic_window_among_people():
    rng = np.random.default_rng(4)
    people = enlarge_obstacles(
        Obstacles.circles(
            rng.uniform([1.0, -2.0], [4.0, 2.0], (8, 2)),
            PERSON_R,
            velocity=rng.normal(0.0, 0.3, (8, 2)),
            track_id=np.arange(8),
        ),
        "linear",
        0.3,
        0.2,
    )
    _, cmds, _ = _drive("dwa", people, seconds=10.0)
    control = ControlConfig()
    prev = (0.0, 0.0)  # the guard's previous command at rest
    for v, w in cmds:
        v_lo, v_hi, w_lo, w_hi = dynamic_window(prev, control, v_cap=PlannerConfig().max_speed_mps)
        assert v_lo - 1e-9 <= v <= v_hi + 1e-9 and w_lo - 1e-9 <= w <= w_hi + 1e-9
        prev = (v, w)


def test_capsules_turn_a_wall_into_a_thin_capsule_and_add_the_target():
    wall = Obstacles(center=[[0.0, 2.0]], axes_m=[[3.0, 0.2]], angle_rad=[0.0], track_id=[-1])
    target = Target(position=[1.0, 0.0], track_id=5, visible=True, confidence=1.0, radius_m=0.3)
    caps = capsules(wall, target, PlannerConfig())
    np.testing.assert_allclose(caps.a[0], [-2.8, 2.0])
    np.testing.assert_allclose(caps.b[0], [2.8, 2.0])
    assert caps.radius[0] == pytest.approx(0.2) and not caps.tracked[0]
    # the target: obstacle K+1 with the radius of Eq. 8.1 (0.3 + r_robot 0.3 + ε 0.2)
    assert caps.radius[1] == pytest.approx(0.8) and caps.tracked[1]


def test_unknown_policy_is_rejected_and_the_stack_exposes_the_guarded_controller():
    with pytest.raises(ValueError, match="policy"):
        StackConfig(policy="teleport")
    for name in POLICIES:
        stack = Stack(StackConfig(policy=name), goal_xy=GOAL)
        assert stack.controller is stack.policy.controller
        assert hasattr(stack.controller, "inject_failure") or name == "ds_mpc"


@pytest.mark.parametrize("name", ["orca", "social_force", "dwa"])
def test_baseline_solver_failure_gives_the_guards_fallback(name):
    stack = Stack(StackConfig(policy=name), goal_xy=GOAL)
    state = RobotState(0.0, [0.0, 0.0, 0.0], [0.4, 0.0])
    stack.controller.inject_failure(1)
    cmd, info = stack.step([], state, None, 0.0)
    assert cmd.status.value in ("fallback", "brake")
    assert np.isfinite(cmd.v_mps) and abs(cmd.v_mps) < 0.4  # braking from 0.4 m/s
    assert info.timings.control_ms >= 0.0


# ------------------------------------------------------------------ the ds_mpc speed governor
def _one_capsule(center, radius, velocity=(0.0, 0.0)):
    c = np.array([center], float)
    return Capsules(c, c.copy(), np.array([radius]), np.array([velocity], float), np.array([True]))


FP = QOLO_FOOTPRINT  # front 0.05 m ahead of the axle, rear 0.5 m behind it, radius 0.4 m


def test_governor_keeps_the_footprints_approach_speed_below_alpha_times_the_gap():
    pose = np.zeros(3)
    # a person of radius 0.25 whose centre is 1.0 m ahead: gap 1.0 − 0.05 − 0.4 − 0.25 = 0.3 m
    caps = _one_capsule((1.0, 0.0), 0.75)
    s, h = footprint_speed_scale(pose, 0.5, 0.0, caps, np.array([0.25]), FP, 0.5)
    assert h == pytest.approx(0.3)
    assert s * 0.5 == pytest.approx(0.5 * 0.3)  # approach speed = α h
    # moving away or standing still: no bound; far away: no bound
    assert footprint_speed_scale(pose, -0.5, 0.0, caps, np.array([0.25]), FP, 0.5)[0] == 1.0
    assert footprint_speed_scale(pose, 0.0, 0.0, caps, np.array([0.25]), FP, 0.5)[0] == 1.0
    far = _one_capsule((6.0, 0.0), 0.75)
    assert footprint_speed_scale(pose, 0.5, 0.0, far, np.array([0.25]), FP, 0.5)[0] == 1.0
    # touching while approaching: stop
    touching = _one_capsule((0.65, 0.0), 0.75)
    assert footprint_speed_scale(pose, 0.5, 0.0, touching, np.array([0.25]), FP, 0.5)[0] == 0.0


def test_governor_slows_a_turn_on_the_spot_that_swings_the_rear_into_a_person():
    # a person beside Qolo's rear (0.5 m behind the axle, 0.8 m to the left): turning clockwise
    # (ω < 0) swings the rear towards them at ≈ 0.5 |ω|; a disc robot would not approach at all
    pose = np.zeros(3)
    caps = _one_capsule((-0.5, 0.8), 0.75)  # gap 0.8 − 0.4 − 0.25 = 0.15 m
    s_cw, h = footprint_speed_scale(pose, 0.0, -1.0, caps, np.array([0.25]), FP, 0.5)
    assert h == pytest.approx(0.15)
    assert s_cw * 0.5 == pytest.approx(0.5 * 0.15)  # |ω| s · 0.5 m lever = α h
    assert footprint_speed_scale(pose, 0.0, 1.0, caps, np.array([0.25]), FP, 0.5)[0] == 1.0


def test_governor_scale_is_finite_for_non_finite_obstacles():
    for bad in (np.nan, np.inf):
        caps = Capsules(np.array([[1.0, bad]]), np.array([[1.0, 0.0]]), np.array([bad]),
                        np.zeros((1, 2)), np.array([True]))
        s, _ = footprint_speed_scale(np.zeros(3), 0.5, 0.3, caps, np.array([bad]), FP, 1.0)
        assert 0.0 <= s <= 1.0


def test_governor_ignores_the_persons_own_motion():
    # the robot's approach speed is what the at-fault rule judges: a person walking at the robot
    # changes nothing (their velocity is not an input), so a robot moving away is never stopped
    walking = _one_capsule((1.0, 0.0), 0.75, velocity=(-1.0, 0.0))
    assert footprint_speed_scale(np.zeros(3), -0.5, 0.0, walking, np.array([0.25]), FP, 0.5)[0] == 1.0


def test_governed_ds_mpc_slows_before_a_standing_person_and_never_touches_them():
    planning = PlannerConfig(attractor="goal")
    governed = PoliciesConfig(ds_mpc=DsMpcPolicyConfig(speed_governor=True, closing_rate_per_s=0.5))
    policy = make_policy("ds_mpc", governed, planning, ControlConfig())
    planner = DSPlanner(planning)
    person = _person(x=2.5, y=0.0)  # dead ahead on the line to the goal
    sim = UnicycleSim(pose=(0.0, 0.0, 0.0), dt_s=DT)
    scales, gaps = [], []
    for k in range(int(20.0 / DT)):
        t = k * DT
        state = RobotState(t, sim.pose, sim.twist)
        plan = planner.step(state, person, None, GOAL, t)
        cmd = policy.control(state, policy.plan(state, plan, person, None, t), person, None, t)
        sim.apply(cmd.v_mps, cmd.omega_radps)
        scales.append(policy.last_speed_scale)
        seg = QOLO_FOOTPRINT.segment(sim.pose)
        ab = seg[1] - seg[0]
        tt = np.clip(((np.array([2.5, 0.0]) - seg[0]) @ ab) / (ab @ ab), 0.0, 1.0)
        gaps.append(np.hypot(*(np.array([2.5, 0.0]) - seg[0] - tt * ab)) - 0.4 - PERSON_R)
    assert min(scales) < 1.0  # it did slow down
    assert min(gaps) > 0.0  # and the real outline never touched the person
