"""Dynamic-window approach (Fox, Burgard & Thrun 1997) on the unicycle with the Table 6.1 limits.

The planning stage hands on the planner's attractor and the preferred velocity (the linear DS
towards it, Eq. 5.29, saturated at max_ds, Eq. 8.3); the control stage is the search
(:class:`DwaController`, inside the real-time guard):

1. the dynamic window: v ∈ [v₀ − a·dt, v₀ + a·dt] ∩ [0, min(v_max, max_ds)], ω ∈ [ω₀ − α·dt,
   ω₀ + α·dt] ∩ [−ω_max, ω_max] around the last command (v₀, ω₀) (Eq. 6.33, rate-limited input
   bound), sampled on a grid;
2. each (v, ω) is held over the horizon: the exact unicycle arc (Eq. 6.23 integrated in closed
   form) against the obstacle capsules moving at their estimated velocities;
3. admissible: no enlarged outline is penetrated deeper than it is now, and v ≤ √(2·a·clearance)
   to the outlines it is outside of (it can stop before them at the deceleration limit);
4. score = w_h·heading + w_c·clearance + w_v·velocity (:class:`~pipeline.policy.config.DwaConfig`);
   when the best admissible arc does not move (blocked in front of an obstacle: the heading term's
   local minimum), the arc whose end faces the most room along a straight probe is taken instead
   (a rotate-recovery);
   the best admissible command is issued; when none is admissible (an obstacle closing in), the
   one with the largest clearance over the horizon.
"""

from __future__ import annotations

import dataclasses
from typing import Optional, Tuple

import numpy as np

from crowd_models.social_force import closest_on_segment
from pipeline.control.config import ControlConfig
from pipeline.control.guard import GuardedController, RawSolution
from pipeline.planning.config import PlannerConfig
from pipeline.policy.common import Capsules, ControllerPolicy, capsules, preferred_velocity
from pipeline.policy.config import DwaConfig, PoliciesConfig
from pipeline.types import Command, Obstacles, PlannerOutput, RobotState, Target, wrap_angle

__all__ = ["DwaController", "DwaPolicy", "dynamic_window"]

_BLOCKED_MPS = 0.02  # the best admissible arc is slower than this while the DS wants to move


def dynamic_window(
    prev: Tuple[float, float], control: ControlConfig, v_cap: float
) -> Tuple[float, float, float, float]:
    """(v_lo, v_hi, ω_lo, ω_hi): the commands reachable from ``prev`` within one control period
    at the acceleration limits, inside the speed limits, 0 ≤ v ≤ ``v_cap`` (forward only).  When
    the window misses the allowed speeds (e.g. reversing) it is the reachable speed nearest them."""
    lim, dt = control.limits, control.dt_s
    v0, w0 = prev
    dv, dw = lim.accel_max_mps2 * dt, lim.ang_accel_max_radps2 * dt
    v_top = min(lim.v_max_mps, v_cap)
    v_lo, v_hi = max(0.0, v0 - dv), min(v_top, v0 + dv)
    if v_lo > v_hi:
        v_lo = v_hi = v0 + dv if v0 + dv < 0.0 else max(v0 - dv, 0.0)
    w_lo, w_hi = max(-lim.omega_max_radps, w0 - dw), min(lim.omega_max_radps, w0 + dw)
    if w_lo > w_hi:
        w_lo = w_hi = float(np.clip(0.0, w0 - dw, w0 + dw))
    return v_lo, v_hi, w_lo, w_hi


