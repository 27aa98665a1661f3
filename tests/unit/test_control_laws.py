"""Control laws: unicycle models, flatness, stabilized feedback, references, MPCs."""

import casadi as ca
import numpy as np
import pytest

from pipeline.control import ControlConfig, GAIN_SETS, grid_search
from pipeline.control.bounded_mpc import BoundedMpcQP, feedback_linearisation, point_p
from pipeline.control.flatness import cubic_path, flat_inputs, plan_flat
from pipeline.control.nmpc_problem import NmpcProblem, discrete_dynamics
from pipeline.control.references import (
    DirectionState,
    heading_reference,
    implied_direction,
    reference_positions,
    sigmoid_heading,
    travel_direction,
    unwrap_near,
)
from pipeline.control.stabilized_feedback import (
    GRID_VALUES,
    grid_cells,
    simulate_to_pose,
    stabilized_feedback_law,
)
from pipeline.control.unicycle import UnicycleSim, step_euler, step_rk4
from pipeline.types import RobotLimits

LIM = RobotLimits()


# ----------------------------------------------------------------------------- unicycle
def test_rk4_matches_the_exact_arc_and_euler_is_first_order():
    v, w, dt = 1.0, 1.0, 0.05
    exact = np.array([np.sin(w * dt) / w, (1 - np.cos(w * dt)) / w, w * dt])
    assert np.allclose(step_rk4([0, 0, 0], v, w, dt), exact, atol=1e-9)
    assert np.abs(step_euler([0, 0, 0], v, w, dt) - exact).max() < 2e-3


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_casadi_prediction_model_matches_numpy(integrator):
    F = discrete_dynamics(0.05, integrator)
    s = np.array([0.3, -0.2, 0.7, 0.4, -0.5])
    a = np.array([1.0, 2.0])
    out = np.asarray(F(s, a)).ravel()
    u = s[3:] + 0.05 * a
    ref = (step_rk4 if integrator == "rk4" else step_euler)(s[:3], u[0], u[1], 0.05)
    assert np.allclose(out[:3], ref) and np.allclose(out[3:], u)


def test_unicycle_sim_noise_is_seeded():
    a = UnicycleSim(rng=np.random.default_rng(1), input_noise_fraction=0.05)
    b = UnicycleSim(rng=np.random.default_rng(1), input_noise_fraction=0.05)
    for _ in range(10):
        a.apply(0.5, 0.1)
        b.apply(0.5, 0.1)
    assert np.array_equal(a.pose, b.pose)


# ----------------------------------------------------------------------------- flatness
def test_flat_path_meets_boundary_conditions_eq_6_9_6_10():
    pi, pf, k = (-6.0, 4.0, 0.0), (2.0, -4.0, -np.pi / 4), 10.0
    path = cubic_path(pi, pf, k, [0.0, 1.0])
    assert np.allclose([path["x"][0], path["y"][0]], pi[:2])
    assert np.allclose([path["x"][1], path["y"][1]], pf[:2])
    assert np.allclose([path["x_d"][0], path["y_d"][0]], [k * np.cos(pi[2]), k * np.sin(pi[2])])
    assert np.allclose([path["x_d"][1], path["y_d"][1]], [k * np.cos(pf[2]), k * np.sin(pf[2])])


def test_flatness_test1_inputs_reproduce_the_path():
    """§6.1.1 Test 1: T = 0.02 s, n_step = 10000, k = 10: the unicycle follows the S-curve."""
    pi, pf, T, n = (-6.0, 4.0, 0.0), (2.0, -4.0, -np.pi / 4), 0.02, 10000
    s = (np.arange(n) + 0.5) / n  # midpoint inputs
    v, w = flat_inputs(cubic_path(pi, pf, 10.0, s), T)
    pose = np.array(pi)
    for k in range(n):
        pose = step_rk4(pose, v[k], w[k], T / n)
    assert np.allclose(pose[:2], pf[:2], atol=1e-3)
    assert abs(np.angle(np.exp(1j * (pose[2] - pf[2])))) < 1e-3
    assert v.max() > 100.0  # huge inputs, the thesis's conclusion


def test_flatness_with_aligned_ds_starts_at_ds_speed():
    states, inputs = plan_flat([0, 0, 0], [0.5, 0.0], 0.05, 10)
    assert inputs[0, 0] == pytest.approx(0.5) and inputs[0, 1] == pytest.approx(0.0)
    assert np.allclose(states[-1, :2], [0.25, 0.0])


