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

On reaching its goal (within ``goal_tolerance_m``) a pedestrian ``stop``s (desired speed 0, still
pushed by others), picks a ``new_goal`` uniformly in ``goal_region`` (from the model's Generator),
or ``swap``s start and goal (walks back and forth: a continuous crowd).

Groups (Moussaïd et al. 2010) are not modelled.  ``ctx.robot_velocity`` is read as the robot's
world-frame linear velocity (first two components); its rotation is ignored for friction.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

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


def _repulsion(
    groups,
    heading: np.ndarray,
    desired: np.ndarray,
    cfg: SocialForceConfig,
    fric_cap: float,
    out: np.ndarray,
) -> np.ndarray:
    """Add social + body + friction accelerations over interacting pairs to ``out`` (n, 2).

    ``groups`` is a list of ``(rows, s, n, dv, strength, range)``, pairs flat per group: ``rows``
    (M,) the pedestrian each pair acts on, ``s`` (M,) surface distances, ``n`` (M, 2) unit normals
    away from the other body, ``dv`` (M, 2) the other's velocity minus the pedestrian's;
    ``heading`` / ``desired`` (n, 2) unit vectors per pedestrian.  The per-pair arithmetic runs
    once over all groups; each group's sum is then added in turn (group order kept).
    """
    groups = [g for g in groups if g[0].shape[0]]
    if not groups:
        return out
    if len(groups) == 1:
        rows, s, n, dv, strength, rng_m = groups[0]
    else:
        rows = np.concatenate([g[0] for g in groups])
        s = np.concatenate([g[1] for g in groups])
        n = np.concatenate([g[2] for g in groups])
        dv = np.concatenate([g[3] for g in groups])
        strength = np.concatenate([np.full(g[0].shape[0], float(g[4])) for g in groups])
        rng_m = np.concatenate([np.full(g[0].shape[0], float(g[5])) for g in groups])
    hd = heading[rows]
    de = desired[rows]
    nx, ny = n[:, 0], n[:, 1]
    # Visual field: cos of the angle between own heading and the direction to the other (-n).
    cos_phi = -(nx * hd[:, 0] + ny * hd[:, 1])
    w = np.where(cos_phi >= math.cos(cfg.fov_half_angle_rad), 1.0, cfg.behind_weight)
    pen = np.maximum(-s, 0.0)
    social = w * strength * np.exp(-np.maximum(s, -rng_m) / rng_m)
    mag_n = social + cfg.body_stiffness_ps2 * pen
    # Tangent t = (-ny, nx): sliding friction (HFV 2000) and the side-step (own addition).
    gain = np.minimum(cfg.friction_coeff_pmps * pen, fric_cap)
    mag_t = gain * (-dv[:, 0] * ny + dv[:, 1] * nx)
    if cfg.evasion_gain > 0.0:
        # Side-step around what lies ahead on the desired path; ties go to the right.
        dex, dey = de[:, 0], de[:, 1]
        t_de = -ny * dex + nx * dey
        t_right = -ny * dey - nx * dex
        sign = np.where(t_de + cfg.right_bias * t_right >= 0.0, 1.0, -1.0)
        ahead = np.maximum(-(nx * dex + ny * dey), 0.0)
        mag_t = mag_t + cfg.evasion_gain * social * ahead * sign
    ax = mag_n * nx - mag_t * ny
    ay = mag_n * ny + mag_t * nx
    n_rows = out.shape[0]
    i0 = 0
    for g in groups:
        i1 = i0 + g[0].shape[0]
        out[:, 0] += np.bincount(g[0], ax[i0:i1], minlength=n_rows)
        out[:, 1] += np.bincount(g[0], ay[i0:i1], minlength=n_rows)
        i0 = i1
    return out


def _norm2(d: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis of (..., 2) offsets (bitwise as ``np.linalg.norm``)."""
    dx = d[..., 0]
    dy = d[..., 1]
    return np.sqrt(dx * dx + dy * dy)


def _unit(d: np.ndarray, dist: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Unit vectors of ``d`` (..., 2) and their norms (``dist``: the norms, if already known)."""
    if dist is None:
        dist = _norm2(d)
    ok = dist > _EPS
    safe = np.where(ok, dist, 1.0)
    n = d / safe[..., None]
    # Coincident centres: push along +x (deterministic) rather than NaN.
    if not ok.all():
        n[~ok] = (1.0, 0.0)
    return n, dist


def _finite_or_zero(a: np.ndarray) -> np.ndarray:
    """``np.nan_to_num(a)`` (a copy), skipping the work when everything is finite."""
    return a.copy() if np.isfinite(a).all() else np.nan_to_num(a)


def _closest_on_segment(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``geometry.closest_point_on_segment`` for float arrays (same arithmetic, fewer calls)."""
    ab = b - a
    abx = ab[..., 0]
    aby = ab[..., 1]
    pa = points - a
    denom = abx * abx + aby * aby
    t = (pa[..., 0] * abx + pa[..., 1] * aby) / np.maximum(denom, 1e-12)
    t = np.minimum(np.maximum(np.where(denom > 1e-12, t, 0.0), 0.0), 1.0)
    return a + t[..., None] * ab


class SocialForceMotion(GoalSeekingCrowd):
    """Social-force pedestrians (MotionModel).  See the module docstring for the model."""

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
        for _ in range(k):
            acc = self._acceleration(self._pos, self._vel, env, h)
            v = self._vel + h * acc
            v *= np.minimum(1.0, vmax / np.maximum(_norm2(v), _EPS))[:, None]
            x = self._pos + h * v
            if cfg.resolve_overlaps:
                x = self._project(x, env)
            v = (x - self._pos) / h
            self._vel = v * np.minimum(1.0, vmax / np.maximum(_norm2(v), _EPS))[:, None]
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
            "o_vel": _finite_or_zero(np.asarray(ctx.velocities, dtype=float)[others]),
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
                env["robot"] = (seg, float(ctx.robot_radius_m), _finite_or_zero(rv))
        return env

    def _heading(
        self, pos: np.ndarray, vel: np.ndarray
    ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        to_goal = self._goal - pos
        e, dist = _unit(to_goal)
        speed = _norm2(vel)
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
        acc = (v_des[:, None] * e - vel) / cfg.relaxation_time_s

        # Pedestrians: own group plus the others from the context (pairs within the cut-off).
        o_pos = env["o_pos"]
        if o_pos.shape[0]:
            all_pos = np.concatenate([pos, o_pos])
            all_vel = np.concatenate([vel, env["o_vel"]])
        else:
            all_pos, all_vel = pos, vel
        d = pos[:, None, :] - all_pos[None, :, :]
        dist = _norm2(d)
        s = dist - self.radii[:, None] - env["all_rad"][None, :]
        mask = s < cfg.interaction_cutoff_m
        np.fill_diagonal(mask, False)
        rows, cols = np.nonzero(mask)
        nrm, _ = _unit(d[rows, cols], dist[rows, cols])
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
            c = _closest_on_segment(pos, seg[0], seg[1])
            nrm, dist = _unit(pos - c)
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
            c = _closest_on_segment(pos[:, None, :], walls[None, :, 0], walls[None, :, 1])
            dw = np.concatenate(
                [pos[:, None, :] - c, pos[:, None, :] - circles[None, :, :2]], axis=1
            )
            ro = np.concatenate([np.zeros(walls.shape[0]), circles[:, 2]])
            dist = _norm2(dw)
            s = dist - self.radii[:, None] - ro[None, :]
            rows, cols = np.nonzero(s < cfg.interaction_cutoff_m)
            nrm, _ = _unit(dw[rows, cols], dist[rows, cols])
            groups.append(
                (rows, s[rows, cols], nrm, -vel[rows], cfg.wall_strength_mps2, cfg.wall_range_m)
            )
        return _repulsion(groups, heading, e, cfg, fric_cap, acc)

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
                nrm, dist = _unit(d[rows, cols], np.sqrt(dist2[rows, cols]))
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
                c = _closest_on_segment(x[:, None, :], walls[None, :, 0], walls[None, :, 1])
                parts.append(x[:, None, :] - c)
            if env["robot"] is not None:
                seg = env["robot"][0]
                c = _closest_on_segment(x, seg[0], seg[1])
                parts.append((x - c)[:, None, :])
            for dd, lim, lim2 in zip(parts, lims, lims2):
                ddx = dd[..., 0]
                ddy = dd[..., 1]
                dd2 = ddx * ddx + ddy * ddy
                over = dd2 < lim2
                if not over.any():
                    continue
                rows, cols = np.nonzero(over)
                nrm, dist = _unit(dd[rows, cols], np.sqrt(dd2[rows, cols]))
                pen = np.broadcast_to(lim, over.shape)[rows, cols] - dist
                if disp is None:
                    disp = np.zeros_like(x)
                disp[:, 0] += np.bincount(rows, pen * nrm[:, 0], minlength=n)
                disp[:, 1] += np.bincount(rows, pen * nrm[:, 1], minlength=n)
            if disp is None:
                break
            x += disp
        return x