def _arc_clearances(px, py, a, b, vel, radius, t) -> np.ndarray:
    """Distance (M, T, K) from the arc points (``px``, ``py``: (M, T)) to the outlines of K capsules
    (axes ``a``–``b`` (K, 2) moving at ``vel`` (K, 2), ``radius`` (K,)) at the times ``t`` (T,).

    Written per component on the (M, T, K) grid: the hot loop of the search."""
    ax = a[:, 0][None] + t[:, None] * vel[:, 0][None]  # (T, K)
    ay = a[:, 1][None] + t[:, None] * vel[:, 1][None]
    abx = np.broadcast_to(b[:, 0] - a[:, 0], ax.shape)
    aby = np.broadcast_to(b[:, 1] - a[:, 1], ax.shape)
    denom = abx * abx + aby * aby
    rx = px[:, :, None] - ax[None]  # (M, T, K)
    ry = py[:, :, None] - ay[None]
    if np.any(denom > 1e-12):
        u = np.clip((rx * abx + ry * aby) / np.maximum(denom, 1e-12), 0.0, 1.0)
        rx = rx - u * abx
        ry = ry - u * aby
    return np.sqrt(rx * rx + ry * ry) - radius


class DwaController(GuardedController):
    """The DWA search as a guarded controller; :meth:`set_scene` gives it the step's obstacles."""

    name = "dwa"

    def __init__(self, config: ControlConfig, dwa: DwaConfig, planning: PlannerConfig) -> None:
        self.dwa = dwa
        self.planning = planning
        self._caps: Optional[Capsules] = None
        super().__init__(config)

    def set_scene(self, caps: Capsules) -> None:
        """The obstacle capsules of the current step (read by the next :meth:`step`)."""
        self._caps = caps

    def _solve(
        self, state: RobotState, plan: PlannerOutput, t_s: float, prev: Tuple[float, float]
    ) -> RawSolution:
        cfg, lim = self.dwa, self.limits
        v_cap = self.planning.max_speed_mps
        v_lo, v_hi, w_lo, w_hi = dynamic_window(prev, self.config, v_cap)
        vv, ww = np.meshgrid(
            np.linspace(v_lo, v_hi, cfg.v_samples), np.linspace(w_lo, w_hi, cfg.omega_samples)
        )
        v, w = vv.ravel(), ww.ravel()  # (M,)
        n_t = max(1, int(round(cfg.horizon_s / cfg.sim_dt_s)))
        t = cfg.sim_dt_s * np.arange(1, n_t + 1)  # (T,)
        x0, y0, th0 = (float(q) for q in state.pose)
        # Exact arcs of Eq. 6.23 with (v, ω) held: θ(t) = θ0 + ωt, p(t) = p0 + v/ω (…)
        th = th0 + w[:, None] * t[None]  # (M, T)
        straight = np.abs(w) < 1e-6
        w_safe = np.where(straight, 1.0, w)[:, None]
        px = np.where(
            straight[:, None],
            x0 + v[:, None] * t * np.cos(th0),
            x0 + v[:, None] / w_safe * (np.sin(th) - np.sin(th0)),
        )
        py = np.where(
            straight[:, None],
            y0 + v[:, None] * t * np.sin(th0),
            y0 - v[:, None] / w_safe * (np.cos(th) - np.cos(th0)),
        )
        pts = np.stack([px, py], axis=-1)  # (M, T, 2)
        clearance = np.full(v.shape, np.inf)
        admissible = np.ones(v.shape, bool)
        caps = self._caps if self._caps is not None else capsules(None, None, self.planning)
        moving = caps.tracked if cfg.predict_motion else np.zeros_like(caps.tracked)
        vel = np.where(moving[:, None], caps.velocity, 0.0)
        c0 = closest_on_segment(np.array([x0, y0])[None], caps.a, caps.b)
        d0 = np.linalg.norm(np.array([x0, y0]) - c0, axis=-1) - caps.radius  # (K,)
        # Obstacles that no arc can come within the clearance cap of change neither the
        # admissibility nor the (capped) clearance: leave them out of the (M, T, K) search.
        reach = (v_hi + np.linalg.norm(vel, axis=1)) * t[-1] + cfg.clearance_cap_m
        near = np.flatnonzero(d0 < reach)
        if near.size:
            d0 = d0[near]
            d = _arc_clearances(px, py, caps.a[near], caps.b[near], vel[near], caps.radius[near], t)
            d_min = d.min(axis=1)  # (M, K)
            # An outline the robot is already inside may not be entered deeper (way out allowed).
            admissible = np.all(d_min >= np.minimum(d0, 0.0)[None] - 1e-9, axis=1)
            clearance = d_min.min(axis=1)
            # Able to stop before the outlines it is outside of (inside one, the rule above holds).
            room = np.where((d0 > 0.0)[None], d_min, np.inf).min(axis=1)
            admissible &= v <= np.sqrt(2.0 * lim.accel_max_mps2 * np.maximum(room, 0.0)) + 1e-9
        pref = np.asarray(plan.xi_dot, float)
        v_pref = float(np.hypot(*pref)) if np.all(np.isfinite(pref)) else 0.0
        goal = np.asarray(plan.attractor, float)
        end = pts[:, -1]
        bearing = np.arctan2(goal[1] - end[:, 1], goal[0] - end[:, 0])
        heading = 1.0 - np.abs(wrap_angle(bearing - th[:, -1])) / np.pi
        if float(np.hypot(goal[0] - x0, goal[1] - y0)) < 1e-3:
            heading = np.ones_like(heading)  # at the attractor: no bearing to follow
        clear = np.minimum(
            np.where(np.isfinite(clearance), clearance, cfg.clearance_cap_m), cfg.clearance_cap_m
        )
        clear = np.maximum(clear, 0.0) / cfg.clearance_cap_m
        velocity = 1.0 - np.abs(v - v_pref) / max(v_cap, 1e-9)
        score = (
            cfg.heading_weight * heading
            + cfg.clearance_weight * clear
            + cfg.velocity_weight * velocity
        )
        if not admissible.any():  # every arc goes deeper in: the one that keeps the most room
            i = int(np.argmax(clearance - 1e-3 * v))
            return RawSolution(True, float(v[i]), float(w[i]), message="dwa: no admissible arc")
        i = int(np.argmax(np.where(admissible, score, -np.inf)))
        if v_pref > _BLOCKED_MPS and v[i] < _BLOCKED_MPS and near.size:
            # Blocked (the heading term keeps the robot facing an obstacle it cannot drive
            # through): turn towards the most room along a straight probe from each arc's end.
            probe = np.linspace(0.1, 1.0, 10) * max(v_cap * cfg.horizon_s, 0.5)  # (P,)
            qx = end[:, 0:1] + probe[None] * np.cos(th[:, -1:])  # (M, P)
            qy = end[:, 1:2] + probe[None] * np.sin(th[:, -1:])
            t_end = np.full(probe.shape, t[-1])
            ahead = _arc_clearances(
                qx, qy, caps.a[near], caps.b[near], vel[near], caps.radius[near], t_end
            ).min(axis=(1, 2))
            i = int(np.argmax(np.where(admissible, ahead + 0.05 * heading, -np.inf)))
        states = np.column_stack([pts[i], th[i]])
        return RawSolution(True, float(v[i]), float(w[i]), horizon_states=states)


class DwaPolicy(ControllerPolicy):
    """Preferred velocity and attractor (planning stage) → the DWA search (control stage)."""

    controller: DwaController

    def __init__(
        self, policies: PoliciesConfig, planning: PlannerConfig, control: ControlConfig
    ) -> None:
        self.planning = planning
        self.controller = DwaController(control, policies.dwa, planning)

    def plan(
        self,
        state: RobotState,
        plan: PlannerOutput,
        obstacles: Optional[Obstacles],
        target: Optional[Target],
        t_s: float,
    ) -> PlannerOutput:
        return dataclasses.replace(plan, xi_dot=preferred_velocity(state, plan, self.planning))

    def control(
        self,
        state: RobotState,
        plan: PlannerOutput,
        obstacles: Optional[Obstacles],
        target: Optional[Target],
        t_s: float,
    ) -> Command:
        self.controller.set_scene(capsules(obstacles, target, self.planning))
        return self.controller.step(state, plan, t_s)