# ----------------------------------------------------------------------------- stabilized feedback
def test_stabilized_feedback_test1_reaches_goal_in_40_to_50_s():
    """§6.2.1 Test 1: [0, −5, 0] → [0, 5, −π/2], k = (0.1, 0.3, 1.5), reached in 40–50 s."""
    log = simulate_to_pose(duration_s=150.0)
    dist = np.hypot(log["error"][:, 0], log["error"][:, 1])
    reached = log["t_s"][np.argmax(dist < 0.2)]
    assert dist.min() < 0.2 and 35.0 <= reached <= 50.0
    assert dist[-1] < 0.01 and abs(log["error"][-1, 2]) < 0.05
    assert np.abs(log["v"]).max() <= LIM.v_max_mps and np.abs(log["omega"]).max() <= 3.0


def test_gamma_bounding_removes_the_test2_oscillation():
    """§6.2.1 Test 2, ξ_f¹ = [0, 4, 0]: straight ahead; unbounded γ → 2π and oscillation."""
    good = simulate_to_pose(start=(-6, 4, 0), goal=(0, 4, 0), duration_s=60.0)
    assert np.abs(good["error"][:, 1]).max() < 1e-6 and np.abs(good["omega"]).max() < 1e-6
    assert np.hypot(*good["error"][-1, :2]) < 0.05
    assert stabilized_feedback_law((-6, 4, 0), (0, 4, 0), (0.1, 0.3, 1.5))[1] == 0.0


def test_grid_search_runs_cell_subsets_with_thesis_costs():
    cells = grid_cells()
    assert len(cells) == 512 and cells[0][1:] == (0.1, 0.1, 0.1)
    assert GRID_VALUES[1] == pytest.approx(4.37, abs=0.01)
    rows = grid_search(cells=[0, 511])
    assert [r["index"] for r in rows] == [0, 511]
    low, high = rows
    # thesis Fig. 6.16: small distance cost ⇔ large derivative cost
    assert high["distance_cost"] < low["distance_cost"]
    assert high["derivative_cost"] > low["derivative_cost"]
    explicit = grid_search(cells=[(0.1, 0.1, 0.1)])
    assert explicit[0]["distance_cost"] == pytest.approx(low["distance_cost"])


# ----------------------------------------------------------------------------- references
def test_heading_methods():
    pose = (0.0, 0.0, 3.0)
    assert heading_reference("velocity", pose, [0, 1], [1, 0], [5, 0], 20, 0.5, True) == \
        pytest.approx(np.pi / 2)
    assert heading_reference("target", pose, [0, 1], [1, 0], [5, 0], 20, 0.5, True) == \
        pytest.approx(0.0)
    assert heading_reference("velocity", pose, [0, 0], [1, 0], [5, 0], 20, 0.5, True) == 3.0


def test_sigmoid_blend_eq_6_51_limits():
    far = sigmoid_heading(0.5, 0.0, [0, 0], [5, 0], s=20, n=0.5)
    near = sigmoid_heading(0.5, 0.0, [4.9, 0], [5, 0], s=20, n=0.5)
    half = sigmoid_heading(0.5, 0.0, [4.5, 0], [5, 0], s=20, n=0.5)
    assert far == pytest.approx(0.5) and near == pytest.approx(0.0, abs=1e-3)
    assert half == pytest.approx(0.25)
    # the DS points backwards w.r.t. the target: drive backwards instead of spinning
    assert abs(sigmoid_heading(np.pi, 0.0, [0, 0], [5, 0])) < 1e-9


def test_unwrap_and_reference_ramp():
    assert unwrap_near(-3.1, 3.1) == pytest.approx(2 * np.pi - 3.1)
    ref = reference_positions([1, 2, 0], [0.5, 0], 0.05, 3, "ramp")
    assert np.allclose(ref[:, 0], [1.025, 1.05, 1.075])
    assert np.allclose(reference_positions([1, 2, 0], [0.5, 0], 0.05, 3, "next_pose")[:, 0], 1.025)


def test_implied_direction_follows_the_heading_reference():
    assert implied_direction([0.3, 0.0], 0.0) == 1
    assert implied_direction([-0.3, 0.0], 0.0) == -1
    assert implied_direction([0.0, 0.3], 0.0) == 0  # perpendicular: within the margin
    assert implied_direction([0.0, 0.0], 0.0) == 0


