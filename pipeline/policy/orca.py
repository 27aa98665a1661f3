"""The robot as an ORCA agent (van den Berg, Guy, Lin & Manocha 2011) on the tracked obstacles.

Each step: the preferred velocity is the linear DS towards the attractor (Eq. 5.29, saturated at
max_ds, Eq. 8.3); every obstacle capsule contributes a disc at its axis point closest to the
robot (:mod:`pipeline.policy.common`); tracks and the target are agents moving at their estimated
velocity with the configured responsibility, untracked obstacles (walls) static; RVO2's
half-planes and linear programs (:func:`crowd_models.orca.orca_velocities`, the same code the ORCA
pedestrians run) give the new velocity, inside the max-speed disc of radius max_ds.  The
velocity is tracked by the unicycle controller (:class:`~pipeline.policy.common.VelocityTracker`).
"""

from __future__ import annotations

import dataclasses
from typing import Optional

import numpy as np

from crowd_models.orca import orca_velocities
from crowd_models.social_force import closest_on_segment
from pipeline.control.config import ControlConfig
from pipeline.planning.config import PlannerConfig
from pipeline.policy.common import (
    ControllerPolicy,
    VelocityTracker,
    capsules,
    planar_velocity,
    preferred_velocity,
)
from pipeline.policy.config import PoliciesConfig
from pipeline.types import Obstacles, PlannerOutput, RobotState, Target

__all__ = ["OrcaPolicy"]


class OrcaPolicy(ControllerPolicy):
    """ORCA velocity (planning stage) → unicycle velocity tracker (control stage)."""

    def __init__(
        self, policies: PoliciesConfig, planning: PlannerConfig, control: ControlConfig
    ) -> None:
        self.config = policies.orca
        self.planning = planning
        self.controller = VelocityTracker(control, policies.tracker)

    def plan(
        self,
        state: RobotState,
        plan: PlannerOutput,
        obstacles: Optional[Obstacles],
        target: Optional[Target],
        t_s: float,
    ) -> PlannerOutput:
        cfg = self.config
        pref = preferred_velocity(state, plan, self.planning)
        x = np.asarray(state.position, float)
        if not np.all(np.isfinite(x)):
            return dataclasses.replace(plan, xi_dot=np.zeros(2))
        caps = capsules(obstacles, target, self.planning)
        disc = closest_on_segment(x[None], caps.a, caps.b)  # (K, 2)
        dyn, st = caps.tracked, ~caps.tracked
        agents = (
            disc[dyn][None],
            caps.velocity[dyn][None],
            caps.radius[dyn][None],
            np.full((1, int(dyn.sum())), cfg.responsibility),
        )
        statics = (disc[st][None], caps.radius[st][None])
        v = orca_velocities(
            x[None],
            planar_velocity(state)[None],
            np.array([cfg.radius_m]),
            pref[None],
            np.array([self.planning.max_speed_mps]),
            agents,
            statics,
            cfg,
            cfg.time_step_s,
        )[0]
        if not np.all(np.isfinite(v)):
            v = np.zeros(2)
        return dataclasses.replace(plan, xi_dot=v)
