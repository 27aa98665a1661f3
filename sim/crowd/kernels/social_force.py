"""Compiled social force: :meth:`sim.crowd.social_force.SocialForceMotion.step`'s sub-steps
(goal relaxation, pairwise and obstacle forces of :func:`crowd_models.social_force.repulsion`,
the group terms of ``SocialForceMotion._group_acceleration``, the overlap projection), one scalar loop per pedestrian in the numpy path's summation order."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim.crowd.kernels.geometry import EPS, closest_point, unit_or_x

__all__ = ["social_force_substeps"]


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
    groups,
    group_size,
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
        gaze,
        attraction,
        vision_half,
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
        ex, ey = unit_or_x(tx, ty, gdist)
        e[i, 0] = ex
        e[i, 1] = ey
        vx = vel[i, 0]
        vy = vel[i, 1]
        speed = math.sqrt(vx * vx + vy * vy)
        if speed > 0.1:
            sp = max(speed, EPS)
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
            nx, ny = unit_or_x(dx, dy, dist)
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
            cx, cy = closest_point(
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
            nx, ny = unit_or_x(dx, dy, dist)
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
                    cx, cy = closest_point(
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
                nx, ny = unit_or_x(dx, dy, dist)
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
    ng = group_size.shape[0]
    if ng:
        _add_group_terms(acc, pos, vel, hd, groups, group_size, gaze, attraction, vision_half)
    return acc


@njit(cache=True)
def _add_group_terms(acc, pos, vel, hd, groups, group_size, gaze, attraction, vision_half):
    """Attraction to the group's centre of mass and gaze (``_group_acceleration``)."""
    ng = group_size.shape[0]
    com = np.zeros((ng, 2))
    for i in range(pos.shape[0]):
        g = groups[i]
        if g >= 0:
            com[g, 0] += pos[i, 0]
            com[g, 1] += pos[i, 1]
    for g in range(ng):
        com[g, 0] = com[g, 0] / group_size[g]
        com[g, 1] = com[g, 1] / group_size[g]
    for i in range(pos.shape[0]):
        g = groups[i]
        if g < 0:
            continue
        dx = com[g, 0] - pos[i, 0]
        dy = com[g, 1] - pos[i, 1]
        dist = math.sqrt(dx * dx + dy * dy)
        if not dist > EPS:
            continue
        ux = dx / dist
        uy = dy / dist
        pull = attraction if dist > 0.5 * (group_size[g] - 1.0) else 0.0
        cos_a = min(max(hd[i, 0] * ux + hd[i, 1] * uy, -1.0), 1.0)
        alpha = max(math.acos(cos_a) - vision_half, 0.0)
        acc[i, 0] += pull * ux - gaze * alpha * vel[i, 0]
        acc[i, 1] += pull * uy - gaze * alpha * vel[i, 1]


@njit(cache=True)
def _push_part(dx, dy, lim, sx, sy):
    """Correction of pedestrian i out of one body (full penetration), if overlapping."""
    d2 = dx * dx + dy * dy
    if d2 < lim * lim:
        dist = math.sqrt(d2)
        nx, ny = unit_or_x(dx, dy, dist)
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
                    nx, ny = unit_or_x(dx, dy, dist)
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
                        cx, cy = closest_point(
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
                        cx, cy = closest_point(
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
        f = min(1.0, vmax[i] / max(sp, EPS))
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
    groups,
    group_size,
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
    behind weight, evasion gain, right bias, cut-off, group gaze β1, group attraction β2, group
    vision half-angle); ``groups`` (n,) dense group ids (-1 alone) of ``group_size`` (G,); returns the new positions and velocities.
    """
    for _ in range(k):
        acc = _acceleration(
            pos,
            vel,
            goal,
            v0,
            arrived,
            radii,
            groups,
            group_size,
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
