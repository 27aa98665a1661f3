"""Closed loop: each controller, fed a DS, drives the ideal unicycle around the ch. 6 ellipses.

Scenario of thesis §6.2.1 Test 4 / §6.4.1 / §6.5.1 / §6.6.1 Test 1: start [0, −0.5, 0], goal
[10, 0], three static ellipses, 25 s.  The DS is a small self-contained Γ-based modulation of a
linear DS (thesis §5: M = E D E⁻¹, λ_r = 1 − 1/Γ, λ_e = 1 + 1/Γ; product over the obstacles,
saturated after modulation) that lives in this test file only: the planner is built elsewhere.
"""

import dataclasses

import numpy as np
import pytest

from pipeline.control import (
    BoundedMpcConfig,
    ControlConfig,
    FlatnessConfig,
    NmpcPositionConfig,
    NmpcVelocityConfig,
    make_controller,
)
from pipeline.control.unicycle import UnicycleSim
from pipeline.types import CommandStatus, PlannerOutput, RobotState

ELLIPSES = (((3.5, 0.1), (0.3, 0.4)), ((7.0, -1.0), (0.3, 0.7)), ((2.0, 0.0), (0.7, 0.3)))
START = (0.0, -0.5, 0.0)
GOAL = np.array([10.0, 0.0])
DURATION_S = 25.0
DT_S = 0.05


def gamma(p, center, axes, margin=0.0):
    """Γ of an axis-aligned ellipse: 1 on the boundary, < 1 inside (Eq. 5.5 with 2h = 2)."""
    d = np.asarray(p, float) - np.asarray(center, float)
    return (d[0] / (axes[0] + margin)) ** 2 + (d[1] / (axes[1] + margin)) ** 2


def modulated_ds(p, margin=0.15, max_speed=0.6, goal=GOAL):
    """Linear DS −(ξ − ξ_a) (Eq. 5.25) modulated by every ellipse, saturated at ``max_speed``."""
    p = np.asarray(p, float)
    f = -(p - goal)
    for center, axes in ELLIPSES:
        c = np.asarray(center, float)
        a, b = axes[0] + margin, axes[1] + margin
        d = p - c
        g = (d[0] / a) ** 2 + (d[1] / b) ** 2
        r = d / max(np.linalg.norm(d), 1e-9)
        if g <= 1.0:  # inside the enlarged obstacle: repulsion
            return r * max_speed
        n = np.array([d[0] / a ** 2, d[1] / b ** 2])
        n /= np.linalg.norm(n)
        E = np.column_stack([r, [-n[1], n[0]]])
        D = np.diag([1.0 - 1.0 / g, 1.0 + 1.0 / g])
        f = E @ D @ np.linalg.solve(E, f)
    s = np.linalg.norm(f)
    return f * (max_speed / s) if s > max_speed else f


def run_closed_loop(controller, rng=None, state_noise=None, input_noise=0.0, start=START):
    sim = UnicycleSim(pose=start, dt_s=DT_S, rng=rng, input_noise_fraction=input_noise,
                      state_noise_sigma=state_noise)
    controller.reset()
    poses, cmds = [], []
    for i in range(int(DURATION_S / DT_S)):
        meas = sim.measured_pose()
        plan = PlannerOutput(xi_dot=modulated_ds(meas[:2]), attractor=GOAL)
        cmd = controller.step(RobotState(i * DT_S, meas, sim.twist), plan, i * DT_S)
        cmds.append(cmd)
        sim.apply(cmd.v_mps, cmd.omega_radps)
        poses.append(sim.pose.copy())
    return np.array(poses), cmds


CASES = {
    "nmpc_velocity": ControlConfig(controller="nmpc_velocity"),
    "nmpc_velocity_euler_tuned_sigmoid": ControlConfig(
        controller="nmpc_velocity", integrator="euler",
        nmpc_velocity=NmpcVelocityConfig(heading="sigmoid", gain_set="tuned")),
    "nmpc_position": ControlConfig(controller="nmpc_position"),
    "bounded_mpc": ControlConfig(controller="bounded_mpc"),
    "bounded_mpc_eps0.05_N10": ControlConfig(controller="bounded_mpc", horizon=10,
                                             bounded_mpc=BoundedMpcConfig(epsilon_m=0.05)),
    "bounded_mpc_eps0.1_N10": ControlConfig(controller="bounded_mpc", horizon=10,
                                            bounded_mpc=BoundedMpcConfig(epsilon_m=0.1)),
    "stabilized_feedback": ControlConfig(controller="stabilized_feedback"),
    "flatness": ControlConfig(controller="flatness"),
    "flatness_n_step1": ControlConfig(controller="flatness", flatness=FlatnessConfig(n_step=1)),
    "flatness_n_step100": ControlConfig(controller="flatness",
                                        flatness=FlatnessConfig(n_step=100)),
}


@pytest.fixture(scope="module")
def controllers():
    # Behaviour, not timing: the 50 ms wall-clock guard is lifted so that a loaded machine cannot
    # turn a slow solve into a fallback and change the path (timing belongs to `qolo bench`).
    return {name: make_controller(dataclasses.replace(cfg, deadline_ms=1e4))
            for name, cfg in CASES.items()}


