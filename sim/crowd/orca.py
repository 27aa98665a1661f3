"""ORCA pedestrians: Optimal Reciprocal Collision Avoidance (van den Berg, Guy, Lin, Manocha,
"Reciprocal n-body collision avoidance", Robotics Research, ISRR 2011), own numpy/Python port.

Why our own: the registry's only working prebuilt wheel, ``pyrvo`` 0.4.3 (RVO2 bindings), installs
and runs, but hard-depends on ``ir-sim`` (a whole robot simulator with matplotlib, shapely, loguru,
imageio, ...) and is a single-author release; ``rvo2`` / ``pyrvo2-*`` ship no wheel (the
Cython bindings of CrowdNav must be compiled — the installation pain users report).  This module
ports RVO2's ``Agent::computeNewVelocity`` faithfully:

- ORCA half-planes from the truncated velocity-obstacle cone of each neighbour, built for all
  agent–neighbour pairs at once in numpy (cut-off circle / left leg / right leg / already
  colliding cases, responsibility ½ between ORCA agents and 1 against everything that does not
  reciprocate: other models' pedestrians, the robot, static obstacles);
- per agent, RVO2's incremental 2-D linear program (``linearProgram1/2``) that finds the velocity
  closest to the preferred one inside all half-planes and the max-speed disc, with the 3-D
  fallback (``linearProgram3``: minimise the largest violation, static-obstacle lines kept hard)
  when infeasible.  The LP is inherently sequential: a Python loop over agents and lines on
  plain floats (faster than numpy for ~10 lines).

Approximations (documented): the robot capsule is three discs of the capsule radius along its
axis (≤ 2.5 cm under the true outline for Qolo); static circles are discs and walls the closest
point of each segment (a disc of radius 0), both with ``time_horizon_obst_s`` — RVO2's exact
polygon obstacles are not ported.  The robot velocity is read as world-frame (vx, vy).

A perfectly symmetric start (people exactly evenly spaced on a circle) can still deadlock, as in
RVO2 itself: the spawner's jitter (CrowdNav's ±0.5 m) avoids it.

Velocities are recomputed every ``update_period_s`` (RVO2's time step; CrowdNav uses 0.25 s) and
held in between; positions integrate every crowd step.  Defaults (CrowdNav's RVO2 setup):
neighbour distance 10 m, 10 neighbours, time horizons 5 s, max speed = preferred speed 1 m/s,
radius 0.3 m with a 0.01 m safety margin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Tuple

import numpy as np

from sim.crowd.geometry import closest_point_on_segment
from sim.crowd.goal_seeking import GoalSeekingCrowd
from sim.pedestrians import CrowdContext

__all__ = ["OrcaConfig", "OrcaMotion", "orca_velocities"]

_EPS = 1e-5  # RVO_EPSILON


@dataclass(frozen=True)
class OrcaConfig:
    """ORCA parameters (RVO2 / CrowdNav defaults)."""

    preferred_speed_mps: float = 1.0
    max_speed_factor: float = 1.0
    neighbor_dist_m: float = 10.0
    max_neighbors: int = 10
    time_horizon_s: float = 5.0
    time_horizon_obst_s: float = 5.0
    safety_margin_m: float = 0.01
    update_period_s: float = 0.1
    robot_discs: int = 3
    goal_tolerance_m: float = 0.3
    on_goal: str = "stop"
    # RVO2's examples perturb preferred velocities "a little to avoid deadlocks due to perfect
    # symmetry" (uniform direction, magnitude up to 1e-4); drawn from the model's Generator.
    pref_velocity_perturbation_mps: float = 1e-4

    def __post_init__(self) -> None:
        if self.on_goal not in ("stop", "new_goal", "swap"):
            raise ValueError(f"OrcaConfig.on_goal: {self.on_goal!r}; expected stop, new_goal, swap")
        for name in (
            "time_horizon_s",
            "time_horizon_obst_s",
            "update_period_s",
            "preferred_speed_mps",
            "max_speed_factor",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"OrcaConfig.{name} must be > 0")
        if self.max_neighbors < 0 or self.robot_discs < 1:
            raise ValueError("OrcaConfig: max_neighbors >= 0 and robot_discs >= 1 required")


# -- RVO2 linear programs (plain floats) ------------------------------------------------------
def _det(ax, ay, bx, by):
    return ax * by - ay * bx


def _lp1(lines, no, radius, opt, direction_opt):
    px, py, dx, dy = lines[no]
    dot = px * dx + py * dy
    disc = dot * dot + radius * radius - (px * px + py * py)
    if disc < 0.0:
        return None
    sq = math.sqrt(disc)
    t_left, t_right = -dot - sq, -dot + sq
    for i in range(no):
        qx, qy, ex, ey = lines[i]
        denom = _det(dx, dy, ex, ey)
        numer = _det(ex, ey, px - qx, py - qy)
        if abs(denom) <= _EPS:
            if numer < 0.0:
                return None
            continue
        t = numer / denom
        if denom >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return None
    ox, oy = opt
    if direction_opt:
        t = t_right if ox * dx + oy * dy > 0.0 else t_left
    else:
        t = min(max(dx * (ox - px) + dy * (oy - py), t_left), t_right)
    return (px + t * dx, py + t * dy)


def _lp2(lines, radius, opt, direction_opt):
    ox, oy = opt
    if direction_opt:
        result = (ox * radius, oy * radius)
    elif ox * ox + oy * oy > radius * radius:
        n = math.hypot(ox, oy)
        result = (ox / n * radius, oy / n * radius)
    else:
        result = (ox, oy)
    for i, (px, py, dx, dy) in enumerate(lines):
        if _det(dx, dy, px - result[0], py - result[1]) > 0.0:
            new = _lp1(lines, i, radius, opt, direction_opt)
            if new is None:
                return i, result
            result = new
    return len(lines), result


def _lp3(lines, n_obst, begin, radius, result):
    distance = 0.0
    for i in range(begin, len(lines)):
        px, py, dx, dy = lines[i]
        if _det(dx, dy, px - result[0], py - result[1]) > distance:
            proj = list(lines[:n_obst])
            for j in range(n_obst, i):
                qx, qy, ex, ey = lines[j]
                determinant = _det(dx, dy, ex, ey)
                if abs(determinant) <= _EPS:
                    if dx * ex + dy * ey > 0.0:
                        continue
                    lx, ly = 0.5 * (px + qx), 0.5 * (py + qy)
                else:
                    s = _det(ex, ey, px - qx, py - qy) / determinant
                    lx, ly = px + s * dx, py + s * dy
                ux, uy = ex - dx, ey - dy
                n = math.hypot(ux, uy)
                if n <= 0.0:
                    continue
                proj.append((lx, ly, ux / n, uy / n))
            fail, new = _lp2(proj, radius, (-dy, dx), True)
            if fail >= len(proj):
                result = new
            distance = _det(dx, dy, px - result[0], py - result[1])
    return result


# -- ORCA lines for all pairs (numpy) ---------------------------------------------------------
def _orca_lines(pos, vel, radii, n_pos, n_vel, n_rad, resp, inv_tau, inv_dt):
    """Half-plane points and directions (N, K, 2) of RVO2's ``computeNewVelocity``."""
    rel_pos = n_pos - pos[:, None, :]
    rel_vel = vel[:, None, :] - n_vel
    dist_sq = np.sum(rel_pos**2, axis=-1)
    comb_r = radii[:, None] + n_rad
    comb_r_sq = comb_r**2
    inv_tau = np.broadcast_to(inv_tau, dist_sq.shape)

    w = rel_vel - inv_tau[..., None] * rel_pos
    w_len_sq = np.sum(w**2, axis=-1)
    dot1 = np.sum(w * rel_pos, axis=-1)
    cutoff = (dot1 < 0.0) & (dot1**2 > comb_r_sq * w_len_sq)
    w_len = np.sqrt(np.maximum(w_len_sq, 1e-18))
    unit_w = w / w_len[..., None]
    dir_cut = np.stack([unit_w[..., 1], -unit_w[..., 0]], axis=-1)
    u_cut = (comb_r * inv_tau - w_len)[..., None] * unit_w

    leg = np.sqrt(np.maximum(dist_sq - comb_r_sq, 0.0))
    left = _det(rel_pos[..., 0], rel_pos[..., 1], w[..., 0], w[..., 1]) > 0.0
    rx, ry = rel_pos[..., 0], rel_pos[..., 1]
    ds = np.maximum(dist_sq, 1e-18)
    dir_left = np.stack([rx * leg - ry * comb_r, rx * comb_r + ry * leg], axis=-1) / ds[..., None]
    dir_right = -np.stack([rx * leg + ry * comb_r, -rx * comb_r + ry * leg], axis=-1)
    dir_right = dir_right / ds[..., None]
    dir_leg = np.where(left[..., None], dir_left, dir_right)
    u_leg = np.sum(rel_vel * dir_leg, axis=-1)[..., None] * dir_leg - rel_vel

    # Already colliding: get out within one time step.
    w_c = rel_vel - inv_dt * rel_pos
    w_c_len = np.sqrt(np.maximum(np.sum(w_c**2, axis=-1), 1e-18))
    unit_c = w_c / w_c_len[..., None]
    dir_col = np.stack([unit_c[..., 1], -unit_c[..., 0]], axis=-1)
    u_col = (comb_r * inv_dt - w_c_len)[..., None] * unit_c

    colliding = (dist_sq <= comb_r_sq)[..., None]
    cut = cutoff[..., None]
    direction = np.where(colliding, dir_col, np.where(cut, dir_cut, dir_leg))
    u = np.where(colliding, u_col, np.where(cut, u_cut, u_leg))
    point = vel[:, None, :] + resp[..., None] * u
    return point, direction


