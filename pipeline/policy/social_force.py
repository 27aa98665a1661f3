"""The robot as a social-force agent (Helbing & Molnár 1995; Helbing, Farkas & Vicsek 2000).

The agent's velocity u (its own state, started from the robot's measured velocity) integrates,
per unit mass,

    u̇ = (v_pref e − u) / τ  +  Σ_k [ w(φ_k) A_k e^{−s_k/B_k} + k g(−s_k) ] n_k  + friction + side-step

over the obstacle capsules (:mod:`pipeline.policy.common`; s_k the distance from the robot to the
enlarged outline, n_k the unit normal away from it), where e and v_pref are the direction and
speed of the preferred velocity (the linear DS towards the attractor, Eq. 5.29, saturated at
max_ds, Eq. 8.3).  Tracks and the target repel with the pedestrian parameters (A, B), untracked
obstacles with the wall parameters.  The terms are those of the simulated pedestrians
(:func:`crowd_models.social_force.repulsion`); semi-implicit Euler sub-steps as there.  The
speed is capped at max_ds and u is tracked by the unicycle controller
(:class:`~pipeline.policy.common.VelocityTracker`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional

import numpy as np

from crowd_models.social_force import closest_on_segment, norm2, relaxation, repulsion, unit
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

__all__ = ["SocialForcePolicy"]


class SocialForcePolicy(ControllerPolicy):
    """Social-force velocity (planning stage) → unicycle velocity tracker (control stage)."""

    def __init__(
        self, policies: PoliciesConfig, planning: PlannerConfig, control: ControlConfig
    ) -> None:
        self.config = policies.social_force
        self.planning = planning
        self.dt_s = control.dt_s
        self.controller = VelocityTracker(control, policies.tracker)
        self._u: Optional[np.ndarray] = None

    def reset(self) -> None:
        super().reset()
        self._u = None

    def plan(
        self,
        state: RobotState,
        plan: PlannerOutput,
        obstacles: Optional[Obstacles],
        target: Optional[Target],
        t_s: float,
    ) -> PlannerOutput:
        cfg = self.config
        x = np.asarray(state.position, float)
        if not np.all(np.isfinite(x)):
            return dataclasses.replace(plan, xi_dot=np.zeros(2))
        if self._u is None or not np.all(np.isfinite(self._u)):
            self._u = planar_velocity(state)
        pref = preferred_velocity(state, plan, self.planning)
        e, v_pref = unit(pref[None])
        caps = capsules(obstacles, target, self.planning)
        c = closest_on_segment(x[None], caps.a, caps.b)  # (K, 2)
        nrm, dist = unit(x[None] - c)
        s = dist - caps.radius
        near = s < cfg.interaction_cutoff_m
        vmax = self.planning.max_speed_mps
        k = max(1, int(math.ceil(self.dt_s / cfg.max_substep_s - 1e-9)))
        h = self.dt_s / k
        u = self._u[None].copy()
        for _ in range(k):
            speed = norm2(u)
            heading = np.where((speed > 0.1)[:, None], u / np.maximum(speed, 1e-9)[:, None], e)
            acc = relaxation(v_pref, e, u, cfg.relaxation_time_s)
            groups = []
            for mask, strength, rng_m in (
                (near & caps.tracked, cfg.strength_mps2, cfg.range_m),
                (near & ~caps.tracked, cfg.wall_strength_mps2, cfg.wall_range_m),
            ):
                idx = np.flatnonzero(mask)
                groups.append(
                    (
                        np.zeros(idx.shape[0], np.int64),
                        s[idx],
                        nrm[idx],
                        caps.velocity[idx] - u,
                        strength,
                        rng_m,
                    )
                )
            acc = repulsion(groups, heading, e, cfg, 0.5 / h, acc)
            u = u + h * acc
            u = u * min(1.0, vmax / max(float(norm2(u)[0]), 1e-9))
        self._u = u[0] if np.all(np.isfinite(u)) else np.zeros(2)
        return dataclasses.replace(plan, xi_dot=self._u.copy())