@pytest.mark.parametrize("start", [START, (0.0, 0.2, 0.0)], ids=["thesis_start", "between"])
@pytest.mark.parametrize("name", sorted(CASES))
def test_controller_fed_by_ds_reaches_goal_without_entering_ellipses(controllers, name, start):
    """The margin of the DS (0.15 m) alone keeps Γ ≥ ≈1.9 on the original ellipses; the
    second start threads between ellipses 1 and 3."""
    poses, cmds = run_closed_loop(controllers[name], start=start)
    min_gamma = min(min(gamma(p[:2], c, ax) for c, ax in ELLIPSES) for p in poses)
    assert min_gamma > 1.0, f"{name} entered an ellipse (Γ = {min_gamma:.3f})"
    # n_step = 1 plans over a single period: rough inputs (thesis Fig. 6.3), slower progress
    tol = 1.5 if name == "flatness_n_step1" else 0.3
    assert np.hypot(*(poses[-1, :2] - GOAL)) < tol
    assert all(c.status == CommandStatus.OK for c in cmds)


def test_velocity_nmpc_with_thesis_noise_avoids_ellipses(controllers):
    """§6.5.1 Test 1 noise: input ±5 % of the limits, pose N(0.03, 0.03, 0.04)."""
    poses, cmds = run_closed_loop(controllers["nmpc_velocity"], rng=np.random.default_rng(3),
                                  state_noise=(0.03, 0.03, 0.04), input_noise=0.05)
    min_gamma = min(min(gamma(p[:2], c, ax) for c, ax in ELLIPSES) for p in poses)
    assert min_gamma > 1.0
    assert np.hypot(*(poses[-1, :2] - GOAL)) < 0.4
    assert sum(c.status != CommandStatus.OK for c in cmds) == 0


def test_commands_carry_horizon_and_timing(controllers):
    ctl = controllers["nmpc_velocity"]
    ctl.reset()
    cmd = ctl.step(RobotState(0.0, START), PlannerOutput(xi_dot=[0.5, 0.0], attractor=GOAL), 0.0)
    assert cmd.horizon_states.shape == (21, 3) and cmd.horizon_inputs.shape == (20, 2)
    assert np.allclose(cmd.horizon_states[0], START)
    assert cmd.horizon_inputs[0, 0] == pytest.approx(cmd.v_mps)
    assert cmd.solve_ms > 0.0


@pytest.mark.parametrize("horizon", [7, 20])
@pytest.mark.parametrize("gain_set", ["thesis", "tuned"])
@pytest.mark.parametrize("heading", ["velocity", "target", "sigmoid"])
def test_velocity_nmpc_follows_a_moving_attractor_without_oscillating(heading, gain_set, horizon):
    """§6.5.1 Tests 2–4 analogue: a moving attractor (target + feed-forward velocity, Eq. 5.29),
    heading methods Eq. 6.49 / 6.50 / 6.51–6.53, both gain sets, N = 7 and 20."""
    from pipeline.control.closed_loop import moving_attractor_ds
    from pipeline.control.closed_loop import run_closed_loop as run

    cfg = ControlConfig(horizon=horizon, deadline_ms=1e4,
                        nmpc_velocity=NmpcVelocityConfig(heading=heading, gain_set=gain_set))
    log = run(make_controller(cfg), moving_attractor_ds(), duration_s=30.0)
    dist = np.linalg.norm(log["pose"][:, :2] - log["attractor"], axis=1)
    assert dist[-200:].mean() < 0.2
    assert log["omega"][-200:].std() < 0.05
    assert np.all(log["status"] == "ok")


def _follow_straight_target(horizon, heading, **nmpc_velocity):
    from pipeline.control.closed_loop import run_closed_loop as run
    from pipeline.control.closed_loop import straight_target_ds

    cfg = ControlConfig(horizon=horizon, deadline_ms=1e4, nmpc_velocity=NmpcVelocityConfig(
        heading=heading, gain_set="thesis", **nmpc_velocity))
    log = run(make_controller(cfg), straight_target_ds(), duration_s=14.0)
    # the DS points behind the robot at the start: it backs off, and turns round after 3 s of
    # reversing facing away from the target's heading (measured: forwards from 5.6-5.9 s on)
    settled = log["t_s"] >= 8.0
    reverse_share = float(np.mean(log["v"][settled] < -1e-3))
    heading_error = np.abs(np.angle(np.exp(1j * log["pose"][settled, 2])))  # target heads +x
    return log, reverse_share, float(np.degrees(heading_error.mean()))


@pytest.mark.parametrize("heading", ["target", "sigmoid"])
@pytest.mark.parametrize("horizon", [7, 10, 15, 20, 40])
def test_velocity_nmpc_follows_a_walking_target_forwards_at_every_horizon(horizon, heading):
    """§6.5.1 Tests 2–4 (thesis gains q_θ = 1, q_V = 10, the default ``travel_direction``): the
    target walks along +x at 0.3 m/s and the first DS velocity points slightly behind the robot.
    Every horizon ends up driving forwards, facing the target's heading."""
    log, reverse_share, heading_error_deg = _follow_straight_target(horizon, heading)
    assert reverse_share <= 0.02, f"reversing in {reverse_share:.0%} of the steps after 8 s"
    assert heading_error_deg < 45.0  # reversing with the heading π off: ≈150–180°
    assert log["v"][-40:].mean() > 0.2  # keeps up with the walker
    assert np.all(log["status"] == "ok")


