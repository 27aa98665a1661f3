"""Reference-compatible modulation: reproduces the public library the thesis used.

Library: epfl-lasa/dynamic_obstacle_avoidance @3fe7fdf with hubernikus/various_tools @8163fb9
(Huber, Billard & Slotine, RA-L 2019), ``obs_avoidance_interpolation_moving`` with its defaults.
Written from the ``settings`` text of ``tests/data/ds_reference/*.json``; regression-tested
against those fields (``tests/unit/test_planning_reference_compat.py``).

Reproduced, quirks included:

* Γ: ``"euclidean"`` (``EllipseWithAxes``): Γ = 1 + ‖x_loc‖(1 − 1/q) outside, Γ = q inside, with
  q = ‖x_loc ./ a‖ (ray from the centre); ``"proportional"`` (legacy ``Ellipse``): Γ = q.
* λr = 1 − 1/Γ, λe = 1 + 1/Γ for Γ > 1, (0, 2) for Γ ≤ 1; with ``tail_effect=False`` λr = 1
  when the relative velocity points away from the obstacle.  E = [−ref_dir, tangent(n)].
* weights w ∝ 1/(Γ − 1) (one-hot / uniform over obstacles with Γ ≤ 1).
* κ-mean about unit(v_rel), angles with cos ≥ 1 − 1e-5 snapped to 0, cos ≤ −(1 − 1e-5) set to
  +π; a single fully weighted direction is returned as is; magnitude Σ w‖v_k‖.
* obstacle velocity: 1.3 (v·n) n if v·n ≥ 0 else 0, plus ω × (x − c), each × exp(−(max(Γ,1)−1)),
  summed with the weights; v_rel = f − xd_obs; result + xd_obs.
* special cases: any Γ == 0 → 0; any Γ ≥ 1e6 → f; v_rel = 0 → xd_obs.

Not reproduced (library bugs, see the data README): nothing here is called with
``repulsion_coeff > 1``; the "one obstacle with Γ ≥ 1e6 disables modulation for all" rule *is*
reproduced in this module because the data contain it, but the default mode does not have it.
"""

from __future__ import annotations

from typing import Iterable, Mapping

import numpy as np

__all__ = ["velocity", "compat_field"]

_SNAP = 1.0 - 1e-5


