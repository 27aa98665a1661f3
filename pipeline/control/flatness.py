"""Differential flatness of the unicycle (thesis §6.1, Eq. 6.1–6.13).

Cubic Cartesian path between ξ_i and ξ_f with s ∈ [0, 1] (Eq. 6.7–6.8):

    x(s) = s³x_f − (s−1)³x_i + α_x s²(s−1) + β_x s(s−1)²      (same for y)
    α_x = k cos θ_f − 3x_f,  β_x = k cos θ_i + 3x_i             (Eq. 6.11–6.12, k_i = k_f = k > 0)

geometric inputs ṽ = √(x'² + y'²) (6.5), ω̃ = (y''x' − x''y')/(x'² + y'²) (6.6) and, with the
linear timing law s = t/T, v = ṽ/T, ω = ω̃/T (Eq. 6.13).

Fed by the DS (§6.1.1 Test 3) the goal is the DS integrated over T = n_step·dt from the current
pose, heading atan2(ξ̇); the plan is sampled at n_step points and its first input applied.
"""

from __future__ import annotations

from typing import Dict

import numpy as np

from pipeline.control.guard import GuardedController, RawSolution
from pipeline.control.references import heading_from_velocity

__all__ = ["cubic_path", "flat_inputs", "plan_flat", "FlatnessController"]


def cubic_path(pose_i, pose_f, k: float, s) -> Dict[str, np.ndarray]:
    """x, y and their first/second derivatives w.r.t. s (Eq. 6.7–6.12)."""
    xi, yi, thi = (float(c) for c in pose_i)
    xf, yf, thf = (float(c) for c in pose_f)
    s = np.asarray(s, dtype=float)
    out = {}
    for name, qi, qf, ci, cf in (
        ("x", xi, xf, np.cos(thi), np.cos(thf)),
        ("y", yi, yf, np.sin(thi), np.sin(thf)),
    ):
        a = k * cf - 3.0 * qf
        b = k * ci + 3.0 * qi
        out[name] = s**3 * qf - (s - 1) ** 3 * qi + a * s**2 * (s - 1) + b * s * (s - 1) ** 2
        out[name + "_d"] = (
            3 * s**2 * qf
            - 3 * (s - 1) ** 2 * qi
            + a * (3 * s**2 - 2 * s)
            + b * (3 * s**2 - 4 * s + 1)
        )
        out[name + "_dd"] = 6 * s * qf - 6 * (s - 1) * qi + a * (6 * s - 2) + b * (6 * s - 4)
    out["theta"] = np.arctan2(out["y_d"], out["x_d"])  # Eq. 6.4, k = 0 (forward)
    return out


def flat_inputs(path: Dict[str, np.ndarray], duration_s: float):
    """(v, ω) arrays of Eq. 6.5, 6.6 and 6.13 along a path from :func:`cubic_path`."""
    xd, yd, xdd, ydd = path["x_d"], path["y_d"], path["x_dd"], path["y_dd"]
    sq = xd**2 + yd**2
    v_geo = np.sqrt(sq)
    with np.errstate(divide="ignore", invalid="ignore"):
        w_geo = np.where(sq > 1e-12, (ydd * xd - xdd * yd) / sq, 0.0)
    return v_geo / duration_s, w_geo / duration_s


def plan_flat(pose, xi_dot, dt_s: float, n_step: int, k: float = 0.0):
    """Plan over T = n_step·dt towards ξ + T·ξ̇ (heading atan2 ξ̇); returns states, inputs."""
    pose = np.asarray(pose, dtype=float)
    xi_dot = np.asarray(xi_dot, dtype=float)
    T = n_step * dt_s
    goal_xy = pose[:2] + T * xi_dot
    goal = np.array([goal_xy[0], goal_xy[1], heading_from_velocity(xi_dot, pose[2])])
    dist = float(np.hypot(*(goal_xy - pose[:2])))
    kk = k if k > 0.0 else dist
    if kk < 1e-9:
        states = np.repeat(pose[None, :], n_step + 1, axis=0)
        return states, np.zeros((n_step, 2))
    s = np.linspace(0.0, 1.0, n_step + 1)
    path = cubic_path(pose, goal, kk, s)
    v, w = flat_inputs(path, T)
    states = np.stack([path["x"], path["y"], np.unwrap(path["theta"])], axis=1)
    return states, np.stack([v[:-1], w[:-1]], axis=1)


class FlatnessController(GuardedController):
    """§6.1 controller; ``FlatnessConfig.n_step`` and ``k`` (0 = path-length k)."""

    name = "flatness"

    def _solve(self, state, plan, t_s, prev) -> RawSolution:
        c = self.config.flatness
        states, inputs = plan_flat(state.pose, plan.xi_dot, self.dt_s, c.n_step, c.k)
        return RawSolution(
            ok=True,
            v_mps=float(inputs[0, 0]),
            omega_radps=float(inputs[0, 1]),
            horizon_states=states,
            horizon_inputs=inputs,
        )