def test_thesis_cost_without_direction_choice_keeps_reversing():
    """Why ``travel_direction`` exists: the literal thesis cost (symmetric under v → −v,
    θ → θ + π) keeps the reversing branch it starts on, heading about π off the target's."""
    _, reverse_share, heading_error_deg = _follow_straight_target(20, "target",
                                                                  travel_direction=False)
    assert reverse_share > 0.9 and heading_error_deg > 150.0


def _follow_straight_target_by_position(horizon, travel_direction):
    from pipeline.control.closed_loop import run_closed_loop as run
    from pipeline.control.closed_loop import straight_target_ds

    cfg = ControlConfig(controller="nmpc_position", horizon=horizon, deadline_ms=1e4,
                        nmpc_position=NmpcPositionConfig(travel_direction=travel_direction))
    log = run(make_controller(cfg), straight_target_ds(), duration_s=14.0)
    settled = log["t_s"] >= 8.0
    heading_error = np.abs(np.angle(np.exp(1j * log["pose"][settled, 2])))  # target heads +x
    return log, float(np.mean(log["v"][settled] < -1e-3)), float(np.degrees(heading_error.mean()))


@pytest.mark.parametrize("horizon", [7, 15, 30])
def test_position_nmpc_with_direction_rule_follows_a_walking_target_forwards(horizon):
    """§6.4 with the velocity form's ``travel_direction`` rule: the same walking target, the
    position nMPC drives forwards after the start at N = 7-30 (measured: 0-2 % reversing)."""
    log, reverse_share, heading_error_deg = _follow_straight_target_by_position(horizon, True)
    assert reverse_share <= 0.05, f"reversing in {reverse_share:.0%} of the steps after 8 s"
    assert heading_error_deg < 60.0
    assert log["v"][-40:].mean() > 0.2
    assert np.all(log["status"] == "ok")


def test_position_nmpc_without_direction_rule_keeps_reversing():
    """Why the position form needs the rule too: its cost (q_θ = 0.1 against q_x = q_y = 10)
    barely tells forwards from backwards, and it keeps the reversing branch it starts on."""
    _, reverse_share, heading_error_deg = _follow_straight_target_by_position(20, False)
    assert reverse_share > 0.9 and heading_error_deg > 150.0


@pytest.mark.parametrize("controller", ["nmpc_velocity", "nmpc_position"])
def test_real_time_iteration_commands_agree_with_the_converged_solve(controller):
    """``solver = "rti"`` (one Gauss–Newton SQP step per control step) against fatrop solved to
    convergence, on the same closed loop: after a 1 s warm-up the commands agree within
    0.01 m/s and 0.01 rad/s (measured ≈2e-3), and the paths within 1 mm."""
    from pipeline.control.closed_loop import moving_attractor_ds
    from pipeline.control.closed_loop import run_closed_loop as run

    logs = {}
    for solver in ("fatrop", "rti"):
        cfg = ControlConfig(controller=controller, horizon=20, solver=solver, deadline_ms=1e4)
        logs[solver] = run(make_controller(cfg), moving_attractor_ds(), duration_s=15.0)
        assert np.all(logs[solver]["status"] == "ok")
    warm = logs["rti"]["t_s"] >= 1.0
    assert np.max(np.abs(logs["rti"]["v"] - logs["fatrop"]["v"])[warm]) < 0.01
    assert np.max(np.abs(logs["rti"]["omega"] - logs["fatrop"]["omega"])[warm]) < 0.01
    assert np.max(np.abs(logs["rti"]["pose"][:, :2] - logs["fatrop"]["pose"][:, :2])) < 1e-3


def test_real_time_iteration_steps_converge_to_the_nlp_solution():
    """Iterated, the RTI's Gauss–Newton steps reach fatrop's optimum (to the NLP tolerance); the
    controller's cold start runs ``cold_iterations`` (5) of them, the warm steps one."""
    from pipeline.control.nmpc_problem import NmpcProblem
    from pipeline.control.rti import RtiSolver

    weights = np.array([1.0, 100.0, 100.0, 0.25, 0.25])
    s0 = np.array([0.0, 0.0, 0.2, 0.3, 0.0])
    ref = NmpcProblem("velocity", 20, 0.05).solve(s0, 0.6, [0.4, 0.3], weights)
    problem = NmpcProblem("velocity", 20, 0.05, solver="rti")
    rti = RtiSolver(problem, cold_iterations=30, cold_tol=1e-9).solve(
        s0, 0.6, [0.4, 0.3], weights)
    assert rti["success"] and 1 < rti["iterations"] < 30
    assert np.allclose(rti["inputs"], ref["inputs"], atol=1e-5)
    assert problem.solve(s0, 0.6, [0.4, 0.3], weights)["iterations"] <= 5