def test_travel_direction_starts_forwards_on_a_cold_start_only():
    """Without a warm start a DS implying forward travel imposes forward, unless the robot faces
    more than 3π/4 away from θ_ref (it may start backwards); with a warm start, or with a DS
    implying backwards, the nMPC is free."""
    rest = DirectionState()
    assert travel_direction(1, 0.0, 1.7, 0.0, True, rest, 0.05)[0] == 1
    assert travel_direction(1, 0.0, 2.8, 0.0, True, rest, 0.05)[0] == 0
    assert travel_direction(1, 0.0, 1.7, 0.0, False, rest, 0.05)[0] == 0
    assert travel_direction(-1, 0.0, 0.3, 0.0, True, rest, 0.05)[0] == 0


def test_travel_direction_turns_round_after_reversing_facing_away():
    """Reversing facing > 3π/4 away from θ_ref is left alone for ``reversing_s``, then the robot
    turns round, held until it faces within π/2 of θ_ref; a DS implying backwards ends it."""
    state, dt = DirectionState(), 0.05
    for _ in range(59):  # 2.95 s of reversing facing π away
        direction, state = travel_direction(1, 0.0, np.pi, -0.4, False, state, dt, reversing_s=3.0)
        assert direction == 0 and not state.turning_round
    direction, state = travel_direction(1, 0.0, np.pi, -0.4, False, state, dt, reversing_s=3.0)
    assert direction == 1 and state.turning_round
    # held while turning, at any speed, until facing within π/2
    direction, state = travel_direction(1, 0.0, 1.8, 0.0, False, state, dt)
    assert direction == 1 and state.turning_round
    direction, state = travel_direction(1, 0.0, 1.2, 0.1, False, state, dt)
    assert direction == 0 and not state.turning_round
    # an interrupted reversal starts the count again
    state = DirectionState(reversed_s=2.5)
    assert travel_direction(1, 0.0, np.pi, 0.2, False, state, dt)[1].reversed_s == 0.0
    # a reversal the DS implies (pushed out backwards) is never interrupted
    state = DirectionState(turning_round=True)
    assert travel_direction(-1, 0.0, np.pi, -0.4, False, state, dt) == (0, DirectionState())


# ----------------------------------------------------------------------------- bounded MPC
def test_feedback_linearisation_moves_point_p_with_v_p():
    pose, eps, vp = np.array([0.3, -0.1, 0.8]), 0.2, np.array([0.2, -0.4])
    v, w = feedback_linearisation(pose[2], vp, eps)
    h = 1e-6
    p1 = point_p(step_rk4(pose, v, w, h), eps)
    assert np.allclose((p1 - point_p(pose, eps)) / h, vp, atol=1e-5)


@pytest.mark.parametrize("eps,horizon", [(0.2, 20), (0.1, 10), (0.05, 10)])
def test_bounded_qp_respects_bounds_and_converges(eps, horizon):
    cfg = ControlConfig(controller="bounded_mpc", horizon=horizon, deadline_ms=1e4)
    qp = BoundedMpcQP(horizon, 0.05, cfg)
    ref = feedback_linearisation(0.0, [0.3, 0.5], eps)  # ω_ref beyond the limit for small ε
    ok, _, U, X, _ = qp.solve([0.0, 0.0], ref)
    assert ok
    assert np.all(np.abs(U[:, 0]) <= LIM.accel_max_mps2 + 1e-4)
    assert np.all(np.abs(U[:, 1]) <= LIM.ang_accel_max_radps2 + 1e-4)
    assert np.all(np.abs(X[:, 1]) <= LIM.omega_max_radps + 1e-4)
    assert 0.0 < X[1, 0] < X[-1, 0] <= ref[0] + 1e-3  # speeds up towards the reference
    assert np.all(np.diff(X[:, 1]) > -1e-6) and X[-1, 1] > 0.5


# ----------------------------------------------------------------------------- nMPC
@pytest.fixture(scope="module")
def problems():
    return {
        "fatrop": NmpcProblem("velocity", 10, 0.05, solver="fatrop"),
        "ipopt": NmpcProblem("velocity", 10, 0.05, solver="ipopt"),
    }


def _weights(name="thesis"):
    g = GAIN_SETS[name]
    return [g.q_theta ** 2, g.q_vx ** 2, g.q_vy ** 2, g.r_v ** 2, g.r_omega ** 2]


