"""The thesis stack as a policy: the DS planner's modulated velocity (ch. 5) tracked by the
configured low-level controller (ch. 6, ``pipeline.control.controller``; nMPC by default)."""

from __future__ import annotations

from pipeline.control.config import ControlConfig
from pipeline.control.factory import make_controller
from pipeline.planning.config import PlannerConfig
from pipeline.policy.common import ControllerPolicy
from pipeline.policy.config import PoliciesConfig

__all__ = ["DsMpcPolicy"]


class DsMpcPolicy(ControllerPolicy):
    """The planner's output unchanged → ``make_controller(pipeline.control)``."""

    def __init__(
        self, policies: PoliciesConfig, planning: PlannerConfig, control: ControlConfig
    ) -> None:
        self.controller = make_controller(control)
