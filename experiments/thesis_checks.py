"""The thesis's ch. 6 controller tests on the ideal unicycle (§6.1.1 Tests 1-3, §6.2.1 Tests 1-4),
measured: ``python -m experiments.thesis_checks`` prints one ``key value`` line per number that
``docs/thesis.md`` quotes.

The closed-loop (MuJoCo) tests of §6.4-6.6 and ch. 8 are scenarios (``qolo run``); these ones
need no simulator: the thesis ran them on the kinematic unicycle too.
"""

from __future__ import annotations

import sys
from typing import Callable, Dict, List, Tuple

import numpy as np

__all__ = ["CHECKS", "run_checks"]

FLAT_START = (-6.0, 4.0, 0.0)
FLAT_GOAL = (2.0, -4.0, -np.pi / 4)


def _flat_open_loop(duration_s: float, n_step: int, k: float = 10.0) -> Dict[str, float]:
    """§6.1.1 Tests 1-2 (Eq. 6.7-6.13): the flat inputs over ``n_step`` steps of T/n_step,
    applied to the unicycle (RK4); the peak inputs and the final position error."""
    from pipeline.control.flatness import cubic_path, flat_inputs
    from pipeline.control.unicycle import step_rk4

    s = (np.arange(n_step) + 0.5) / n_step
    v, w = flat_inputs(cubic_path(FLAT_START, FLAT_GOAL, k, s), duration_s)
    pose = np.array(FLAT_START, float)
    for i in range(n_step):
        pose = step_rk4(pose, v[i], w[i], duration_s / n_step)
    return {"max_v_mps": float(np.abs(v).max()), "max_omega_radps": float(np.abs(w).max()),
            "final_error_m": float(np.hypot(*(pose[:2] - np.asarray(FLAT_GOAL[:2]))))}


def _flat_with_ds(n_step: int, k: float = 0.0) -> Dict[str, float]:
    """§6.1.1 Test 3: the flatness controller fed by the obstacle-free DS from [−6, 4, 0] to
    [2, −4] (30 s), inputs within Table 6.1 (saturated by the controller's guard); ``k`` 0 is our
    default (k = the distance to the next pose), the thesis used k = 10."""
    from pipeline.control import ControlConfig, make_controller
    from pipeline.control.closed_loop import run_closed_loop
    from pipeline.control.config import FlatnessConfig
    from pipeline.control.stabilized_feedback import linear_ds
    from pipeline.types import PlannerOutput

    goal = np.asarray(FLAT_GOAL[:2])
    field = linear_ds(goal, 0.5)
    ctrl = make_controller(ControlConfig(controller="flatness", flatness=FlatnessConfig(n_step=n_step, k=k)))
    log = run_closed_loop(ctrl, lambda p, t: PlannerOutput(xi_dot=field(p), attractor=goal),
                          start=FLAT_START, duration_s=30.0)
    dv = np.abs(np.diff(log["v"])) / 0.05
    dw = np.abs(np.diff(log["omega"])) / 0.05
    return {"final_error_m": float(np.hypot(*(log["pose"][-1, :2] - goal))),
            "max_accel_mps2": float(dv.max()), "max_ang_accel_radps2": float(dw.max()),
            "omega_std_radps": float(np.std(log["omega"]))}


def _time_to(dist: np.ndarray, t: np.ndarray, tol: float) -> float:
    return float(t[int(np.argmax(dist < tol))]) if (dist < tol).any() else float("nan")


def _sf_test1() -> Dict[str, float]:
    """§6.2.1 Test 1: [0, −5, 0] → [0, 5, −π/2], k = (0.1, 0.3, 1.5), 150 s."""
    from pipeline.control.stabilized_feedback import simulate_to_pose

    log = simulate_to_pose(duration_s=150.0)
    dist = np.hypot(*log["error"][:, :2].T)
    return {"time_to_0.2m_s": _time_to(dist, log["t_s"], 0.2), "final_error_m": float(dist[-1]),
            "max_v_mps": float(np.abs(log["v"]).max())}