def test_fatrop_and_ipopt_agree(problems):
    s0 = [0.0, 0.0, 0.2, 0.3, 0.0]
    a = problems["fatrop"].solve(s0, 0.6, [0.4, 0.3], _weights())
    b = problems["ipopt"].solve(s0, 0.6, [0.4, 0.3], _weights())
    assert a["success"] and b["success"]
    assert np.allclose(a["inputs"], b["inputs"], atol=1e-4)


def test_nmpc_solution_respects_rate_and_speed_limits(problems):
    p = problems["fatrop"]
    res = p.solve([0, 0, 0, 0.0, 0.0], np.pi / 2, [0.0, 1.5], _weights("tuned"))
    u = np.vstack([[0.0, 0.0], res["inputs"]])
    assert res["success"]
    assert np.all(np.abs(np.diff(u[:, 0])) <= LIM.accel_max_mps2 * 0.05 + 1e-6)
    assert np.all(np.abs(np.diff(u[:, 1])) <= LIM.ang_accel_max_radps2 * 0.05 + 1e-6)
    assert np.all(np.abs(u[:, 1]) <= LIM.omega_max_radps + 1e-6)


def test_warm_start_shifts_every_stage(problems):
    p = problems["fatrop"]
    s0 = np.array([0.0, 0.0, 0.0, 0.2, 0.1])
    res = p.solve(s0, 0.3, [0.5, 0.1], _weights())
    states, accels = p.unpack(res["w"])
    s1 = states[1].copy()
    g_states, g_accels = p.unpack(p.shift(res["w"], s1))
    assert np.allclose(g_states[:-1], states[1:]) and np.allclose(g_states[-1], states[-1])
    assert np.allclose(g_accels[:-1], accels[1:]) and np.allclose(g_accels[-1], accels[-1])
    assert isinstance(p.solver, ca.Function)


def test_optional_jerk_limits_eq_6_39_hold_in_closed_loop():
    from pipeline.control import NmpcVelocityConfig, make_controller
    from pipeline.control.closed_loop import moving_attractor_ds, run_closed_loop

    cfg = ControlConfig(horizon=10, deadline_ms=1e4,
                        nmpc_velocity=NmpcVelocityConfig(jerk_limits=True, jerk_scope="applied"))
    log = run_closed_loop(make_controller(cfg), moving_attractor_ds(), duration_s=5.0)
    assert np.all(log["status"] == "ok")
    u = np.stack([log["v"], log["omega"]], axis=1)
    second_diff = np.abs(np.diff(u, n=2, axis=0)) / 0.05 ** 2
    assert np.all(second_diff <= np.array([LIM.jerk_max_mps3, LIM.ang_jerk_max_radps3]) + 1e-3)


def test_nmpc_as_named_casadi_function(problems):
    p = problems["fatrop"]
    fn = p.as_function()
    assert fn.name_in() == ["state0", "theta_ref", "ref", "weights", "guess"]
    assert fn.name_out() == ["inputs", "states", "accels"]
    s0 = np.array([0.0, 0.0, 0.2, 0.3, 0.0])
    out = fn(state0=s0, theta_ref=0.6, ref=[0.4, 0.3], weights=_weights(),
             guess=p.initial_guess(s0))
    ref = p.solve(s0, 0.6, [0.4, 0.3], _weights())
    assert np.allclose(np.asarray(out["inputs"]).T, ref["inputs"], atol=1e-6)


def test_jerk_scope_plan_limits_the_plan_but_not_the_first_step_eq_6_58():
    """Eq. 6.58 has U_1 − 2U_0 + U_prev: no command before U_prev, so a_0 is free of the previous
    acceleration while every later second difference of the plan is jerk-limited."""
    from pipeline.control.nmpc_problem import NmpcProblem

    lim = RobotLimits()
    s0 = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # at rest, previous acceleration 0
    out = {}
    for scope in ("applied", "plan"):
        p = NmpcProblem("velocity", 10, 0.05, jerk_limits=True, jerk_scope=scope)
        res = p.solve(s0, 0.0, [0.5, 0.0], _weights())
        assert res["success"]
        a = res["accels"]
        assert np.all(np.abs(np.diff(a, axis=0)) <= 0.05 * np.array(
            [lim.jerk_max_mps3, lim.ang_jerk_max_radps3]) + 1e-6)
        out[scope] = a[0, 0]
    assert abs(out["applied"]) <= 0.05 * lim.jerk_max_mps3 + 1e-6
    assert out["plan"] > 10 * 0.05 * lim.jerk_max_mps3  # the first step accelerates freely
