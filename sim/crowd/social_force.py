"""Social-force pedestrians (own numpy implementation), vectorised over the crowd.

Model (per unit mass, i.e. accelerations), for pedestrian i with desired direction e_i:

    a_i = (v0_i e_i - v_i) / τ                                     goal relaxation (HM 1995)
        + Σ_j [ w(φ_ij) A e^{-s_ij/B} + k g(-s_ij) ] n_ij          other pedestrians
              + κ g(-s_ij) ((v_j - v_i)·t_ij) t_ij                 sliding friction (HFV 2000)
        + same terms against the robot capsule (if ``ctx.robot_visible``), walls and static circles

with s the surface-to-surface distance, n the unit normal pointing away from the other body,
t its tangent, g(x) = max(x, 0), and the visual-field weight w = 1 inside the field of view
(|φ| ≤ 100°, i.e. 2φ = 200°) and ``c`` behind (Helbing & Molnár 1995, c = 0.5).

Published defaults and where they come from:
- τ = 0.5 s, v_max = 1.3 v0, field of view 200°, c = 0.5: Helbing & Molnár, Phys. Rev. E 51, 4282
  (1995).  Their pedestrian potential V0 = 2.1 m²/s², σ = 0.3 m gives the social amplitude
  A = V0/σ = 7 m/s² and range B = σ = 0.3 m; we apply it to the surface distance (the circular
  specification of Helbing, Farkas & Vicsek 2000) instead of HM's elliptical centre distance.
  Walls: U0 = 10 m²/s², R = 0.2 m → A_w = U0/R = 50 m/s², B_w = 0.2 m.
- Body force k = 1.2e5 kg/s² and friction κ = 2.4e5 kg/(m s) at mass 80 kg (k/m = 1500 s⁻²,
  κ/m = 3000 m⁻¹s⁻¹): Helbing, Farkas & Vicsek, Nature 407, 487 (2000).  These stop overlaps.
- Desired speed 1.34 m/s (HM 1995, Weidmann 1993); CrowdNav scenarios pass 1.0 m/s.
- Moussaïd et al. (Proc. R. Soc. B 276, 2009) calibrate a velocity-dependent interaction instead;
  we keep the simpler HM/HFV form, whose parameters are widely reused (pedsim, PySocialForce).

Integration: semi-implicit Euler with ``ceil(dt / max_substep_s)`` sub-steps (default 25 ms: two per
50 ms crowd step of the world; stable since h·√(2k/m) ≈ 1.4 < 2 for the body force; the 60 s
dense-crowd no-overlap test passes at 10, 20 and 25 ms), the friction gain
capped at 0.5/h for unconditional stability, speed capped at v_max, then (``resolve_overlaps``)
a few vectorised projection passes that push overlapping discs apart (each side by half the
penetration; fully out of walls, circles, other models' pedestrians and the visible robot).
Other models' pedestrians in the context are moving obstacles; forces are computed on the
sparse set of pairs closer than ``interaction_cutoff_m`` (accumulated with ``np.bincount``).
The sub-steps run compiled (:mod:`sim.crowd.kernels.social_force`, same arithmetic) unless
``QOLO_KERNELS=numpy`` selects this numpy path, the reference.

On reaching its goal (within ``goal_tolerance_m``) a pedestrian ``stop``s (desired speed 0, still
pushed by others), picks a ``new_goal`` uniformly in ``goal_region`` (from the model's Generator),
or ``swap``s start and goal (walks back and forth: a continuous crowd).

Groups (Moussaïd, Perozo, Garnier, Helbing & Theraulaz, PLoS ONE 5, e10047, 2010): pedestrians
of a group (``groups``: one id per pedestrian, -1 alone) get two more accelerations,

    a_i += q_A β2 U_i                                              attraction to the group
         − β1 α_i v_i                                              gaze (head rotation)

with C the centre of mass of the group's members, U_i the unit vector from i to C, q_A = 1 when
‖C − x_i‖ > (N − 1)/2 m (N members) and 0 inside, and α_i = max(angle(h_i, C − x_i) − φ, 0) the
head rotation needed to keep C in a vision field of half-angle φ around the walking direction h_i
(the velocity's direction, or the goal's when slower than 0.1 m/s): a member ahead of the group
slows down (the paper's mechanism for its line-abreast and V-like walking formations).  Paper values: β1 = 4 s⁻¹,
β2 = 3 m/s², φ = 90°.  The paper's third term (repulsion between overlapping members) is the
ordinary pedestrian repulsion here.  On ``swap`` or ``new_goal`` a group's arrival is the first of
its members reaching its goal: all members then turn back together, or take one new goal (drawn
from the first member's stream) at their offsets from the group's mean goal.

``ctx.robot_velocity`` is read as the robot's
world-frame linear velocity (first two components); its rotation is ignored for friction.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

from crowd_models.social_force import (
    closest_on_segment,
    finite_or_zero,
    norm2,
    relaxation,
    repulsion,
    unit,
)
from sim.crowd.goal_seeking import GoalSeekingCrowd
from sim.pedestrians import CrowdContext

__all__ = ["SocialForceConfig", "SocialForceMotion", "ON_GOAL_CHOICES"]

_LOG = logging.getLogger(__name__)
_EPS = 1e-9
ON_GOAL_CHOICES = ("stop", "new_goal", "swap")


@dataclass(frozen=True)
class SocialForceConfig:
    """Social-force parameters (per unit mass; sources in the module docstring)."""

    preferred_speed_mps: float = 1.34
    relaxation_time_s: float = 0.5
    max_speed_factor: float = 1.3
    # Pedestrian–pedestrian social repulsion (HM 1995 V0/σ, σ).
    ped_strength_mps2: float = 7.0
    ped_range_m: float = 0.3
    # Robot: same form; people keep at least the distance they keep from each other.
    robot_strength_mps2: float = 7.0
    robot_range_m: float = 0.4
    # Walls and static circles (HM 1995 U0/R, R).
    wall_strength_mps2: float = 50.0
    wall_range_m: float = 0.2
    # Physical contact (HFV 2000, divided by m = 80 kg).
    body_stiffness_ps2: float = 1500.0
    friction_coeff_pmps: float = 3000.0
    # Visual field (HM 1995): half-angle 100°, weight behind 0.5.
    fov_half_angle_rad: float = math.radians(100.0)
    behind_weight: float = 0.5
    # Own addition (not in HM/HFV): tangential side-step around what is ahead, so that a head-on
    # obstacle or standing person is not a stable equilibrium; ties broken to the right
    # (pedestrians' right-side preference, Moussaïd et al. 2009).  0 disables it.
    evasion_gain: float = 0.7
    right_bias: float = 0.1
    # Pairs further apart (surface distance) are skipped: social forces there < 4e-3 m/s².
    interaction_cutoff_m: float = 3.0
    goal_tolerance_m: float = 0.3
    on_goal: str = "stop"
    max_substep_s: float = 0.025
    resolve_overlaps: bool = True
    overlap_passes: int = 3
    # Groups (Moussaïd et al. 2010): gaze β1 (1/s), attraction β2 (m/s²), vision half-angle φ.
    group_gaze_ps: float = 4.0
    group_attraction_mps2: float = 3.0
    group_vision_half_angle_rad: float = math.radians(90.0)

    def __post_init__(self) -> None:
        if self.on_goal not in ON_GOAL_CHOICES:
            raise ValueError(
                f"SocialForceConfig.on_goal: {self.on_goal!r}; expected one of {ON_GOAL_CHOICES}"
            )
        for name in (
            "relaxation_time_s",
            "max_substep_s",
            "ped_range_m",
            "wall_range_m",
            "robot_range_m",
            "max_speed_factor",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"SocialForceConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("group_gaze_ps", "group_attraction_mps2", "group_vision_half_angle_rad"):
            if not getattr(self, name) >= 0:
                raise ValueError(
                    f"SocialForceConfig.{name} must be >= 0, got {getattr(self, name)}"
                )


class SocialForceMotion(GoalSeekingCrowd):
    """Social-force pedestrians (MotionModel).  See the module docstring for the model.

    ``groups``: a group id per pedestrian (-1 or a group of one: alone); None, no groups.
    """

    def __init__(
        self,
        indices: Sequence[int],
        starts: np.ndarray,
        goals: np.ndarray,
        config: SocialForceConfig,
        radii: Optional[np.ndarray] = None,
        *,
        groups: Optional[np.ndarray] = None,
        **kwargs,
    ) -> None:
        n = len(indices)
        gid = np.full(n, -1, np.int64) if groups is None else np.asarray(groups, np.int64)
        if gid.shape != (n,):
            raise ValueError(f"SocialForceMotion: groups must have one id per pedestrian ({n})")
        # Dense ids 0..G-1 of the groups of two or more; everyone else -1.
        self.groups = np.full(n, -1, np.int64)
        _, inv, counts = np.unique(gid[gid >= 0], return_inverse=True, return_counts=True)
        keep = counts >= 2
        dense = np.cumsum(keep) - 1
        self.groups[gid >= 0] = np.where(keep[inv], dense[inv], -1)
        self.n_groups = int(keep.sum())
        self._group_size = np.bincount(self.groups[self.groups >= 0], minlength=self.n_groups)
        super().__init__(indices, starts, goals, config, radii, **kwargs)

    def step(self, ctx: CrowdContext) -> Tuple[np.ndarray, np.ndarray]:
        n = self._pos.shape[0]
        if n == 0:
            return np.zeros((0, 2)), np.zeros((0, 2))
        cfg = self.config
        dt = float(ctx.dt_s)
        k = max(1, int(math.ceil(dt / cfg.max_substep_s - 1e-9)))
        h = dt / k
        env = self._environment(ctx)
        vmax = cfg.max_speed_factor * np.maximum(self._v0, 1e-3)
        if self.compiled:
            self._pos, self._vel = self._compiled_substeps(env, k, h, vmax)
            self._handle_goals()
            return self._pos.copy(), self._vel.copy()
        for _ in range(k):
            acc = self._acceleration(self._pos, self._vel, env, h)
            v = self._vel + h * acc
            v *= np.minimum(1.0, vmax / np.maximum(norm2(v), _EPS))[:, None]
            x = self._pos + h * v
            if cfg.resolve_overlaps:
                x = self._project(x, env)
            v = (x - self._pos) / h
            self._vel = v * np.minimum(1.0, vmax / np.maximum(norm2(v), _EPS))[:, None]
            self._pos = x
        self._handle_goals()
        return self._pos.copy(), self._vel.copy()

    # -- internals -------------------------------------------------------------------------
    def _environment(self, ctx: CrowdContext) -> dict:
        """Everything but the model's own pedestrians, frozen over one crowd step."""
        positions = np.asarray(ctx.positions, dtype=float)
        own = np.zeros(positions.shape[0], dtype=bool)
        own[self.indices[self.indices < own.shape[0]]] = True
        others = (~own) & np.isfinite(positions).all(axis=1)
        o_pos = positions[others]
        o_rad = np.asarray(ctx.radii, dtype=float)[others]
        env = {
            "o_pos": o_pos,
            "o_vel": finite_or_zero(np.asarray(ctx.velocities, dtype=float)[others]),
            "o_rad": o_rad,
            "walls": np.asarray(ctx.walls, dtype=float).reshape(-1, 2, 2),
            "circles": np.asarray(ctx.circles, dtype=float).reshape(-1, 3),
            "robot": None,
            # Constant over the step: radii of own + other pedestrians, pair sums, the diagonal.
            "all_rad": np.concatenate([self.radii, o_rad]),
            "rsum_own": self.radii[:, None] + self.radii[None, :],
        }
        if ctx.robot_visible:
            seg = np.asarray(ctx.robot_segment, dtype=float).reshape(2, 2)
            if np.isfinite(seg).all():
                rv = np.asarray(ctx.robot_velocity, dtype=float).reshape(-1)[:2]
                env["robot"] = (seg, float(ctx.robot_radius_m), finite_or_zero(rv))
        return env

    def _compiled_substeps(
        self, env: dict, k: int, h: float, vmax: np.ndarray
    ) -> Tuple[np.ndarray, np.ndarray]:
        """The ``k`` sub-steps of :meth:`step` in :func:`sim.crowd.kernels.social_force_substeps`."""
        from sim.crowd.kernels import social_force_substeps

        cfg = self.config
        robot = env["robot"]
        seg, rr, rv = robot if robot is not None else (np.zeros((2, 2)), 0.0, np.zeros(2))
        prm = (
            float(cfg.relaxation_time_s),
            float(cfg.ped_strength_mps2),
            float(cfg.ped_range_m),
            float(cfg.robot_strength_mps2),
            float(cfg.robot_range_m),
            float(cfg.wall_strength_mps2),
            float(cfg.wall_range_m),
            float(cfg.body_stiffness_ps2),
            float(cfg.friction_coeff_pmps),
            math.cos(cfg.fov_half_angle_rad),
            float(cfg.behind_weight),
            float(cfg.evasion_gain),
            float(cfg.right_bias),
            float(cfg.interaction_cutoff_m),
            float(cfg.group_gaze_ps),
            float(cfg.group_attraction_mps2),
            float(cfg.group_vision_half_angle_rad),
        )
        c = np.ascontiguousarray
        return social_force_substeps(
            c(self._pos),
            c(self._vel),
            c(self._goal),
            c(self._v0),
            c(self._arrived),
            c(self.radii),
            c(self.groups),
            c(self._group_size.astype(float)),
            c(env["o_pos"]),
            c(env["o_vel"]),
            c(env["o_rad"]),
            c(env["walls"]),
            c(env["circles"]),
            robot is not None,
            c(seg, dtype=float),
            float(rr),
            c(rv, dtype=float),
            prm,
            cfg.on_goal == "stop",
            bool(cfg.resolve_overlaps),
            int(cfg.overlap_passes),
            k,
            float(h),
            c(vmax, dtype=float),
        )

    def _heading(
        self, pos: np.ndarray, vel: np.ndarray
    ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        to_goal = self._goal - pos
        e, dist = unit(to_goal)
        speed = norm2(vel)
        vdir = vel / np.maximum(speed, _EPS)[:, None]
        heading = np.where((speed > 0.1)[:, None], vdir, e)
        return e, dist, heading

    def _acceleration(self, pos, vel, env, h) -> np.ndarray:
        cfg = self.config
        fric_cap = 0.5 / h
        e, gdist, heading = self._heading(pos, vel)
        # "stop": slow down over the last metre so as not to oscillate around the goal.
        v_des = self._v0
        if cfg.on_goal == "stop":
            v_des = v_des * np.minimum(np.maximum(gdist / 1.0, 0.0), 1.0)
        v_des = np.where(self._arrived, 0.0, v_des)
        acc = relaxation(v_des, e, vel, cfg.relaxation_time_s)

        # Pedestrians: own group plus the others from the context (pairs within the cut-off).
        o_pos = env["o_pos"]
        if o_pos.shape[0]:
            all_pos = np.concatenate([pos, o_pos])
            all_vel = np.concatenate([vel, env["o_vel"]])
        else:
            all_pos, all_vel = pos, vel
        d = pos[:, None, :] - all_pos[None, :, :]
        dist = norm2(d)
        s = dist - self.radii[:, None] - env["all_rad"][None, :]
        mask = s < cfg.interaction_cutoff_m
        np.fill_diagonal(mask, False)
        rows, cols = np.nonzero(mask)
        nrm, _ = unit(d[rows, cols], dist[rows, cols])
        groups = [
            (
                rows,
                s[rows, cols],
                nrm,
                all_vel[cols] - vel[rows],
                cfg.ped_strength_mps2,
                cfg.ped_range_m,
            )
        ]

        # Robot capsule.
        if env["robot"] is not None:
            seg, rr, rv = env["robot"]
            c = closest_on_segment(pos, seg[0], seg[1])
            nrm, dist = unit(pos - c)
            s = dist - self.radii - rr
            rows = np.flatnonzero(s < cfg.interaction_cutoff_m)
            groups.append(
                (
                    rows,
                    s[rows],
                    nrm[rows],
                    rv[None, :] - vel[rows],
                    cfg.robot_strength_mps2,
                    cfg.robot_range_m,
                )
            )

        # Walls (segments) and static circles.
        walls = env["walls"]
        circles = env["circles"]
        if walls.shape[0] or circles.shape[0]:
            c = closest_on_segment(pos[:, None, :], walls[None, :, 0], walls[None, :, 1])
            dw = np.concatenate(
                [pos[:, None, :] - c, pos[:, None, :] - circles[None, :, :2]], axis=1
            )
            ro = np.concatenate([np.zeros(walls.shape[0]), circles[:, 2]])
            dist = norm2(dw)
            s = dist - self.radii[:, None] - ro[None, :]
            rows, cols = np.nonzero(s < cfg.interaction_cutoff_m)
            nrm, _ = unit(dw[rows, cols], dist[rows, cols])
            groups.append(
                (rows, s[rows, cols], nrm, -vel[rows], cfg.wall_strength_mps2, cfg.wall_range_m)
            )
        acc = repulsion(groups, heading, e, cfg, fric_cap, acc)
        if self.n_groups:
            acc += self._group_acceleration(pos, vel, heading)
        return acc

    def _group_acceleration(self, pos, vel, heading) -> np.ndarray:
        """Attraction to the group's centre of mass and the gaze term (module docstring)."""
        cfg = self.config
        g = self.groups
        out = np.zeros_like(pos)
        rows = np.flatnonzero(g >= 0)
        gr = g[rows]
        size = self._group_size.astype(float)
        com_x = np.bincount(gr, pos[rows, 0], minlength=self.n_groups) / size
        com_y = np.bincount(gr, pos[rows, 1], minlength=self.n_groups) / size
        dx = com_x[gr] - pos[rows, 0]
        dy = com_y[gr] - pos[rows, 1]
        dist = np.sqrt(dx * dx + dy * dy)
        ok = dist > _EPS
        safe = np.where(ok, dist, 1.0)
        ux, uy = dx / safe, dy / safe
        # Attraction only outside the (N - 1)/2 m comfort radius around the centre.
        pull = np.where(ok & (dist > 0.5 * (size[gr] - 1.0)), cfg.group_attraction_mps2, 0.0)
        cos_a = np.clip(heading[rows, 0] * ux + heading[rows, 1] * uy, -1.0, 1.0)
        alpha = np.where(
            ok, np.maximum(np.arccos(cos_a) - cfg.group_vision_half_angle_rad, 0.0), 0.0
        )
        out[rows, 0] = pull * ux - cfg.group_gaze_ps * alpha * vel[rows, 0]
        out[rows, 1] = pull * uy - cfg.group_gaze_ps * alpha * vel[rows, 1]
        return out

    def _handle_goals(self) -> None:
        """Per pedestrian without groups; a group turns back or takes a new goal together."""
        if not self.n_groups or self.config.on_goal == "stop":
            super()._handle_goals()
            return
        g = self.groups
        reached = np.linalg.norm(self._goal - self._pos, axis=1) < self.config.goal_tolerance_m
        grouped = g >= 0
        hit = np.zeros(self.n_groups, bool)
        hit[g[grouped & reached]] = True
        reached |= grouped & hit[np.maximum(g, 0)]
        if not np.any(reached):
            return
        self.goals_reached += reached
        if self.config.on_goal == "swap":
            goal = self._goal[reached].copy()
            self._goal[reached] = self._start[reached]
            self._start[reached] = goal
            return
        xmin, ymin, xmax, ymax = self.goal_region
        self._start[reached] = self._goal[reached]
        for i in np.flatnonzero(reached & ~grouped):
            self._goal[i] = self._goal_rngs[i].uniform((xmin, ymin), (xmax, ymax))
        for grp in np.flatnonzero(hit):
            members = np.flatnonzero(g == grp)
            offset = self._goal[members] - self._goal[members].mean(axis=0)
            centre = self._goal_rngs[members[0]].uniform((xmin, ymin), (xmax, ymax))
            self._goal[members] = centre + offset

    def _project(self, x: np.ndarray, env: dict) -> np.ndarray:
        """Remove residual penetration (Jacobi passes over the overlapping pairs only)."""
        n = x.shape[0]
        x = x.copy()
        walls = env["walls"]
        circles = env["circles"]
        o_pos, o_rad = env["o_pos"], env["o_rad"]
        rsum = env["rsum_own"]
        rsum2 = rsum**2
        radii_col = self.radii[:, None]
        # Everything else does not yield (full correction): surface limits, constant per step.
        lims = []
        if o_pos.shape[0]:
            lims.append(radii_col + o_rad[None, :])
        if circles.shape[0]:
            lims.append(radii_col + circles[None, :, 2])
        if walls.shape[0]:
            lims.append(radii_col + np.zeros((1, walls.shape[0])))
        if env["robot"] is not None:
            lims.append(radii_col + np.full((1, 1), env["robot"][1]))
        lims2 = [lim**2 for lim in lims]
        for _ in range(self.config.overlap_passes):
            disp = None
            # Own pedestrians: each side takes half the correction.
            d = x[:, None, :] - x[None, :, :]
            dx = d[..., 0]
            dy = d[..., 1]
            dist2 = dx * dx + dy * dy
            over = dist2 < rsum2
            np.fill_diagonal(over, False)
            rows, cols = np.nonzero(over)
            if rows.shape[0]:
                nrm, dist = unit(d[rows, cols], np.sqrt(dist2[rows, cols]))
                pen = 0.5 * (rsum[rows, cols] - dist)
                disp = np.zeros_like(x)
                disp[:, 0] += np.bincount(rows, pen * nrm[:, 0], minlength=n)
                disp[:, 1] += np.bincount(rows, pen * nrm[:, 1], minlength=n)
            parts = []
            if o_pos.shape[0]:
                parts.append(x[:, None, :] - o_pos[None])
            if circles.shape[0]:
                parts.append(x[:, None, :] - circles[None, :, :2])
            if walls.shape[0]:
                c = closest_on_segment(x[:, None, :], walls[None, :, 0], walls[None, :, 1])
                parts.append(x[:, None, :] - c)
            if env["robot"] is not None:
                seg = env["robot"][0]
                c = closest_on_segment(x, seg[0], seg[1])
                parts.append((x - c)[:, None, :])
            for dd, lim, lim2 in zip(parts, lims, lims2):
                ddx = dd[..., 0]
                ddy = dd[..., 1]
                dd2 = ddx * ddx + ddy * ddy
                over = dd2 < lim2
                if not over.any():
                    continue
                rows, cols = np.nonzero(over)
                nrm, dist = unit(dd[rows, cols], np.sqrt(dd2[rows, cols]))
                pen = np.broadcast_to(lim, over.shape)[rows, cols] - dist
                if disp is None:
                    disp = np.zeros_like(x)
                disp[:, 0] += np.bincount(rows, pen * nrm[:, 0], minlength=n)
                disp[:, 1] += np.bincount(rows, pen * nrm[:, 1], minlength=n)
            if disp is None:
                break
            x += disp
        return x
