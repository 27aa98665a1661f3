"""The DS planner (thesis ch. 5): attractor → linear DS → modulation → saturation.

:class:`DSPlanner` turns (robot state, obstacles, target or goal) into a desired planar velocity
ξ̇ (:class:`pipeline.types.PlannerOutput`).  One step:

1. sanitise the inputs: obstacles with a non-finite centre/axes/angle are dropped, non-finite
   velocities become 0 (all of them with ``use_obstacle_velocities = false``); ``margin_m`` is added to the axes (and r_robot + ε_safe, Eq. 5.32, when
   ``enlarge_obstacles``);
2. the attractor: target centre, side attractor (Alg. 4), moving local attractor (Alg. 5) or the
   fixed goal; no usable target and no goal → ξ̇ = 0, status ``"no_target"``;
3. the target as obstacle K+1, a circle of radius r_target + r_robot + ε_safe (Eq. 8.1);
4. shared reference points of overlapping obstacles (§5.8, :mod:`.reference_points`);
5. §5.9: the DS equilibrium is moved out of any obstacle (``attractor_inside_policy``);
6. f = −A(ξ − ξa) + ξ̇a (Eq. 5.29), modulated (Alg. 3), saturated (Eq. 8.3).

The output ``gamma``/``weights``/``reference_points`` have one row per *input* obstacle (NaN Γ and
zero weight for dropped rows) followed by one row for the target obstacle when it is used.
"""

from __future__ import annotations

import logging
from typing import Optional

import numpy as np

from pipeline.planning.attractor import (
    LocalAttractor,
    heading_of,
    project_equilibrium_outside,
    side_attractor,
)
from pipeline.planning.config import PlannerConfig
from pipeline.planning.modulation import (
    ModulationResult,
    linear_ds,
    modulated_field,
    modulated_velocity,
    saturate,
)
from pipeline.planning.reference_points import cluster_reference_points
from pipeline.types import Obstacles, PlannerOutput, RobotState, Target, clip_scalar

__all__ = [
    "DSPlanner",
    "ObstacleArrays",
    "obstacle_arrays",
    "enlarged_axes",
    "target_obstacle_radius",
]

_log = logging.getLogger(__name__)
_F_CAP = 1e6  # cap of ‖f‖ before modulation (the output is saturated to ≤ a few m/s anyway)


class ObstacleArrays:
    """Plain arrays of the obstacles the modulation uses (after sanitising and enlarging)."""

    __slots__ = ("centers", "axes", "angles", "velocities", "angular_velocities", "index")

    def __init__(self, centers, axes, angles, velocities, angular_velocities, index) -> None:
        self.centers = centers
        self.axes = axes
        self.angles = angles
        self.velocities = velocities
        self.angular_velocities = angular_velocities
        self.index = index  # row in the input Obstacles (-1 = the target)

    @property
    def n(self) -> int:
        return int(self.centers.shape[0])


def obstacle_arrays(obstacles: Optional[Obstacles], extra_m: float = 0.0) -> ObstacleArrays:
    """Sanitised arrays: drops non-finite rows, zeroes non-finite velocities, adds margins."""
    if obstacles is None or len(obstacles) == 0:
        z = np.zeros((0, 2))
        return ObstacleArrays(z, z, np.zeros(0), z, np.zeros(0), np.zeros(0, dtype=np.int64))
    margin = np.where(np.isfinite(obstacles.margin_m), obstacles.margin_m, 0.0)
    axes = obstacles.axes_m + margin[:, None] + extra_m
    ok = (
        np.isfinite(obstacles.center).all(axis=1)
        & np.isfinite(axes).all(axis=1)
        & (axes > 1e-6).all(axis=1)
        & np.isfinite(obstacles.angle_rad)
        & (np.abs(obstacles.center) < 1e6).all(axis=1)
        & (axes < 1e6).all(axis=1)
    )
    idx = np.flatnonzero(ok)
    vel = obstacles.velocity[idx]
    vel = np.where(np.isfinite(vel) & (np.abs(vel) < 1e3), vel, 0.0)
    om = obstacles.angular_velocity_radps[idx]
    om = np.where(np.isfinite(om) & (np.abs(om) < 1e3), om, 0.0)
    return ObstacleArrays(
        obstacles.center[idx].copy(), axes[idx], obstacles.angle_rad[idx].copy(), vel, om, idx
    )