def compat_field(
    points,
    f,
    centers,
    axes,
    angles,
    velocities=None,
    angular_velocities=None,
    gamma: str = "euclidean",
    tail_effect: bool = True,
    ref_points=None,
) -> np.ndarray:
    """Library output at M points (M, 2) against N ellipses (semi-axes), vectorised."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return _compat_field(
            points,
            f,
            centers,
            axes,
            angles,
            velocities,
            angular_velocities,
            gamma,
            tail_effect,
            ref_points,
        )


def _compat_field(
    points, f, centers, axes, angles, velocities, angular_velocities, gamma, tail_effect, ref_points
) -> np.ndarray:
    if gamma not in ("euclidean", "proportional"):
        raise ValueError("gamma must be 'euclidean' or 'proportional'")
    pts = np.asarray(points, float).reshape(-1, 2)
    f = np.asarray(f, float).reshape(-1, 2)
    centers = np.asarray(centers, float).reshape(-1, 2)
    n = centers.shape[0]
    if n == 0:
        return f.copy()
    axes = np.asarray(axes, float).reshape(-1, 2)
    th = np.asarray(angles, float).reshape(-1)
    vel = np.zeros((n, 2)) if velocities is None else np.asarray(velocities, float).reshape(-1, 2)
    om = np.zeros(n) if angular_velocities is None else np.asarray(angular_velocities, float)
    refs = centers if ref_points is None else np.asarray(ref_points, float).reshape(-1, 2)
    co, si = np.cos(th), np.sin(th)

    d = pts[:, None, :] - centers[None]  # (M, N, 2)
    xl0 = co * d[..., 0] + si * d[..., 1]
    xl1 = -si * d[..., 0] + co * d[..., 1]
    q = np.sqrt((xl0 / axes[:, 0]) ** 2 + (xl1 / axes[:, 1]) ** 2)
    if gamma == "euclidean":
        norm = np.sqrt(xl0 * xl0 + xl1 * xl1)
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.where(q > 1.0, 1.0 + norm * (1.0 - 1.0 / q), q)
    else:
        g = q
    # outward unit normal: gradient of the ellipse function at x_loc, world frame
    gl0 = xl0 / axes[:, 0] ** 2
    gl1 = xl1 / axes[:, 1] ** 2
    gn = np.hypot(gl0, gl1)
    gn = np.where(gn > 0, gn, 1.0)
    gl0, gl1 = gl0 / gn, gl1 / gn
    n0 = co * gl0 - si * gl1
    n1 = si * gl0 + co * gl1
    # reference direction unit(ref − x); E = [−ref_dir, tangent]
    rv = refs[None] - pts[:, None, :]
    rn = np.hypot(rv[..., 0], rv[..., 1])
    rn = np.where(rn > 0, rn, 1.0)
    b0 = -rv[..., 0] / rn  # first basis vector (points away from the reference)
    b1 = -rv[..., 1] / rn
    t0, t1 = -n1, n0

    # weights (utils.compute_weights, weightPow = 1)
    on = g <= 1.0
    any_on = np.any(on, axis=1, keepdims=True)
    with np.errstate(divide="ignore"):
        w_out = 1.0 / (g - 1.0)
    w = np.where(any_on, on.astype(float), w_out)
    w = w / np.sum(w, axis=1, keepdims=True)

    # obstacle velocity term
    vdn = vel[:, 0] * n0 + vel[:, 1] * n1
    lin = np.where(vdn >= 0.0, 1.3 * vdn, 0.0)
    decay = np.exp(-(np.maximum(g, 1.0) - 1.0))
    xo0 = np.sum(w * decay * (lin * n0 - om * d[..., 1]), axis=1)
    xo1 = np.sum(w * decay * (lin * n1 + om * d[..., 0]), axis=1)
    xd_obs = np.stack([xo0, xo1], axis=1)
    vr = f - xd_obs
    vr0, vr1 = vr[:, 0:1], vr[:, 1:2]

    # per obstacle v_k = E D E^-1 v_rel
    det = b0 * t1 - b1 * t0
    alpha = (vr0 * t1 - vr1 * t0) / det
    beta = (b0 * vr1 - b1 * vr0) / det
    with np.errstate(divide="ignore"):
        inv = np.where(g > 1.0, 1.0 / g, 1.0)
    lam_r = np.where(g > 1.0, 1.0 - inv, 0.0)
    lam_e = np.where(g > 1.0, 1.0 + inv, 2.0)
    if not tail_effect:
        lam_r = np.where(alpha > 0.0, 1.0, lam_r)
    vk0 = lam_r * alpha * b0 + lam_e * beta * t0
    vk1 = lam_r * alpha * b1 + lam_e * beta * t1
    mk = np.hypot(vk0, vk1)
    mks = np.where(mk > 0, mk, 1.0)
    u0, u1 = vk0 / mks, vk1 / mks

    # directional weighted sum about unit(v_rel)
    vrn = np.hypot(vr0, vr1)
    vrs = np.where(vrn > 0, vrn, 1.0)
    z0, z1 = vr0 / vrs, vr1 / vrs
    cosk = z0 * u0 + z1 * u1
    sink = z0 * u1 - z1 * u0
    ang = np.arccos(np.clip(cosk, -1.0, 1.0)) * np.where(sink >= 0.0, 1.0, -1.0)
    ang = np.where(cosk >= _SNAP, 0.0, ang)
    ang = np.where(cosk <= -_SNAP, np.pi, ang)
    kb = np.sum(w * ang, axis=1, keepdims=True)
    dir0 = np.cos(kb) * z0 - np.sin(kb) * z1
    dir1 = np.sin(kb) * z0 + np.cos(kb) * z1
    nz = w > 0.0
    single = (np.sum(nz, axis=1) == 1) & np.any(nz & (w >= 1.0), axis=1)
    if np.any(single):
        k = np.argmax(w, axis=1)
        rows = np.arange(pts.shape[0])
        dir0 = np.where(single[:, None], u0[rows, k][:, None], dir0)
        dir1 = np.where(single[:, None], u1[rows, k][:, None], dir1)
    mag = np.sum(w * mk, axis=1, keepdims=True)
    out = np.concatenate([mag * dir0, mag * dir1], axis=1) + xd_obs

    out = np.where((vrn[:, 0] == 0.0)[:, None], xd_obs, out)
    out = np.where(np.any(g >= 1e6, axis=1)[:, None], f, out)
    out = np.where(np.any(g == 0.0, axis=1)[:, None], 0.0, out)
    return out


def velocity(x, f, ellipses: Iterable[Mapping], gamma: str = "euclidean", tail_effect: bool = True):
    """Library output v(x) (2,) for ``ellipses`` = dicts with ``center``, ``semi_axes``,
    ``orientation`` and optional ``linear_velocity`` (default (0, 0)) and ``angular_velocity``
    (default 0); ``gamma`` ``"euclidean"`` (EllipseWithAxes) or ``"proportional"``
    (LegacyEllipse)."""
    ell = list(ellipses)
    centers = np.array([e["center"] for e in ell], float).reshape(-1, 2)
    axes = np.array([e["semi_axes"] for e in ell], float).reshape(-1, 2)
    angles = np.array([e.get("orientation", 0.0) for e in ell], float).reshape(-1)
    vel = np.array([e.get("linear_velocity", (0.0, 0.0)) for e in ell], float).reshape(-1, 2)
    om = np.array([e.get("angular_velocity", 0.0) for e in ell], float).reshape(-1)
    out = compat_field(
        np.asarray(x, float).reshape(1, 2),
        np.asarray(f, float).reshape(1, 2),
        centers,
        axes,
        angles,
        vel,
        om,
        gamma=gamma,
        tail_effect=bool(tail_effect),
    )
    return out[0]