def orca_velocities(
    pos: np.ndarray,
    vel: np.ndarray,
    radii: np.ndarray,
    pref_vel: np.ndarray,
    max_speed: np.ndarray,
    agents: Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    statics: Tuple[np.ndarray, np.ndarray],
    cfg: OrcaConfig,
    dt_s: float,
) -> np.ndarray:
    """New velocities (N, 2) of N ORCA agents.

    ``agents`` = (positions (N, K, 2), velocities (N, K, 2), radii (N, K), responsibility (N, K))
    of dynamic neighbours per agent (NaN position = no neighbour); ``statics`` = (positions (N, S,
    2), radii (N, S)) of static obstacle discs per agent.
    """
    n = pos.shape[0]
    a_pos, a_vel, a_rad, a_resp = agents
    s_pos, s_rad = statics
    out = np.zeros((n, 2))
    if n == 0:
        return out
    inv_dt = 1.0 / dt_s
    a_valid = np.all(np.isfinite(a_pos), axis=-1)
    a_pos = np.where(a_valid[..., None], a_pos, 0.0)
    d_a = np.linalg.norm(a_pos - pos[:, None, :], axis=-1) - a_rad
    a_valid &= d_a < cfg.neighbor_dist_m
    s_valid = np.all(np.isfinite(s_pos), axis=-1)
    s_pos = np.where(s_valid[..., None], s_pos, 0.0)
    d_s = np.linalg.norm(s_pos - pos[:, None, :], axis=-1) - s_rad
    s_valid &= d_s < cfg.time_horizon_obst_s * max_speed[:, None] + radii[:, None]

    margin = cfg.safety_margin_m
    ap, ad = _orca_lines(
        pos,
        vel,
        radii + margin,
        a_pos,
        np.nan_to_num(a_vel),
        a_rad,
        a_resp,
        1.0 / cfg.time_horizon_s,
        inv_dt,
    )
    sp, sd = _orca_lines(
        pos,
        vel,
        radii + margin,
        s_pos,
        np.zeros_like(s_pos),
        s_rad,
        np.ones(s_rad.shape),
        1.0 / cfg.time_horizon_obst_s,
        inv_dt,
    )
    # Nearest max_neighbors dynamic neighbours, nearest first (RVO2's k-d tree query).
    order = np.argsort(np.where(a_valid, d_a, np.inf), axis=1)[:, : cfg.max_neighbors]
    s_order = np.argsort(np.where(s_valid, d_s, np.inf), axis=1)
    a_lines = np.concatenate([ap, ad], axis=-1)
    s_lines = np.concatenate([sp, sd], axis=-1)
    for i in range(n):
        st = [tuple(s_lines[i, k]) for k in s_order[i] if s_valid[i, k]]
        dyn = [tuple(a_lines[i, k]) for k in order[i] if a_valid[i, k]]
        lines: List[tuple] = st + dyn
        vmax = float(max_speed[i])
        fail, result = _lp2(lines, vmax, (float(pref_vel[i, 0]), float(pref_vel[i, 1])), False)
        if fail < len(lines):
            result = _lp3(lines, len(st), fail, vmax, result)
        out[i] = result
    return out


