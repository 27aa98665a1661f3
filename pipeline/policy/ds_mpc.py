"""The thesis stack as a policy: the DS planner's modulated velocity (ch. 5) tracked by the
configured low-level controller (ch. 6, ``pipeline.control.controller``; nMPC by default), with
the optional footprint speed governor (ours, :mod:`pipeline.policy.governor`)."""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

from pipeline.control.config import ControlConfig
from pipeline.control.factory import make_controller
from pipeline.control.guard import GuardedController
from pipeline.planning.config import PlannerConfig
from pipeline.policy.common import Capsules, ControllerPolicy, capsules
from pipeline.policy.config import PoliciesConfig
from pipeline.policy.governor import footprint_speed_scale
from pipeline.types import QOLO_FOOTPRINT, Command, Obstacles, PlannerOutput, RobotState, Target

__all__ = ["DsMpcPolicy"]


class DsMpcPolicy(ControllerPolicy):
    """The planner's output → ``make_controller(pipeline.control)``, its command optionally through
    the footprint speed governor (``pipeline.policies.ds_mpc.speed_governor``)."""

    def __init__(
        self, policies: PoliciesConfig, planning: PlannerConfig, control: ControlConfig
    ) -> None:
        self.config = policies.ds_mpc
        self.planning = planning
        self.controller = make_controller(control)
        self._caps: Optional[Capsules] = None
        self.last_speed_scale = 1.0
        if self.config.speed_governor:
            if not isinstance(self.controller, GuardedController):
                raise ValueError(
                    f"speed_governor: needs a guarded controller, got {control.controller}"
                )
            self.controller.command_filter = self._govern

    def control(
        self,
        state: RobotState,
        plan: PlannerOutput,
        obstacles: Optional[Obstacles],
        target: Optional[Target],
        t_s: float,
    ) -> Command:
        if self.config.speed_governor:
            self._caps = capsules(obstacles, target, self.planning)
        return self.controller.step(state, plan, t_s)

    def _govern(self, state: RobotState, v_mps: float, omega_radps: float) -> Tuple[float, float]:
        caps = self._caps
        if caps is None or len(caps) == 0:
            self.last_speed_scale = 1.0
            return v_mps, omega_radps
        # the capsules carry the planner's enlargement (Eq. 8.4: r_robot + ε_safe); the governor
        # measures from the real footprint, so it takes the obstacle's own radius
        own = np.maximum(
            caps.radius - self.planning.robot_radius_m - self.planning.safety_margin_m, 0.0
        )
        s, _ = footprint_speed_scale(
            np.asarray(state.pose, float),
            v_mps,
            omega_radps,
            caps,
            own,
            QOLO_FOOTPRINT,
            self.config.closing_rate_per_s,
        )
        self.last_speed_scale = s
        return s * v_mps, s * omega_radps
