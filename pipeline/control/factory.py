"""``make_controller``: the one entry point the stack uses to build its low-level controller."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from pipeline.control.config import ControlConfig
from pipeline.types import Command, PlannerOutput, RobotState

__all__ = ["Controller", "make_controller"]


@runtime_checkable
class Controller(Protocol):
    """A low-level controller: PlannerOutput + state estimate → bounded, finite Command."""

    def reset(self) -> None: ...

    def step(self, state: RobotState, plan: PlannerOutput, t_s: float) -> Command: ...


def make_controller(config: ControlConfig = ControlConfig()) -> Controller:
    """Build the controller named by ``config.controller`` (solvers are built here, once).

    Each controller's module is imported here, not at the top: CasADi (the NMPCs) and
    osqp/scipy.sparse (``bounded_mpc``) take seconds to import, and loading a configuration must not.
    """
    kind = config.controller
    if kind == "nmpc_velocity":
        from pipeline.control.nmpc import NmpcVelocityController

        return NmpcVelocityController(config)
    if kind == "nmpc_position":
        from pipeline.control.nmpc import NmpcPositionController

        return NmpcPositionController(config)
    if kind == "bounded_mpc":
        from pipeline.control.bounded_mpc import BoundedMpcController

        return BoundedMpcController(config)
    if kind == "stabilized_feedback":
        from pipeline.control.stabilized_feedback import StabilizedFeedbackController

        return StabilizedFeedbackController(config)
    if kind == "flatness":
        from pipeline.control.flatness import FlatnessController

        return FlatnessController(config)
    if kind == "go_to_goal":
        from pipeline.control.go_to_goal import GoToGoalController

        return GoToGoalController(config)
    raise ValueError(f"unknown controller {kind!r}")