def enlarged_axes(axes, robot_radius_m: float, safety_margin_m: float = 0.0) -> np.ndarray:
    """new r = r + r_robot (Eq. 5.31) + ε_safe (Eq. 5.32), per semi-axis."""
    return np.asarray(axes, float) + robot_radius_m + safety_margin_m


def target_obstacle_radius(radius_m: float, config: PlannerConfig) -> float:
    """Radius of the target as obstacle K+1: r_target + r_robot + ε_safe (Eq. 8.1, enlarged
    target radius; a non-finite radius counts as 0.3 m)."""
    r_t = radius_m if np.isfinite(radius_m) else 0.3
    return max(r_t, 0.0) + config.robot_radius_m + config.safety_margin_m


def _finite_vec(v) -> bool:
    return v is not None and bool(np.isfinite(np.asarray(v, float)).all())


class DSPlanner:
    """Modulated-DS planner (thesis ch. 5).  State: the last target heading and Alg. 5's θa."""

    def __init__(self, config: PlannerConfig = PlannerConfig()) -> None:
        self.config = config
        self._mod_cfg = config.modulation()
        self._local = LocalAttractor(
            config.k_attr, config.k_rep, config.max_theta_dot_radps, config.max_swing_rad
        )
        self._heading: Optional[np.ndarray] = None
        self._last_t: Optional[float] = None

    def reset(self) -> None:
        """Forget the target heading and the local attractor state."""
        self._local.reset()
        self._heading = None
        self._last_t = None
        self._warned_pose = False

    # ------------------------------------------------------------------ field evaluation
    def field(
        self,
        points,
        obstacles: Optional[Obstacles],
        attractor,
        attractor_velocity=None,
        update_reference_points: Optional[bool] = None,
    ) -> np.ndarray:
        """Modulated, saturated DS at ``points`` (M, 2) for the given obstacles and attractor.

        Uses the same obstacle handling as :meth:`step` (margins, reference points) but no
        target obstacle and no attractor projection: it is the field the robot would see.
        """
        cfg = self.config
        arr = self._obstacle_arrays(obstacles)
        pts = np.asarray(points, float).reshape(-1, 2)
        xa = np.asarray(attractor, float).reshape(2)
        va = np.zeros(2) if attractor_velocity is None else np.asarray(attractor_velocity, float)
        f = linear_ds(pts, xa, va, cfg.gain)
        refs = self._reference_points(arr, update_reference_points)
        res = self._modulate(pts, f, arr, refs, xa)
        return res.velocity

    # ------------------------------------------------------------------ one control step
    def step(
        self,
        robot: RobotState,
        obstacles: Optional[Obstacles],
        target: Optional[Target],
        goal_xy: Optional[np.ndarray],
        t_s: float,
    ) -> PlannerOutput:
        """One planning step (see the module docstring).  Never raises on bad numbers."""
        cfg = self.config
        x = np.asarray(robot.position, float)
        n_in = 0 if obstacles is None else len(obstacles)
        dt = 0.0
        if self._last_t is not None and np.isfinite(t_s):
            dt = float(clip_scalar(t_s - self._last_t, 0.0, cfg.max_dt_s))
        if np.isfinite(t_s):
            self._last_t = float(t_s)
        if not _finite_vec(x):
            if not getattr(self, "_warned_pose", False):  # once per episode (reset), then debug
                self._warned_pose = True
                _log.warning("DSPlanner: non-finite robot position; commanding zero velocity")
            else:
                _log.debug("DSPlanner: non-finite robot position; commanding zero velocity")
            return self._zero(n_in, "fallback", np.zeros(2))

        tgt = (
            target
            if target is not None and target.acquired and _finite_vec(target.position)
            else None
        )
        target_usable = tgt is not None
        goal_ok = _finite_vec(goal_xy)
        # follow the target unless the goal mode has a goal (then the target is only an obstacle)
        target_ok = target_usable and (cfg.attractor != "goal" or not goal_ok)
        if not target_usable and not goal_ok:
            return self._zero(n_in, "no_target", x)

        # obstacles, minus a perception copy of the target (same track id)
        keep_mask = None
        kept = obstacles
        if obstacles is not None and tgt is not None and tgt.track_id >= 0 and n_in:
            keep_mask = obstacles.track_id != tgt.track_id
            kept = obstacles.select(keep_mask)
        arr = self._obstacle_arrays(kept)
        if keep_mask is not None:
            arr.index = np.flatnonzero(keep_mask)[arr.index]

        if tgt is not None:
            xt = np.asarray(tgt.position, float)
            vt = np.asarray(tgt.velocity, float)
            vt = vt if _finite_vec(vt) else np.zeros(2)
        if target_ok:
            heading = heading_of(vt, self._heading if self._heading is not None else xt - x)
            self._heading = heading
            r_max = cfg.side_offset_m
            if cfg.attractor in ("side", "goal"):
                xa = side_attractor(xt, heading, cfg.side, r_max)
            elif cfg.attractor == "local":
                xa, _ = self._local.update(xt, heading, cfg.side, r_max, arr.centers, dt)
            else:
                xa = xt.copy()
            va = vt.copy()
        else:
            xa = np.asarray(goal_xy, float).reshape(2).copy()
            va = np.zeros(2)
        if tgt is not None and cfg.target_as_obstacle:
            r_t = target_obstacle_radius(tgt.radius_m, cfg)
            arr = ObstacleArrays(
                np.vstack([arr.centers, xt]),
                np.vstack([arr.axes, [r_t, r_t]]),
                np.concatenate([arr.angles, [0.0]]),
                np.vstack([arr.velocities, vt]),
                np.concatenate([arr.angular_velocities, [0.0]]),
                np.concatenate([arr.index, [-1]]),
            )

        refs = self._reference_points(arr, None)
        moved = False
        if cfg.attractor_inside_policy == "project" and arr.n:
            xa, moved = project_equilibrium_outside(
                xa,
                va,
                cfg.gain,
                arr.centers,
                arr.axes,
                arr.angles,
                refs,
                x,
                cfg.attractor_clearance_m,
                velocities=arr.velocities,
            )
        with np.errstate(over="ignore", invalid="ignore"):
            f = linear_ds(x, xa, va, cfg.gain).reshape(1, 2)
            # the output is saturated anyway: cap ‖f‖ (direction kept) so that absurd distances
            # cannot overflow; M is linear in f, so the result is unchanged for static obstacles
            f_norm = float(np.hypot(*f[0]))
            if not np.isfinite(f_norm):
                f = np.where(np.isfinite(f), f, 0.0)
                f = np.sign(f) * np.minimum(np.abs(f), _F_CAP)
                f_norm = float(np.hypot(*f[0]))
            if f_norm > _F_CAP:
                f = f * (_F_CAP / f_norm)
        res = self._modulate(x.reshape(1, 2), f, arr, refs, xa)
        xi_dot = res.velocity[0]
        if not _finite_vec(xi_dot):
            xi_dot = np.zeros(2)
        status = "inside" if bool(res.inside[0]) else "ok"

        n_out = n_in + int((arr.index < 0).any())
        gamma = np.full(n_out, np.nan)
        weights = np.zeros(n_out)
        ref_out = np.full((n_out, 2), np.nan)
        rows = np.where(arr.index >= 0, arr.index, n_out - 1)
        gamma[rows] = res.gamma[0]
        weights[rows] = res.weights[0]
        ref_out[rows] = refs
        diag = {
            "n_obstacles_used": float(arr.n),
            "n_active": float(np.count_nonzero(res.active[0])),
            "min_gamma": float(np.min(res.gamma[0])) if arr.n else float("inf"),
            "attractor_projected": float(moved),
            "f_norm": float(np.hypot(*f[0])),
        }
        return PlannerOutput(
            xi_dot=xi_dot,
            attractor=xa,
            attractor_velocity=va,
            gamma=gamma,
            weights=weights,
            reference_points=ref_out,
            status=status,
            diagnostics=diag,
        )

    # ------------------------------------------------------------------ helpers
    def _extra_m(self) -> float:
        cfg = self.config
        if not cfg.enlarge_obstacles:
            return 0.0
        return float(
            enlarged_axes(0.0, cfg.robot_radius_m, cfg.safety_margin_m)
        )  # Eq. 5.32, enlarged obstacle axes

    def _obstacle_arrays(self, obstacles: Optional[Obstacles]) -> ObstacleArrays:
        arr = obstacle_arrays(obstacles, self._extra_m())
        if not self.config.use_obstacle_velocities:
            # the thesis's ch. 8 planner saw the detected obstacles as static (Eq. 5.13 with u = 0)
            arr.velocities = np.zeros_like(arr.velocities)
            arr.angular_velocities = np.zeros_like(arr.angular_velocities)
        return arr

    def _reference_points(self, arr: ObstacleArrays, update: Optional[bool]) -> np.ndarray:
        update = self.config.update_reference_points if update is None else update
        if update and arr.n > 1:
            refs, _ = cluster_reference_points(arr.centers, arr.axes, arr.angles)
            return refs
        return arr.centers.copy()

    def _modulate(self, pts, f, arr: ObstacleArrays, refs, xa):
        if pts.shape[0] == 1 and arr.n and self.config.mode != "reference_compat":
            one = modulated_velocity(
                pts[0],
                f[0],
                arr.centers,
                arr.axes,
                arr.angles,
                refs,
                arr.velocities,
                arr.angular_velocities,
                self._mod_cfg,
                xa,
            )
            return ModulationResult(
                one.velocity[None],
                one.gamma[None],
                one.weights[None],
                np.array([one.inside]),
                one.active[None],
            )
        res = modulated_field(
            pts,
            f,
            arr.centers,
            arr.axes,
            arr.angles,
            refs,
            arr.velocities,
            arr.angular_velocities,
            self._mod_cfg,
            xa,
        )
        if self.config.mode != "reference_compat":
            return res
        from pipeline.planning.reference_compat import compat_field

        v = compat_field(
            pts,
            f,
            arr.centers,
            arr.axes,
            arr.angles,
            arr.velocities,
            arr.angular_velocities,
            gamma="euclidean",
            tail_effect=True,
            ref_points=refs,
        )
        v = saturate(np.where(np.isfinite(v), v, 0.0), self.config.max_speed_mps)
        # the library leaves a point inside an obstacle with λr = 0 (no way out); in closed
        # loop we use the default mode's outward repulsion there (documented difference)
        v = np.where(res.inside[:, None], res.velocity, v)
        return res._replace(velocity=v)

    def _zero(self, n_in: int, status: str, xa) -> PlannerOutput:
        xa = np.asarray(xa, float)
        xa = xa if _finite_vec(xa) else np.zeros(2)
        return PlannerOutput(
            xi_dot=np.zeros(2),
            attractor=xa,
            gamma=np.full(n_in, np.nan),
            weights=np.zeros(n_in),
            reference_points=np.full((n_in, 2), np.nan),
            status=status,
        )
