"""The thesis stack as a policy: the DS planner's modulated velocity (ch. 5) tracked by the
configured low-level controller (ch. 6, ``pipeline.control.controller``; nMPC by default)."""

from __future__ import annotations

from typing import Optional

from pipeline.control.config import ControlConfig
from pipeline.control.factory import make_controller
from pipeline.planning.config import PlannerConfig
from pipeline.policy.config import PoliciesConfig
from pipeline.types import Command, Obstacles, PlannerOutput, RobotState, Target

__all__ = ["DsMpcPolicy"]


class DsMpcPolicy:
    """The planner's output unchanged → ``make_controller(pipeline.control)``."""

    def __init__(
        self, policies: PoliciesConfig, planning: PlannerConfig, control: ControlConfig
    ) -> None:
        self.controller = make_controller(control)

    def reset(self) -> None:
        self.controller.reset()

    def plan(
        self,
        state: RobotState,
        plan: PlannerOutput,
        obstacles: Optional[Obstacles],
        target: Optional[Target],
        t_s: float,
    ) -> PlannerOutput:
        return plan

    def control(
        self,
        state: RobotState,
        plan: PlannerOutput,
        obstacles: Optional[Obstacles],
        target: Optional[Target],
        t_s: float,
    ) -> Command:
        return self.controller.step(state, plan, t_s)
