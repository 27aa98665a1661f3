"""ORCA core (van den Berg, Guy, Lin, Manocha, "Reciprocal n-body collision avoidance", ISRR 2011):
the half-planes of the truncated velocity obstacles and RVO2's incremental linear programs.

Pure numpy, shared by the ORCA pedestrians (``sim.crowd.orca``) and the ORCA robot policy
(``pipeline.policy.orca``): one definition of the algorithm.  A faithful port of RVO2's
``Agent::computeNewVelocity``:

- ORCA half-planes from the truncated velocity-obstacle cone of each neighbour, built for all
  agent–neighbour pairs at once (cut-off circle / left leg / right leg / already colliding), with a
  per-pair responsibility (½ between reciprocating agents, 1 against anything that does not
  reciprocate);
- per agent, the incremental 2-D linear program (``linearProgram1/2``) that finds the velocity
  closest to the preferred one inside all half-planes and the max-speed disc, with the 3-D
  fallback (``linearProgram3``: minimise the largest violation, static-obstacle lines kept hard)
  when infeasible.  The LP is inherently sequential: a Python loop over agents and lines on plain
  floats (faster than numpy for ~10 lines).

Static obstacles are discs (radius 0 for the closest point of a wall), with their own time horizon.
"""

from __future__ import annotations

import math
from typing import List, Protocol, Tuple

import numpy as np

__all__ = ["OrcaParameters", "orca_velocities"]

_EPS = 1e-5  # RVO_EPSILON


class OrcaParameters(Protocol):
    """What :func:`orca_velocities` reads from a configuration (RVO2's agent parameters)."""

    @property
    def neighbor_dist_m(self) -> float: ...

    @property
    def max_neighbors(self) -> int: ...

    @property
    def time_horizon_s(self) -> float: ...

    @property
    def time_horizon_obst_s(self) -> float: ...

    @property
    def safety_margin_m(self) -> float: ...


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
    cfg: OrcaParameters,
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