class OrcaMotion(GoalSeekingCrowd):
    """ORCA pedestrians (MotionModel).  See the module docstring."""

    def reset(self, rng: np.random.Generator) -> None:
        super().reset(rng)
        self._since_update = np.inf
        # A stream of its own (fixed count per update), independent of the caller's other draws.
        self._perturb_rng = rng.spawn(1)[0]

    def _neighbours(self, ctx: CrowdContext):
        n = self._pos.shape[0]
        p_all = np.asarray(ctx.positions, dtype=float)
        own = np.zeros(p_all.shape[0], dtype=bool)
        own[self.indices[self.indices < own.shape[0]]] = True
        others = (~own) & np.all(np.isfinite(p_all), axis=1)
        cand_pos = [np.broadcast_to(self._pos, (n, n, 2))]
        cand_vel = [np.broadcast_to(self._vel, (n, n, 2))]
        cand_rad = [np.broadcast_to(self.radii + self.config.safety_margin_m, (n, n))]
        cand_resp = [np.full((n, n), 0.5)]
        o_pos = p_all[others]
        if o_pos.shape[0]:
            o_vel = np.nan_to_num(np.asarray(ctx.velocities, dtype=float)[others])
            k = o_pos.shape[0]
            cand_pos.append(np.broadcast_to(o_pos, (n, k, 2)))
            cand_vel.append(np.broadcast_to(o_vel, (n, k, 2)))
            cand_rad.append(np.broadcast_to(np.asarray(ctx.radii, float)[others], (n, k)))
            cand_resp.append(np.ones((n, k)))
        if ctx.robot_visible:
            seg = np.asarray(ctx.robot_segment, dtype=float).reshape(2, 2)
            if np.all(np.isfinite(seg)):
                m = self.config.robot_discs
                f = np.linspace(0.0, 1.0, m) if m > 1 else np.array([0.5])
                discs = seg[0] + f[:, None] * (seg[1] - seg[0])
                rv = np.nan_to_num(np.asarray(ctx.robot_velocity, float).reshape(-1)[:2])
                cand_pos.append(np.broadcast_to(discs, (n, m, 2)))
                cand_vel.append(np.broadcast_to(rv, (n, m, 2)))
                cand_rad.append(np.full((n, m), float(ctx.robot_radius_m)))
                cand_resp.append(np.ones((n, m)))
        a_pos = np.concatenate(cand_pos, axis=1).copy()
        a_pos[np.arange(n), np.arange(n)] = np.nan  # not one's own neighbour
        agents = (
            a_pos,
            np.concatenate(cand_vel, axis=1),
            np.concatenate(cand_rad, axis=1),
            np.concatenate(cand_resp, axis=1),
        )
        s_pos = [np.zeros((n, 0, 2))]
        s_rad = [np.zeros((n, 0))]
        circles = np.asarray(ctx.circles, dtype=float).reshape(-1, 3)
        if circles.shape[0]:
            s_pos.append(np.broadcast_to(circles[:, :2], (n, circles.shape[0], 2)))
            s_rad.append(np.broadcast_to(circles[:, 2], (n, circles.shape[0])))
        walls = np.asarray(ctx.walls, dtype=float).reshape(-1, 2, 2)
        if walls.shape[0]:
            c = closest_point_on_segment(
                self._pos[:, None, :], walls[None, :, 0], walls[None, :, 1]
            )
            s_pos.append(c)
            s_rad.append(np.zeros((n, walls.shape[0])))
        statics = (np.concatenate(s_pos, axis=1), np.concatenate(s_rad, axis=1))
        return agents, statics

    def step(self, ctx: CrowdContext) -> Tuple[np.ndarray, np.ndarray]:
        n = self._pos.shape[0]
        if n == 0:
            return np.zeros((0, 2)), np.zeros((0, 2))
        cfg = self.config
        period = cfg.update_period_s
        if self._since_update >= period - 1e-9 or ctx.dt_s >= period:
            to_goal = self._goal - self._pos
            dist = np.linalg.norm(to_goal, axis=1)
            speed = np.minimum(self._v0, dist / max(period, ctx.dt_s))
            speed = np.where(self._arrived, 0.0, speed)
            pref = to_goal / np.maximum(dist, 1e-12)[:, None] * speed[:, None]
            if cfg.pref_velocity_perturbation_mps > 0.0:
                ang = self._perturb_rng.uniform(0.0, 2.0 * np.pi, n)
                mag = self._perturb_rng.uniform(0.0, cfg.pref_velocity_perturbation_mps, n)
                pref = pref + mag[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
            agents, statics = self._neighbours(ctx)
            vmax = cfg.max_speed_factor * self._v0
            self._vel = orca_velocities(
                self._pos,
                self._vel,
                self.radii,
                pref,
                vmax,
                agents,
                statics,
                cfg,
                max(period, ctx.dt_s),
            )
            self._since_update = 0.0
        self._pos = self._pos + self._vel * ctx.dt_s
        self._since_update += ctx.dt_s
        self._handle_goals()
        return self._pos.copy(), self._vel.copy()