def _sf_test2() -> Dict[str, float]:
    """§6.2.1 Test 2: [−6, 4, 0] → ξ_f¹ = [0, 4, 0] with γ unbounded and bounded, → ξ_f² = [0, 4.1, 0]."""
    from pipeline.control.stabilized_feedback import simulate_to_pose

    out = {}
    for tag, goal, bound in (("f1_unbounded", (0, 4, 0), False), ("f1_bounded", (0, 4, 0), True),
                             ("f2_bounded", (0, 4.1, 0), True)):
        log = simulate_to_pose(start=(-6, 4, 0), goal=goal, duration_s=250.0, bound_gamma=bound)
        dist = np.hypot(*log["error"][:, :2].T)
        out[f"{tag}.max_abs_ey_m"] = float(np.abs(log["error"][:, 1]).max())
        sig = np.sign(log["omega"][np.abs(log["omega"]) > 1e-3])  # sign flips of ω (oscillation)
        out[f"{tag}.omega_sign_changes"] = int(np.count_nonzero(np.diff(sig) != 0))
        out[f"{tag}.time_to_0.2m_s"] = _time_to(dist, log["t_s"], 0.2)
    return out


def _sf_test3() -> Dict[str, float]:
    """§6.2.1 Test 3: DS-fed, no obstacles, [0, −0.5, 0] → [10, 0], old k = (0.1, 0.3, 1.5) and
    new k = (1.5, 1.8, 2.5), the thesis's one-step goal (lookahead dt) and our 1 s lookahead."""
    from pipeline.control.stabilized_feedback import GridScenario, run_ds_scenario

    out = {}
    for tag, k, look in (("old_k", (0.1, 0.3, 1.5), 0.05), ("new_k", (1.5, 1.8, 2.5), 0.05),
                         ("new_k_lookahead_1s", (1.5, 1.8, 2.5), 1.0)):
        sc = GridScenario(duration_s=600.0, lookahead_s=look)
        log = run_ds_scenario(k, sc)
        dist = np.hypot(*(log["pose"][:, :2] - np.asarray(sc.goal)).T)
        out[f"{tag}.time_to_0.2m_s"] = _time_to(dist, log["t_s"], 0.2)
        out[f"{tag}.mean_v_first_25s_mps"] = float(np.mean(log["v"][:500]))
    return out


def _sf_test4() -> Dict[str, float]:
    """§6.2.1 Test 4: modulated DS of the three ellipses, thesis noise, 25 s, K = (1.5, 1.8, 2.5)
    and (15, 18, 2.5): distance and derivative costs (Eq. 6.20-6.21), path covered."""
    from experiments.sweep import GainGridParams, gain_grid_cell

    out = {}
    for tag, k in (("K_1.5_1.8_2.5", (1.5, 1.8, 2.5)), ("K_15_18_2.5", (15.0, 18.0, 2.5))):
        row = gain_grid_cell(GainGridParams(k1=k[0], k2=k[1], k3=k[2]), seed=0)
        for key in ("distance_cost", "derivative_cost", "final_distance_m"):
            out[f"{tag}.{key}"] = row[key]
    return out


#: name → measurement; each returns {quantity: value}.
CHECKS: Dict[str, Callable[[], Dict[str, float]]] = {
    "6.1.1_test1_flatness_T0.02s": lambda: _flat_open_loop(0.02, 10000),
    "6.1.1_test2_flatness_T10s": lambda: _flat_open_loop(10.0, 200),
    "6.1.1_test3_flatness_ds_n1": lambda: _flat_with_ds(1),
    "6.1.1_test3_flatness_ds_n10": lambda: _flat_with_ds(10),
    "6.1.1_test3_flatness_ds_n100": lambda: _flat_with_ds(100),
    "6.1.1_test3_flatness_ds_n10_k10": lambda: _flat_with_ds(10, 10.0),
    "6.2.1_test1_sf_pose": _sf_test1,
    "6.2.1_test2_sf_gamma": _sf_test2,
    "6.2.1_test3_sf_ds": _sf_test3,
    "6.2.1_test4_sf_ellipses": _sf_test4,
}


def run_checks(names=None) -> List[Tuple[str, str, float]]:
    """(check, quantity, value) rows of the selected checks (all by default)."""
    rows = []
    for name, fn in CHECKS.items():
        if names and not any(n in name for n in names):
            continue
        for key, val in fn().items():
            rows.append((name, key, val))
    return rows


def main(argv=None) -> int:
    for name, key, val in run_checks(list(argv if argv is not None else sys.argv[1:])):
        sys.stdout.write(f"{name}  {key}  {val:.4g}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
