"""Compiled (numba) kernels of the crowd models' per-step work: social force and ORCA.

Each kernel is a scalar-loop transcription of the numpy reference path
(:mod:`sim.crowd.social_force` with :mod:`crowd_models.social_force`, and
:func:`crowd_models.orca.orca_velocities` with its linear programs), operation for operation and
in the same summation order (``np.bincount`` adds pairs in row-major order onto zero, then each
group's sum is added in turn), so that results are bit-identical wherever the elementary
functions agree (``exp``, ``hypot`` may differ from numpy's by an ulp).  Ties in ORCA's
nearest-neighbour order are broken by index here (numpy's argsort leaves them unspecified).

Compilation is cached on disk (``cache=True``): in ``NUMBA_CACHE_DIR`` if set, else
``~/.cache/qolo/numba`` (``XDG_CACHE_HOME`` honoured), else a per-user folder in the temporary
directory when the home is not writable (a read-only install still runs).  Which path runs is
chosen by ``QOLO_KERNELS`` (:func:`sim.crowd.goal_seeking.use_compiled_kernels`); this module is
imported only when the compiled path is chosen, so loading a configuration imports no numba.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path


def _writable_cache_dir() -> str:
    """First writable of the per-user cache folders (created if missing)."""
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    for cand in (
        Path(xdg) / "qolo" / "numba",
        Path(tempfile.gettempdir()) / f"qolo-numba-{uid}",
    ):
        try:
            cand.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(cand, os.W_OK | os.X_OK):
            return str(cand)
    return ""


# numba reads NUMBA_CACHE_DIR once, when it is first imported: set the default before that.
if not os.environ.get("NUMBA_CACHE_DIR"):
    _dir = _writable_cache_dir()
    if _dir:
        os.environ["NUMBA_CACHE_DIR"] = _dir

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

__all__ = ["social_force_substeps", "orca_step_velocities", "warm_up"]

_EPS = 1e-9  # crowd_models.social_force._EPS
_SEG_EPS = 1e-12  # closest_on_segment's degenerate-segment threshold
_RVO_EPS = 1e-5  # crowd_models.orca._EPS (RVO_EPSILON)


# -- social force -----------------------------------------------------------------------------
@njit(cache=True)
def _closest(px, py, ax, ay, bx, by):
    """``closest_on_segment`` for one point (same arithmetic)."""
    abx = bx - ax
    aby = by - ay
    denom = abx * abx + aby * aby
    t = ((px - ax) * abx + (py - ay) * aby) / max(denom, _SEG_EPS)
    if not denom > _SEG_EPS:
        t = 0.0
    t = min(max(t, 0.0), 1.0)
    return ax + t * abx, ay + t * aby


@njit(cache=True)
def _unit(dx, dy, dist):
    """``unit``: d / |d|, or +x for coincident centres."""
    if dist > _EPS:
        return dx / dist, dy / dist
    return 1.0, 0.0


@njit(cache=True)
def _pair(
    s,
    nx,
    ny,
    dvx,
    dvy,
    hdx,
    hdy,
    dex,
    dey,
    strength,
    rng_m,
    cos_fov,
    behind,
    k_body,
    kappa,
    fric_cap,
    evasion,
    right_bias,
):
    """One pair's acceleration (``repulsion``'s per-pair arithmetic)."""
    cos_phi = -(nx * hdx + ny * hdy)
    w = 1.0 if cos_phi >= cos_fov else behind
    pen = max(-s, 0.0)
    social = w * strength * math.exp(-max(s, -rng_m) / rng_m)
    mag_n = social + k_body * pen
    gain = min(kappa * pen, fric_cap)
    mag_t = gain * (-dvx * ny + dvy * nx)
    if evasion > 0.0:
        t_de = -ny * dex + nx * dey
        t_right = -ny * dey - nx * dex
        sign = 1.0 if t_de + right_bias * t_right >= 0.0 else -1.0
        ahead = max(-(nx * dex + ny * dey), 0.0)
        mag_t = mag_t + evasion * social * ahead * sign
    return mag_n * nx - mag_t * ny, mag_n * ny + mag_t * nx


@njit(cache=True)
def _acceleration(
    pos,
    vel,
    goal,
    v0,
    arrived,
    radii,
    o_pos,
    o_vel,
    o_rad,
    walls,
    circles,
    has_robot,
    robot_seg,
    robot_r,
    robot_v,
    prm,
    stop_mode,
    h,
):
    (
        tau,
        ped_a,
        ped_b,
        rob_a,
        rob_b,
        wall_a,
        wall_b,
        k_body,
        kappa,
        cos_fov,
        behind,
        evasion,
        right_bias,
        cutoff,
    ) = prm
    fric_cap = 0.5 / h
    n = pos.shape[0]
    m = o_pos.shape[0]
    nw = walls.shape[0]
    nc = circles.shape[0]
    acc = np.empty((n, 2))
    e = np.empty((n, 2))
    hd = np.empty((n, 2))
    for i in range(n):
        tx = goal[i, 0] - pos[i, 0]
        ty = goal[i, 1] - pos[i, 1]
        gdist = math.sqrt(tx * tx + ty * ty)
        ex, ey = _unit(tx, ty, gdist)
        e[i, 0] = ex
        e[i, 1] = ey
        vx = vel[i, 0]
        vy = vel[i, 1]
        speed = math.sqrt(vx * vx + vy * vy)
        if speed > 0.1:
            sp = max(speed, _EPS)
            hd[i, 0] = vx / sp
            hd[i, 1] = vy / sp
        else:
            hd[i, 0] = ex
            hd[i, 1] = ey
        v_des = v0[i]
        if stop_mode:
            v_des = v_des * min(max(gdist / 1.0, 0.0), 1.0)
        if arrived[i]:
            v_des = 0.0
        acc[i, 0] = (v_des * ex - vx) / tau
        acc[i, 1] = (v_des * ey - vy) / tau
    # Pedestrians (own, then the others of the context): one group, always present.
    sums = np.zeros((n, 2))
    count = 0
    for i in range(n):
        sx = 0.0
        sy = 0.0
        for j in range(n + m):
            if j == i:
                continue
            if j < n:
                qx, qy, rj, wvx, wvy = pos[j, 0], pos[j, 1], radii[j], vel[j, 0], vel[j, 1]
            else:
                jj = j - n
                qx, qy, rj, wvx, wvy = (
                    o_pos[jj, 0],
                    o_pos[jj, 1],
                    o_rad[jj],
                    o_vel[jj, 0],
                    o_vel[jj, 1],
                )
            dx = pos[i, 0] - qx
            dy = pos[i, 1] - qy
            dist = math.sqrt(dx * dx + dy * dy)
            s = dist - radii[i] - rj
            if not s < cutoff:
                continue
            nx, ny = _unit(dx, dy, dist)
            ax, ay = _pair(
                s,
                nx,
                ny,
                wvx - vel[i, 0],
                wvy - vel[i, 1],
                hd[i, 0],
                hd[i, 1],
                e[i, 0],
                e[i, 1],
                ped_a,
                ped_b,
                cos_fov,
                behind,
                k_body,
                kappa,
                fric_cap,
                evasion,
                right_bias,
            )
            sx += ax
            sy += ay
            count += 1
        sums[i, 0] = sx
        sums[i, 1] = sy
    if count:
        acc += sums
    # Robot capsule.
    if has_robot:
        count = 0
        for i in range(n):
            cx, cy = _closest(
                pos[i, 0],
                pos[i, 1],
                robot_seg[0, 0],
                robot_seg[0, 1],
                robot_seg[1, 0],
                robot_seg[1, 1],
            )
            dx = pos[i, 0] - cx
            dy = pos[i, 1] - cy
            dist = math.sqrt(dx * dx + dy * dy)
            nx, ny = _unit(dx, dy, dist)
            s = dist - radii[i] - robot_r
            sums[i, 0] = 0.0
            sums[i, 1] = 0.0
            if s < cutoff:
                ax, ay = _pair(
                    s,
                    nx,
                    ny,
                    robot_v[0] - vel[i, 0],
                    robot_v[1] - vel[i, 1],
                    hd[i, 0],
                    hd[i, 1],
                    e[i, 0],
                    e[i, 1],
                    rob_a,
                    rob_b,
                    cos_fov,
                    behind,
                    k_body,
                    kappa,
                    fric_cap,
                    evasion,
                    right_bias,
                )
                sums[i, 0] = 0.0 + ax
                sums[i, 1] = 0.0 + ay
                count += 1
        if count:
            acc += sums
    # Walls (closest point of each segment), then static circles.
    if nw + nc:
        count = 0
        for i in range(n):
            sx = 0.0
            sy = 0.0
            for j in range(nw + nc):
                if j < nw:
                    cx, cy = _closest(
                        pos[i, 0],
                        pos[i, 1],
                        walls[j, 0, 0],
                        walls[j, 0, 1],
                        walls[j, 1, 0],
                        walls[j, 1, 1],
                    )
                    ro = 0.0
                else:
                    cx, cy, ro = circles[j - nw, 0], circles[j - nw, 1], circles[j - nw, 2]
                dx = pos[i, 0] - cx
                dy = pos[i, 1] - cy
                dist = math.sqrt(dx * dx + dy * dy)
                s = dist - radii[i] - ro
                if not s < cutoff:
                    continue
                nx, ny = _unit(dx, dy, dist)
                ax, ay = _pair(
                    s,
                    nx,
                    ny,
                    -vel[i, 0],
                    -vel[i, 1],
                    hd[i, 0],
                    hd[i, 1],
                    e[i, 0],
                    e[i, 1],
                    wall_a,
                    wall_b,
                    cos_fov,
                    behind,
                    k_body,
                    kappa,
                    fric_cap,
                    evasion,
                    right_bias,
                )
                sx += ax
                sy += ay
                count += 1
            sums[i, 0] = sx
            sums[i, 1] = sy
        if count:
            acc += sums
    return acc


@njit(cache=True)
def _push_part(dx, dy, lim, sx, sy):
    """Correction of pedestrian i out of one body (full penetration), if overlapping."""
    d2 = dx * dx + dy * dy
    if d2 < lim * lim:
        dist = math.sqrt(d2)
        nx, ny = _unit(dx, dy, dist)
        pen = lim - dist
        return sx + pen * nx, sy + pen * ny, 1
    return sx, sy, 0


@njit(cache=True)
def _project(x0, radii, o_pos, o_rad, walls, circles, has_robot, robot_seg, robot_r, passes):
    """``SocialForceMotion._project``: Jacobi passes over the overlapping pairs."""
    n = x0.shape[0]
    m = o_pos.shape[0]
    nw = walls.shape[0]
    nc = circles.shape[0]
    x = x0.copy()
    disp = np.zeros((n, 2))
    part = np.zeros((n, 2))
    for _ in range(passes):
        any_disp = False
        disp[:] = 0.0
        count = 0
        for i in range(n):
            sx = 0.0
            sy = 0.0
            for j in range(n):
                if j == i:
                    continue
                dx = x[i, 0] - x[j, 0]
                dy = x[i, 1] - x[j, 1]
                d2 = dx * dx + dy * dy
                rs = radii[i] + radii[j]
                if d2 < rs * rs:
                    dist = math.sqrt(d2)
                    nx, ny = _unit(dx, dy, dist)
                    pen = 0.5 * (rs - dist)
                    sx += pen * nx
                    sy += pen * ny
                    count += 1
            part[i, 0] = sx
            part[i, 1] = sy
        if count:
            disp += part
            any_disp = True
        # The others do not yield: other pedestrians, circles, walls, the robot, in that order.
        for kind in range(4):
            if kind == 0:
                nj = m
            elif kind == 1:
                nj = nc
            elif kind == 2:
                nj = nw
            else:
                nj = 1 if has_robot else 0
            if nj == 0:
                continue
            count = 0
            for i in range(n):
                sx = 0.0
                sy = 0.0
                for j in range(nj):
                    if kind == 0:
                        dx = x[i, 0] - o_pos[j, 0]
                        dy = x[i, 1] - o_pos[j, 1]
                        lim = radii[i] + o_rad[j]
                    elif kind == 1:
                        dx = x[i, 0] - circles[j, 0]
                        dy = x[i, 1] - circles[j, 1]
                        lim = radii[i] + circles[j, 2]
                    elif kind == 2:
                        cx, cy = _closest(
                            x[i, 0],
                            x[i, 1],
                            walls[j, 0, 0],
                            walls[j, 0, 1],
                            walls[j, 1, 0],
                            walls[j, 1, 1],
                        )
                        dx = x[i, 0] - cx
                        dy = x[i, 1] - cy
                        lim = radii[i] + 0.0
                    else:
                        cx, cy = _closest(
                            x[i, 0],
                            x[i, 1],
                            robot_seg[0, 0],
                            robot_seg[0, 1],
                            robot_seg[1, 0],
                            robot_seg[1, 1],
                        )
                        dx = x[i, 0] - cx
                        dy = x[i, 1] - cy
                        lim = radii[i] + robot_r
                    sx, sy, c = _push_part(dx, dy, lim, sx, sy)
                    count += c
                part[i, 0] = sx
                part[i, 1] = sy
            if count:
                disp += part
                any_disp = True
        if not any_disp:
            break
        x += disp
    return x


@njit(cache=True)
def _speed_cap(v, vmax):
    for i in range(v.shape[0]):
        sp = math.sqrt(v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1])
        f = min(1.0, vmax[i] / max(sp, _EPS))
        v[i, 0] *= f
        v[i, 1] *= f


@njit(cache=True)
def social_force_substeps(
    pos,
    vel,
    goal,
    v0,
    arrived,
    radii,
    o_pos,
    o_vel,
    o_rad,
    walls,
    circles,
    has_robot,
    robot_seg,
    robot_r,
    robot_v,
    prm,
    stop_mode,
    resolve,
    passes,
    k,
    h,
    vmax,
):
    """``k`` semi-implicit Euler sub-steps of ``h`` s of ``SocialForceMotion.step``.

    ``prm`` = (τ, A_ped, B_ped, A_robot, B_robot, A_wall, B_wall, k, κ, cos(fov half-angle),
    behind weight, evasion gain, right bias, cut-off); returns the new positions and velocities.
    """
    for _ in range(k):
        acc = _acceleration(
            pos,
            vel,
            goal,
            v0,
            arrived,
            radii,
            o_pos,
            o_vel,
            o_rad,
            walls,
            circles,
            has_robot,
            robot_seg,
            robot_r,
            robot_v,
            prm,
            stop_mode,
            h,
        )
        v = vel + h * acc
        _speed_cap(v, vmax)
        x = pos + h * v
        if resolve:
            x = _project(
                x, radii, o_pos, o_rad, walls, circles, has_robot, robot_seg, robot_r, passes
            )
        v = (x - pos) / h
        _speed_cap(v, vmax)
        vel = v
        pos = x
    return pos, vel


# -- ORCA ---------------------------------------------------------------------------------------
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
                qx, qy = _closest(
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


def warm_up() -> None:
    """Compile (or load from the disk cache) every kernel, on a tiny scene."""
    pos = np.array([[0.0, 0.0], [1.0, 0.2]])
    vel = np.zeros((2, 2))
    goal = np.array([[5.0, 0.0], [-5.0, 0.0]])
    radii = np.full(2, 0.3)
    none2 = np.zeros((0, 2))
    walls = np.array([[[-5.0, 2.0], [5.0, 2.0]]])
    circles = np.array([[0.0, -2.0, 0.5]])
    seg = np.array([[3.0, 0.0], [2.5, 0.0]])
    prm = (0.5, 7.0, 0.3, 7.0, 0.4, 50.0, 0.2, 1500.0, 3000.0, -0.17, 0.5, 0.7, 0.1, 3.0)
    social_force_substeps(
        pos,
        vel,
        goal,
        np.ones(2),
        np.zeros(2, np.bool_),
        radii,
        none2,
        none2,
        np.zeros(0),
        walls,
        circles,
        True,
        seg,
        0.4,
        np.zeros(2),
        prm,
        True,
        True,
        3,
        2,
        0.025,
        np.full(2, 1.3),
    )
    orca_step_velocities(
        pos,
        vel,
        radii,
        goal * 0.1,
        np.ones(2),
        pos,
        vel,
        radii + 0.01,
        np.full(2, 0.5),
        2,
        circles,
        walls,
        0.01,
        10.0,
        10,
        0.2,
        0.2,
        5.0,
        10.0,
    )
