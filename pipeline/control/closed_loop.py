"""Closed loop of a controller, a DS (any position → ξ̇ callable) and the ideal unicycle.

Used by the figures, the benchmark cases and tests; returns a log of arrays (the format
:func:`experiments.tooling.control_figures.plot_control_run` reads).
"""

from __future__ import annotations

from typing import Callable, Dict, Optional, Sequence

import numpy as np

from pipeline.control.unicycle import UnicycleSim
from pipeline.types import PlannerOutput, RobotState

__all__ = ["run_closed_loop", "moving_attractor_ds", "straight_target_ds"]

DsFn = Callable[[np.ndarray, float], PlannerOutput]


def moving_attractor_ds(
    centre=(0.0, 0.0),
    radius_m: float = 3.0,
    omega_radps: float = 0.12,
    gain: float = 1.0,
    max_speed_mps: float = 0.8,
) -> DsFn:
    """A deterministic moving-reference DS: linear DS (Eq. 5.25) towards an attractor on a circle
    with its feed-forward velocity (Eq. 5.29), saturated; obstacle-free stand-in for the planner."""
    c = np.asarray(centre, dtype=float)

    def ds(position: np.ndarray, t_s: float) -> PlannerOutput:
        ang = omega_radps * t_s
        att = c + radius_m * np.array([np.cos(ang), np.sin(ang)])
        att_v = radius_m * omega_radps * np.array([-np.sin(ang), np.cos(ang)])
        v = -gain * (np.asarray(position, float)[:2] - att) + att_v
        n = float(np.hypot(*v))
        if n > max_speed_mps:
            v *= max_speed_mps / n
        return PlannerOutput(xi_dot=v, attractor=att, attractor_velocity=att_v)

    return ds


def straight_target_ds(
    attractor0=(-0.45, 0.5),
    velocity=(0.3, 0.0),
    gain: float = 1.0,
    max_speed_mps: float = 0.5,
) -> DsFn:
    """A target walking a straight line at constant velocity (§6.5.1: 0.3 m/s along +x): linear
    DS (Eq. 5.25) towards the attractor plus its feed-forward velocity (Eq. 5.29), saturated.

    From the §6.5.1 start [0, −0.5, 0] the default attractor makes the first DS velocity point
    ≈99° from the robot's heading, slightly behind it, as the planner's does in that scenario."""
    a0 = np.asarray(attractor0, dtype=float)
    va = np.asarray(velocity, dtype=float)

    def ds(position: np.ndarray, t_s: float) -> PlannerOutput:
        att = a0 + va * t_s
        v = -gain * (np.asarray(position, float)[:2] - att) + va
        n = float(np.hypot(*v))
        if n > max_speed_mps:
            v *= max_speed_mps / n
        return PlannerOutput(xi_dot=v, attractor=att, attractor_velocity=va)

    return ds


def run_closed_loop(
    controller,
    ds: DsFn,
    start: Sequence[float] = (0.0, -0.5, 0.0),
    duration_s: float = 25.0,
    dt_s: float = 0.05,
    rng: Optional[np.random.Generator] = None,
    input_noise_fraction: float = 0.0,
    state_noise_sigma: Optional[Sequence[float]] = None,
    integrator: str = "rk4",
) -> Dict[str, np.ndarray]:
    """Run ``controller`` (has ``reset``/``step``) in closed loop for ``duration_s``.

    ``ds(position, t_s) -> PlannerOutput`` is evaluated at the *measured* pose.  Log keys: t_s,
    pose (true), measured_pose, xi_dot, v, omega, solve_ms, status (str), and v_ref / omega_ref
    when the controller exposes ``last_reference`` (the bounded MPC's feedback-linearised input).
    """
    sim = UnicycleSim(
        pose=start,
        dt_s=dt_s,
        integrator=integrator,
        rng=rng,
        input_noise_fraction=input_noise_fraction,
        state_noise_sigma=state_noise_sigma,
    )
    controller.reset()
    n = int(round(duration_s / dt_s))
    log: Dict[str, list] = {
        k: []
        for k in (
            "t_s",
            "pose",
            "measured_pose",
            "xi_dot",
            "v",
            "omega",
            "solve_ms",
            "status",
            "v_ref",
            "omega_ref",
            "attractor",
        )
    }
    for i in range(n):
        t = i * dt_s
        meas = sim.measured_pose()
        plan = ds(meas[:2], t)
        cmd = controller.step(RobotState(t, meas, sim.twist), plan, t)
        log["t_s"].append(t)
        log["pose"].append(sim.pose.copy())
        log["measured_pose"].append(meas)
        log["xi_dot"].append(np.asarray(plan.xi_dot))
        log["attractor"].append(np.asarray(plan.attractor))
        log["v"].append(cmd.v_mps)
        log["omega"].append(cmd.omega_radps)
        log["solve_ms"].append(cmd.solve_ms)
        log["status"].append(cmd.status.value)
        ref = getattr(controller, "last_reference", None)
        if ref is not None:
            log["v_ref"].append(float(ref[0]))
            log["omega_ref"].append(float(ref[1]))
        sim.apply(cmd.v_mps, cmd.omega_radps)
    out = {k: np.asarray(v) for k, v in log.items() if len(v) > 0}
    out["dt_s"] = np.asarray(dt_s)
    return out
