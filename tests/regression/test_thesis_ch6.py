"""Thesis ch. 6 behaviours: §6.4.1's limits tests in closed loop (MuJoCo) and the ideal-unicycle
tests of §6.1.1 and §6.2.1 as `python -m experiments.thesis_checks` measures them for
docs/thesis.md.  Deterministic scenarios (ground-truth obstacles, no noise): one seed each."""

import tomllib

import numpy as np

from experiments.config import list_scenarios, parse_scenario
from experiments.runner import run_episode
from experiments.thesis_checks import CHECKS, main


def _metrics(name, tmp_path):
    data = tomllib.loads(list_scenarios()[name].read_text())
    data.setdefault("pipeline", {})["deadline_ms"] = 1.0e4  # no load-dependent fallbacks
    return run_episode(parse_scenario(data, name), seed=0, out_dir=tmp_path / name,
                       rerun=False).metrics


def test_position_nmpc_with_speed_limits_only_reaches_the_goal_with_unbounded_accelerations(tmp_path):
    """§6.4.1 Test 1 (``robot.rate_limit = false``; measured: goal at 13.6 s, peak accelerations
    3.0 m/s² and 6.9 rad/s², beyond Table 6.1's 1.5 and 3.5)."""
    m = _metrics("thesis_ch6_limits_test1", tmp_path)
    assert m["goal"]["reached"] and m["collisions"] == 0, m["goal"]
    assert m["motion"]["max_accel"] > 1.5 + 0.2 or m["motion"]["max_ang_accel"] > 3.5 + 0.5, m["motion"]


def test_position_nmpc_with_acceleration_limits_reaches_the_goal(tmp_path):
    """§6.4.1 Test 2 with our "ramp" reference (measured: goal at 14.5 s, 0 collisions)."""
    m = _metrics("thesis_ch6_limits_test2", tmp_path)
    assert m["goal"]["reached"] and m["goal"]["time_to_goal_s"] < 20.0, m["goal"]
    assert m["collisions"] == 0
    assert m["motion"]["max_accel"] <= 1.5 + 1e-6


def test_position_nmpc_with_jerk_limits_does_not_reach_the_goal(tmp_path):
    """§6.4.1 Test 3: the jerk limits make the position nMPC unusable (measured: goal not
    reached in 25 s, distance cost 5666 against 1487 without them)."""
    m = _metrics("thesis_ch6_limits_test3", tmp_path)
    assert not m["goal"]["reached"]
    assert m["motion"]["distance_cost"] > 2.5 * 1487.0


def test_position_nmpc_with_plan_scope_jerk_limits_reaches_the_goal(tmp_path):
    """Eq. 6.39 literally (``jerk_scope = "plan"``: the jerk of the plan, not of the applied
    commands) does not stop the robot (measured: goal at 18.0 s, distance cost 1844): a
    difference from the thesis, which found Test 3 unusable."""
    data = tomllib.loads(list_scenarios()["thesis_ch6_limits_test3"].read_text())
    data["pipeline"]["control"]["nmpc_position"]["jerk_scope"] = "plan"
    data["pipeline"]["deadline_ms"] = 1.0e4
    m = run_episode(parse_scenario(data, "plan"), seed=0, out_dir=tmp_path, rerun=False).metrics
    assert m["goal"]["reached"] and m["collisions"] == 0, m["goal"]


def test_flatness_with_the_thesis_k_diverges_and_our_default_reaches():
    """§6.1.1 Test 3 fed by the DS: k = 10 (thesis) vs k = distance to the next pose (ours)."""
    thesis = CHECKS["6.1.1_test3_flatness_ds_n10_k10"]()
    ours = CHECKS["6.1.1_test3_flatness_ds_n10"]()
    assert thesis["final_error_m"] > 10.0 and ours["final_error_m"] < 0.05, (thesis, ours)


def test_stabilized_feedback_one_step_lookahead_barely_moves():
    """§6.2.1 Test 3: with the thesis's one-step goal the new k take minutes (old k: never in
    600 s); the 1 s lookahead we use by default takes seconds."""
    r = CHECKS["6.2.1_test3_sf_ds"]()
    assert np.isnan(r["old_k.time_to_0.2m_s"])
    assert r["new_k.time_to_0.2m_s"] > 100.0
    assert r["new_k_lookahead_1s.time_to_0.2m_s"] < 20.0


def test_stabilized_feedback_test4_trade_off_between_distance_and_derivative_costs():
    """§6.2.1 Test 4: small K cover too little in 25 s, large K have huge accelerations."""
    r = CHECKS["6.2.1_test4_sf_ellipses"]()
    small, large = "K_1.5_1.8_2.5", "K_15_18_2.5"
    assert r[f"{small}.final_distance_m"] > 5.0 and r[f"{large}.final_distance_m"] < 2.0
    assert r[f"{large}.derivative_cost"] > 5.0 * r[f"{small}.derivative_cost"]


def test_thesis_checks_prints_one_line_per_number(capsys):
    assert main(["6.2.1_test1"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [ln.split()[1] for ln in lines] == ["time_to_0.2m_s", "final_error_m", "max_v_mps"]
    assert 35.0 <= float(lines[0].split()[2]) <= 50.0  # the thesis's 40-50 s
