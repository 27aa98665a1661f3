"""Compiled ORCA: :func:`crowd_models.orca.orca_velocities` (half-planes, RVO2's linear
programs) on the neighbours of :class:`sim.crowd.orca.OrcaMotion`, one loop per agent."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim.crowd.kernels.geometry import closest_point

__all__ = ["orca_step_velocities"]

_RVO_EPS = 1e-5  # crowd_models.orca._EPS (RVO_EPSILON)


@njit(cache=True)
def _det(ax, ay, bx, by):
    return ax * by - ay * bx


@njit(cache=True)
def _lp1(lines, no, radius, ox, oy, direction_opt):
    """RVO2's linearProgram1 on line ``no``; (ok, x, y)."""
    px, py, dx, dy = lines[no, 0], lines[no, 1], lines[no, 2], lines[no, 3]
    dot = px * dx + py * dy
    disc = dot * dot + radius * radius - (px * px + py * py)
    if disc < 0.0:
        return False, 0.0, 0.0
    sq = math.sqrt(disc)
    t_left = -dot - sq
    t_right = -dot + sq
    for i in range(no):
        qx, qy, ex, ey = lines[i, 0], lines[i, 1], lines[i, 2], lines[i, 3]
        denom = _det(dx, dy, ex, ey)
        numer = _det(ex, ey, px - qx, py - qy)
        if abs(denom) <= _RVO_EPS:
            if numer < 0.0:
                return False, 0.0, 0.0
            continue
        t = numer / denom
        if denom >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return False, 0.0, 0.0
    if direction_opt:
        t = t_right if ox * dx + oy * dy > 0.0 else t_left
    else:
        t = min(max(dx * (ox - px) + dy * (oy - py), t_left), t_right)
    return True, px + t * dx, py + t * dy


@njit(cache=True)
def _lp2(lines, n_lines, radius, ox, oy, direction_opt):
    """RVO2's linearProgram2 on the first ``n_lines`` lines; (failed line or n_lines, x, y)."""
    if direction_opt:
        rx = ox * radius
        ry = oy * radius
    elif ox * ox + oy * oy > radius * radius:
        nrm = math.hypot(ox, oy)
        rx = ox / nrm * radius
        ry = oy / nrm * radius
    else:
        rx = ox
        ry = oy
    for i in range(n_lines):
        if _det(lines[i, 2], lines[i, 3], lines[i, 0] - rx, lines[i, 1] - ry) > 0.0:
            ok, nx, ny = _lp1(lines, i, radius, ox, oy, direction_opt)
            if not ok:
                return i, rx, ry
            rx = nx
            ry = ny
    return n_lines, rx, ry


@njit(cache=True)
def _lp3(lines, n_lines, n_obst, begin, radius, rx, ry, proj):
    """RVO2's linearProgram3 (minimise the largest violation; obstacle lines kept hard)."""
    distance = 0.0
    for i in range(begin, n_lines):
        px, py, dx, dy = lines[i, 0], lines[i, 1], lines[i, 2], lines[i, 3]
        if _det(dx, dy, px - rx, py - ry) > distance:
            n_proj = n_obst
            proj[:n_obst] = lines[:n_obst]
            for j in range(n_obst, i):
                qx, qy, ex, ey = lines[j, 0], lines[j, 1], lines[j, 2], lines[j, 3]
                determinant = _det(dx, dy, ex, ey)
                if abs(determinant) <= _RVO_EPS:
                    if dx * ex + dy * ey > 0.0:
                        continue
                    lx = 0.5 * (px + qx)
                    ly = 0.5 * (py + qy)
                else:
                    s = _det(ex, ey, px - qx, py - qy) / determinant
                    lx = px + s * dx
                    ly = py + s * dy
                ux = ex - dx
                uy = ey - dy
                nrm = math.hypot(ux, uy)
                if nrm <= 0.0:
                    continue
                proj[n_proj, 0] = lx
                proj[n_proj, 1] = ly
                proj[n_proj, 2] = ux / nrm
                proj[n_proj, 3] = uy / nrm
                n_proj += 1
            fail, nx, ny = _lp2(proj, n_proj, radius, -dy, dx, True)
            if fail >= n_proj:
                rx = nx
                ry = ny
            distance = _det(dx, dy, px - rx, py - ry)
    return rx, ry


@njit(cache=True)
def _orca_line(px, py, vx, vy, r, qx, qy, wvx, wvy, qr, resp, inv_tau, inv_dt, out, row):
    """``_orca_lines`` for one pair: the half-plane's point and direction into ``out[row]``."""
    rx = qx - px
    ry = qy - py
    rvx = vx - wvx
    rvy = vy - wvy
    dist_sq = rx * rx + ry * ry
    comb_r = r + qr
    comb_r_sq = comb_r * comb_r
    if dist_sq <= comb_r_sq:  # already colliding: get out within one time step
        wcx = rvx - inv_dt * rx
        wcy = rvy - inv_dt * ry
        wcl = math.sqrt(max(wcx * wcx + wcy * wcy, 1e-18))
        ucx = wcx / wcl
        ucy = wcy / wcl
        dirx = ucy
        diry = -ucx
        f = comb_r * inv_dt - wcl
        ux = f * ucx
        uy = f * ucy
    else:
        wx = rvx - inv_tau * rx
        wy = rvy - inv_tau * ry
        w_len_sq = wx * wx + wy * wy
        dot1 = wx * rx + wy * ry
        if dot1 < 0.0 and dot1 * dot1 > comb_r_sq * w_len_sq:  # cut-off circle
            w_len = math.sqrt(max(w_len_sq, 1e-18))
            uwx = wx / w_len
            uwy = wy / w_len
            dirx = uwy
            diry = -uwx
            f = comb_r * inv_tau - w_len
            ux = f * uwx
            uy = f * uwy
        else:  # legs
            leg = math.sqrt(max(dist_sq - comb_r_sq, 0.0))
            ds = max(dist_sq, 1e-18)
            if _det(rx, ry, wx, wy) > 0.0:
                dirx = (rx * leg - ry * comb_r) / ds
                diry = (rx * comb_r + ry * leg) / ds
            else:
                dirx = -(rx * leg + ry * comb_r) / ds
                diry = -(-rx * comb_r + ry * leg) / ds
            f = rvx * dirx + rvy * diry
            ux = f * dirx - rvx
            uy = f * diry - rvy
    out[row, 0] = vx + resp * ux
    out[row, 1] = vy + resp * uy
    out[row, 2] = dirx
    out[row, 3] = diry


