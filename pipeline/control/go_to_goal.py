"""A simple proportional unicycle controller that tracks a desired planar velocity (no MPC).

Used as the testbed's baseline controller and by the foundation demo: heading error
e = atan2(ξ̇_y, ξ̇_x) − θ, ω = k_ω·e, v = ‖ξ̇‖·max(cos e, 0), both clipped to Table 6.1 and
rate-limited at the acceleration limits (so the command is always feasible).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Tuple

import numpy as np

from pipeline.types import Command, CommandStatus, PlannerOutput, RobotState, wrap_angle

if TYPE_CHECKING:  # ControlConfig holds this controller's config
    from pipeline.control.config import ControlConfig

__all__ = ["GoToGoalConfig", "GoToGoalController", "track_velocity"]


def track_velocity(xi_dot, theta_rad: float, k_omega: float) -> Tuple[float, float]:
    """The proportional tracking law: e = atan2(ξ̇_y, ξ̇_x) − θ, ω = k_ω·e, v = ‖ξ̇‖·max(cos e, 0)
    (unclipped; (0, 0) for a desired speed below 1e-6 m/s)."""
    xd = np.asarray(xi_dot, dtype=float)
    speed = float(np.hypot(*xd))
    if speed < 1e-6:
        return 0.0, 0.0
    err = float(wrap_angle(np.arctan2(xd[1], xd[0]) - theta_rad))
    return speed * max(np.cos(err), 0.0), k_omega * err


@dataclass(frozen=True)
class GoToGoalConfig:
    """Gain of the heading error; the period and the limits are the control config's
    (``ControlConfig.dt_s`` / ``limits``: the robot's)."""

    k_omega: float = field(
        default=2.0,
        metadata={"doc": "heading-error gain, ω = k_ω e (1/s)", "range": "(0, 100]"},
    )


class GoToGoalController:
    """Proportional heading controller over the planner's desired velocity."""

    def __init__(self, config: ControlConfig) -> None:
        self.config = config
        self.k_omega = config.go_to_goal.k_omega
        self._prev = (0.0, 0.0)

    def reset(self) -> None:
        self._prev = (0.0, 0.0)

    def step(self, state: RobotState, plan: PlannerOutput, t_s: float) -> Command:
        del t_s
        cfg, lim = self.config, self.config.limits
        xd = np.asarray(plan.xi_dot, dtype=float)
        pose = np.asarray(state.pose, dtype=float)
        if not (np.all(np.isfinite(xd)) and np.all(np.isfinite(pose))):
            return Command.brake(*self._prev, dt_s=cfg.dt_s, limits=lim, message="non-finite input")
        v_ref, w_ref = lim.clip(*track_velocity(xd, float(pose[2]), self.k_omega))
        dv, dw = lim.accel_max_mps2 * cfg.dt_s, lim.ang_accel_max_radps2 * cfg.dt_s
        v = self._prev[0] + float(np.clip(v_ref - self._prev[0], -dv, dv))
        w = self._prev[1] + float(np.clip(w_ref - self._prev[1], -dw, dw))
        self._prev = (v, w)
        return Command(v_mps=v, omega_radps=w, status=CommandStatus.OK)
