"""What drives the robot (``pipeline.policy``): the ``Policy`` protocol and the ``{name: PolicySpec}`` registry.

Every policy takes the same inputs — the perception's tracked obstacles (enlarged, with their
velocities), the target, and the DS planner's output (its attractor: the goal, the side attractor
of Alg. 4 or the moving local attractor of Alg. 5, moved out of obstacles as in §5.9) — and
produces the same :class:`~pipeline.types.Command` through a guarded controller
(:class:`~pipeline.control.guard.GuardedController`: Table 6.1 limits, fallbacks, faults), in two
stages the stack times as planning and control:

* ``ds_mpc`` (default): the thesis stack — the modulated DS (ch. 5) tracked by
  ``pipeline.control.controller`` (ch. 6);
* ``orca``: the robot as an ORCA agent (:mod:`.orca`), its velocity tracked by the unicycle
  controller;
* ``social_force``: the robot as a social-force agent (:mod:`.social_force`), likewise tracked;
* ``dwa``: a dynamic-window planner on the unicycle (:mod:`.dwa`).

The baselines head for the same attractor at the same cruising speed (``pipeline.planning``:
``gain``, ``max_speed_mps``); their parameters are ``pipeline.policies.<name>``.  To add one:
a class satisfying :class:`Policy` built by ``(PoliciesConfig, PlannerConfig, ControlConfig)``,
its configuration as a field of :class:`~pipeline.policy.config.PoliciesConfig`, and an entry in
:data:`POLICIES`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Dict, Optional, Protocol

from pipeline.control.config import ControlConfig
from pipeline.control.factory import Controller
from pipeline.planning.config import PlannerConfig
from pipeline.policy.config import PoliciesConfig
from pipeline.policy.ds_mpc import DsMpcPolicy
from pipeline.policy.dwa import DwaPolicy
from pipeline.policy.orca import OrcaPolicy
from pipeline.policy.social_force import SocialForcePolicy
from pipeline.types import Command, Obstacles, PlannerOutput, RobotState, Target

__all__ = ["POLICIES", "Policy", "PolicySpec", "PoliciesConfig", "make_policy"]


class Policy(Protocol):
    """Planner output + obstacles → the velocity wanted (planning) → a Command (control)."""

    @property
    def controller(self) -> Controller:
        """The guarded controller of the control stage (fault injection and fallbacks act on it)."""
        ...

    def reset(self) -> None: ...

    def plan(
        self,
        state: RobotState,
        plan: PlannerOutput,
        obstacles: Optional[Obstacles],
        target: Optional[Target],
        t_s: float,
    ) -> PlannerOutput: ...

    def control(
        self,
        state: RobotState,
        plan: PlannerOutput,
        obstacles: Optional[Obstacles],
        target: Optional[Target],
        t_s: float,
    ) -> Command: ...


@dataclass(frozen=True)
class PolicySpec:
    """One registered policy: its factory and whether its desired velocity is the DS field
    (the recording draws the field only then)."""

    factory: Callable[[PoliciesConfig, PlannerConfig, ControlConfig], Policy]
    ds_field: bool = False


#: Policies by name (``pipeline.policy``).
POLICIES: Dict[str, PolicySpec] = {
    "ds_mpc": PolicySpec(DsMpcPolicy, ds_field=True),
    "orca": PolicySpec(OrcaPolicy),
    "social_force": PolicySpec(SocialForcePolicy),
    "dwa": PolicySpec(DwaPolicy),
}


def make_policy(
    name: str, policies: PoliciesConfig, planning: PlannerConfig, control: ControlConfig
) -> Policy:
    """The policy registered as ``name`` (validated against :data:`POLICIES`)."""
    if name not in POLICIES:
        raise ValueError(f"policy {name!r}; expected one of {', '.join(POLICIES)}")
    return POLICIES[name].factory(policies, planning, control)
