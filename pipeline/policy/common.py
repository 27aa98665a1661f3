"""What the baseline policies share: the preferred velocity, the obstacles as capsules, the tracker.

* :func:`preferred_velocity`: the linear DS towards the planner's attractor, f = −A(ξ − ξa) + ξ̇a
  (Eq. 5.29, moving attractor) saturated at max_ds (Eq. 8.3) — the velocity the thesis stack
  would take without obstacles, so every policy heads for the same point at the same speed;
* :class:`Capsules`: the perception's (enlarged) ellipses as capsules — an axis segment along
  the major semi-axis, of length 2(a − b), and radius b — which contain the ellipse and are exact
  for circles; walls become thin capsules instead of huge discs.  The target is obstacle K+1 with
  the radius of Eq. 8.1, as in the planner; the robot is then a point;
* :class:`VelocityTracker`: the unicycle controller that tracks a holonomic policy's velocity
  (the proportional law of :mod:`pipeline.control.go_to_goal`) inside the real-time guard;
* :class:`ControllerPolicy`: the base of every policy — the plan passes unchanged and the guarded
  ``controller`` turns it into the command; a policy overrides what it does differently.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from pipeline.control.config import ControlConfig
from pipeline.control.factory import Controller
from pipeline.control.go_to_goal import track_velocity
from pipeline.control.guard import GuardedController, RawSolution
from pipeline.planning.config import PlannerConfig
from pipeline.planning.modulation import linear_ds, saturate
from pipeline.planning.planner import obstacle_arrays, target_obstacle_radius
from pipeline.policy.config import TrackerConfig
from pipeline.types import Command, Obstacles, PlannerOutput, RobotState, Target

__all__ = [
    "Capsules",
    "ControllerPolicy",
    "VelocityTracker",
    "capsules",
    "planar_velocity",
    "preferred_velocity",
]


def preferred_velocity(
    state: RobotState, plan: PlannerOutput, planning: PlannerConfig
) -> np.ndarray:
    """Linear DS towards ``plan.attractor`` (Eq. 5.29) saturated at max_ds (Eq. 8.3), (2,)."""
    x = np.asarray(state.position, float)
    if not np.all(np.isfinite(x)):
        return np.zeros(2)
    f = linear_ds(x, plan.attractor, plan.attractor_velocity, planning.gain)
    v = saturate(np.asarray(f, float), planning.max_speed_mps)
    return v if np.all(np.isfinite(v)) else np.zeros(2)


def planar_velocity(state: RobotState) -> np.ndarray:
    """World-frame velocity v·(cos θ, sin θ) of the unicycle (0 where not finite)."""
    v = np.array([state.v_mps * np.cos(state.theta_rad), state.v_mps * np.sin(state.theta_rad)])
    return v if np.all(np.isfinite(v)) else np.zeros(2)


@dataclass(frozen=True)
class Capsules:
    """K obstacles as capsules: axis ``a``–``b`` (K, 2) each, ``radius`` (K,), ``velocity`` (K, 2),
    ``tracked`` (K,) (a perception track, or the target: it moves; untracked = static)."""

    a: np.ndarray
    b: np.ndarray
    radius: np.ndarray
    velocity: np.ndarray
    tracked: np.ndarray

    def __len__(self) -> int:
        return int(self.radius.shape[0])


def capsules(
    obstacles: Optional[Obstacles], target: Optional[Target], planning: PlannerConfig
) -> Capsules:
    """The obstacles (sanitised and margined as the planner does) and the target as capsules."""
    kept = obstacles
    tgt = target if target is not None and target.acquired else None
    if tgt is not None and not np.all(np.isfinite(tgt.position)):
        tgt = None
    if obstacles is not None and len(obstacles) and tgt is not None and tgt.track_id >= 0:
        kept = obstacles.select(obstacles.track_id != tgt.track_id)  # the target is added below
    arr = obstacle_arrays(kept)
    axes = arr.axes
    major, minor = np.max(axes, axis=1, initial=0.0), np.min(axes, axis=1, initial=np.inf)
    angle = arr.angles + np.where(axes[:, 0] >= axes[:, 1], 0.0, 0.5 * np.pi)
    u = np.column_stack([np.cos(angle), np.sin(angle)]) * (major - minor)[:, None]
    ids = kept.track_id[arr.index] if kept is not None and arr.n else np.zeros(0, np.int64)
    a, b = arr.centers - u, arr.centers + u
    radius, vel, tracked = minor, arr.velocities, ids >= 0
    if tgt is not None and planning.target_as_obstacle:
        vt = np.asarray(tgt.velocity, float)
        vt = vt if np.all(np.isfinite(vt)) else np.zeros(2)
        c = np.asarray(tgt.position, float)[None]
        a, b = np.vstack([a, c]), np.vstack([b, c])
        radius = np.concatenate([radius, [target_obstacle_radius(tgt.radius_m, planning)]])
        vel = np.vstack([vel, vt[None]])
        tracked = np.concatenate([tracked, [True]])
    return Capsules(a, b, radius, vel, tracked)


class VelocityTracker(GuardedController):
    """Tracks ``plan.xi_dot`` with the proportional unicycle law (see :func:`track_velocity`)."""

    name = "velocity_tracker"

    def __init__(self, config: ControlConfig, tracker: TrackerConfig = TrackerConfig()) -> None:
        self.k_omega = tracker.k_omega
        super().__init__(config)

    def _solve(
        self, state: RobotState, plan: PlannerOutput, t_s: float, prev: Tuple[float, float]
    ) -> RawSolution:
        v, w = track_velocity(plan.xi_dot, state.theta_rad, self.k_omega)
        return RawSolution(ok=True, v_mps=v, omega_radps=w)


class ControllerPolicy:
    """A policy whose control stage is its guarded ``controller`` stepping on the plan; the plan
    passes unchanged and ``reset`` resets the controller (subclasses set ``controller``)."""

    controller: Controller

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