@njit(cache=True)
def orca_step_velocities(
    pos,
    vel,
    radii,
    pref,
    vmax,
    cand_pos,
    cand_vel,
    cand_rad,
    cand_resp,
    n_own,
    circles,
    walls,
    margin,
    neighbor_dist,
    max_neighbors,
    inv_tau,
    inv_tau_obst,
    horizon_obst,
    inv_dt,
):
    """New velocities (N, 2) of ``OrcaMotion``: neighbour search, half-planes, linear programs.

    Candidates (K,) are shared by all agents (the first ``n_own`` are the agents themselves, not
    their own neighbours); statics are the ``circles`` (C, 3) then the closest point of each wall
    (W, 2, 2).  Same as ``orca_velocities`` on the arrays ``OrcaMotion._neighbours`` builds.
    """
    n = pos.shape[0]
    kc = cand_pos.shape[0]
    nc = circles.shape[0]
    ns = nc + walls.shape[0]
    out = np.zeros((n, 2))
    lines = np.empty((ns + max_neighbors, 4))
    proj = np.empty((ns + max_neighbors, 4))
    s_pos = np.empty((ns, 2))
    s_rad = np.empty(ns)
    s_d = np.empty(ns)
    s_idx = np.empty(ns, np.int64)
    a_d = np.empty(kc)
    a_idx = np.empty(kc, np.int64)
    for i in range(n):
        px, py = pos[i, 0], pos[i, 1]
        r = radii[i] + margin
        # Static obstacles within reach, nearest first (ties by index).
        n_st = 0
        for j in range(ns):
            if j < nc:
                qx, qy, qr = circles[j, 0], circles[j, 1], circles[j, 2]
            else:
                jw = j - nc
                qx, qy = closest_point(
                    px, py, walls[jw, 0, 0], walls[jw, 0, 1], walls[jw, 1, 0], walls[jw, 1, 1]
                )
                qr = 0.0
            if not (math.isfinite(qx) and math.isfinite(qy)):
                continue
            dx = qx - px
            dy = qy - py
            d = math.sqrt(dx * dx + dy * dy) - qr
            if not d < horizon_obst * vmax[i] + radii[i]:
                continue
            k = n_st
            while k > 0 and s_d[k - 1] > d:  # insertion: stable
                s_d[k] = s_d[k - 1]
                s_idx[k] = s_idx[k - 1]
                k -= 1
            s_d[k] = d
            s_idx[k] = j
            s_pos[j, 0] = qx
            s_pos[j, 1] = qy
            s_rad[j] = qr
            n_st += 1
        for k in range(n_st):
            j = s_idx[k]
            _orca_line(
                px,
                py,
                vel[i, 0],
                vel[i, 1],
                r,
                s_pos[j, 0],
                s_pos[j, 1],
                0.0,
                0.0,
                s_rad[j],
                1.0,
                inv_tau_obst,
                inv_dt,
                lines,
                k,
            )
        # The max_neighbors nearest dynamic neighbours, nearest first (ties by index).
        n_dyn = 0
        for j in range(kc):
            if j == i and j < n_own:
                continue
            qx, qy = cand_pos[j, 0], cand_pos[j, 1]
            if not (math.isfinite(qx) and math.isfinite(qy)):
                continue
            dx = qx - px
            dy = qy - py
            d = math.sqrt(dx * dx + dy * dy) - cand_rad[j]
            if not d < neighbor_dist:
                continue
            k = n_dyn
            while k > 0 and a_d[k - 1] > d:
                a_d[k] = a_d[k - 1]
                a_idx[k] = a_idx[k - 1]
                k -= 1
            a_d[k] = d
            a_idx[k] = j
            n_dyn += 1
        n_dyn = min(n_dyn, max_neighbors)
        for k in range(n_dyn):
            j = a_idx[k]
            _orca_line(
                px,
                py,
                vel[i, 0],
                vel[i, 1],
                r,
                cand_pos[j, 0],
                cand_pos[j, 1],
                cand_vel[j, 0],
                cand_vel[j, 1],
                cand_rad[j],
                cand_resp[j],
                inv_tau,
                inv_dt,
                lines,
                n_st + k,
            )
        n_lines = n_st + n_dyn
        fail, rx, ry = _lp2(lines, n_lines, vmax[i], pref[i, 0], pref[i, 1], False)
        if fail < n_lines:
            rx, ry = _lp3(lines, n_lines, n_st, fail, vmax[i], rx, ry, proj)
        out[i, 0] = rx
        out[i, 1] = ry
    return out
