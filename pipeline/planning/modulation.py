"""Vectorised DS modulation around ellipses (thesis §5.2, §5.5-5.8; Alg. 2 and Alg. 3).

Everything is evaluated for M query points against N obstacles at once, as ``(M, N)`` arrays; no
per-obstacle Python objects or loops.  The public entry points are

* :func:`modulated_velocity` — one point (the per-step path of the planner);
* :func:`modulated_field` — M points (plots, rerun field logging, property tests);
* :func:`linear_ds` — the initial DS f(ξ) = −A(ξ − ξa) + ξ̇a (Eq. 5.25, 5.29).

Per obstacle (Alg. 2, generalised to a ray from any interior reference point):

* x is written in the obstacle frame, the ray from the (local) reference point p through x meets
  the ellipse at p + t*(x − p), t* the positive root of a quadratic; R = t*‖x − p‖, so
  ‖x − p‖/R = 1/t* and Γ = (1/t*)^{2h} (Eq. 5.11), then Γ ← (Γ − 1)/c + 1 (Eq. 5.30);
* r = (x − ξr)/‖x − ξr‖ (Eq. 5.7), e ⟂ outward normal n at the boundary point (Alg. 2 l. 42-44);
* λr = 1 − 1/Γ, λe = 1 + 1/Γ (Eq. 5.10), D = diag(λr, λe), v = E D E⁻¹ (f − u) + u with u the
  obstacle velocity at x (Eq. 5.13-5.14, u = v_lin + ω × (x − c));

Multiple obstacles (Alg. 3): weights w ∝ 1/(Γ − 1), which is exactly Eq. 5.17 (divide numerator
and denominator by Π(Γi − 1)) but finite when one Γ → 1; magnitude Σ w‖v_k‖ (Eq. 5.18);
direction = κ-space mean of the signed angles between n^f and n^{v_k} (Eq. 5.19-5.24, 2-D form
Eq. 5.21/5.23: κ = atan2(n̂2, n̂1)), rotated back from n^f.  Saturation after modulation (§5.5).

Deliberate differences from the thesis (also in the README of this package):

1. ω × (x − c) = ω(−y, x) for a counter-clockwise ω; the thesis's Eq. 5.14 text and Alg. 3 l. 18
   ([d2, d1]) have the sign/component wrong.
2. The obstacle velocity is scaled by exp(−(Γ − 1)) (as the reference library does) so a moving
   obstacle does not displace the attractor from afar (the "critical points are displaced" issue
   of §5.7); ``obstacle_velocity_decay=False`` gives the thesis's Eq. 5.13 verbatim.
3. Influence radius applied per obstacle (distance from the boundary along the ray): obstacles
   beyond it are ignored (default) or faded out smoothly (continuous mode).
4. A shared reference point that is not inside an obstacle (clusters of 3+) is still used for r,
   but Γ and n use the obstacle's own centre, and r is bent towards n so that r·n ≥ 0.1
   (E stays invertible; the thesis's Alg. 2 l. 10 would drop the shared point altogether).
5. Inside an obstacle the output is an outward push along r at ``inside_repulsion_speed_mps``
   (plus the obstacle velocity) in the default mode; in the continuous mode the boundary field is
   blended smoothly into that push (blend 0 at Γ = 1, 1 at Γ = 1 − ``inside_ramp_gamma``), so the
   field is continuous across the boundary.
"""

from __future__ import annotations

from typing import NamedTuple, Optional

import numpy as np

from pipeline.planning.config import ModulationConfig

__all__ = [
    "ModulationResult",
    "linear_ds",
    "saturate",
    "modulated_velocity",
    "modulated_field",
    "ellipse_gamma",
]

_TINY = 1e-12
_W_EPS = 1e-9  # weight regulariser of the continuous mode


class ModulationResult(NamedTuple):
    """Field at M points: ``velocity`` (M,2) saturated, ``gamma``/``weights`` (M,N), ``inside`` (M,)
    (for one point, :func:`modulated_velocity`: (2,), (N,) and a bool)."""

    velocity: np.ndarray
    gamma: np.ndarray
    weights: np.ndarray
    inside: np.ndarray
    active: np.ndarray


def _obstacle_motion(velocities, angular_velocities, n_obs: int):
    """The obstacles' linear (K, 2) and angular (K,) velocities, zeros where not given."""
    vel = (
        np.zeros((n_obs, 2)) if velocities is None else np.asarray(velocities, float).reshape(-1, 2)
    )
    om = (
        np.zeros(n_obs)
        if angular_velocities is None
        else np.asarray(angular_velocities, float).reshape(-1)
    )
    return vel, om


def linear_ds(points, attractor, attractor_velocity=None, gain: float = 1.0) -> np.ndarray:
    """f(ξ) = −A(ξ − ξa) + ξ̇a (Eq. 5.25 and 5.29); ``points`` (..., 2), A scalar or (2, 2)."""
    points = np.asarray(points, dtype=float)
    diff = points - np.asarray(attractor, dtype=float)
    gain_arr = np.asarray(gain, dtype=float)
    f = -(diff @ gain_arr.T) if gain_arr.ndim == 2 else -gain_arr * diff
    if attractor_velocity is not None:
        f = f + np.asarray(attractor_velocity, dtype=float)
    return f


def saturate(v: np.ndarray, max_speed: float) -> np.ndarray:
    """Scale rows of ``v`` (..., 2) to norm ≤ ``max_speed`` (§5.5: after the modulation)."""
    speed = np.sqrt(np.sum(v * v, axis=-1, keepdims=True))
    scale = np.minimum(1.0, max_speed / np.maximum(speed, _TINY))
    return v * scale


def ellipse_gamma(points, centers, axes, angles, ref_points=None, h: int = 1, c: float = 1.0):
    """Γ (Eq. 5.11/5.30) and outward normal of N ellipses at M points (Alg. 2, vectorised).

    Returns ``gamma`` (M, N), ``normal`` (M, N, 2) (world frame, unit) and ``dist`` (M, N), the
    distance from the boundary along the ray from the reference point (negative inside).  The ray
    starts at ``ref_points[j]`` when that point is strictly inside ellipse j, else at its centre.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    centers = np.asarray(centers, dtype=float).reshape(-1, 2)
    axes = np.asarray(axes, dtype=float).reshape(-1, 2)
    angles = np.asarray(angles, dtype=float).reshape(-1)
    cos, sin = np.cos(angles), np.sin(angles)
    d = pts[:, None, :] - centers[None, :, :]
    geo = _ray_geometry(d, cos, sin, axes, centers, ref_points, h, c)
    return geo[0], geo[1], geo[2]


def _ray_geometry(d, cos, sin, axes, centers, ref_points, h, c, gamma_only=False):
    """Shared geometry of Alg. 2 for offsets ``d = x − c`` (M, N, 2).

    Returns (gamma, normal, dist, at_ref, ref_world), or ``(gamma,)`` with ``gamma_only``.
    """
    inv_a2 = 1.0 / (axes * axes)  # (N, 2)
    xl0 = cos * d[..., 0] + sin * d[..., 1]  # local frame: R^T d
    xl1 = -sin * d[..., 0] + cos * d[..., 1]
    if ref_points is None:
        pl0 = np.zeros_like(cos)
        pl1 = np.zeros_like(cos)
    else:
        rp = np.asarray(ref_points, dtype=float).reshape(-1, 2) - centers
        pl0 = cos * rp[:, 0] + sin * rp[:, 1]
        pl1 = -sin * rp[:, 0] + cos * rp[:, 1]
        q = pl0 * pl0 * inv_a2[:, 0] + pl1 * pl1 * inv_a2[:, 1]
        use = q < 1.0 - 1e-6  # strictly inside: usable as ray origin (else Alg. 2 l. 10: centre)
        pl0 = np.where(use, pl0, 0.0)
        pl1 = np.where(use, pl1, 0.0)
    dl0 = xl0 - pl0
    dl1 = xl1 - pl1
    qa = dl0 * dl0 * inv_a2[:, 0] + dl1 * dl1 * inv_a2[:, 1]
    qb = 2.0 * (pl0 * dl0 * inv_a2[:, 0] + pl1 * dl1 * inv_a2[:, 1])
    qc = pl0 * pl0 * inv_a2[:, 0] + pl1 * pl1 * inv_a2[:, 1] - 1.0  # < 0
    disc = np.sqrt(np.maximum(qb * qb - 4.0 * qa * qc, 0.0))
    # positive root of qa t² + qb t + qc = 0, in the cancellation-free form
    t_star = np.where(
        qb >= 0.0,
        -2.0 * qc / np.maximum(qb + disc, _TINY),
        (disc - qb) / np.maximum(2.0 * qa, _TINY),
    )
    at_ref = qa <= _TINY
    inv_t = np.where(at_ref, 0.0, 1.0 / np.maximum(t_star, _TINY))
    gamma = inv_t ** (2 * h) if h != 1 else inv_t * inv_t
    if c != 1.0:
        gamma = (gamma - 1.0) / c + 1.0
    if gamma_only:
        return (gamma,)
    # outward normal at the boundary point s = p + t* (x − p) (Alg. 2 l. 42), world frame
    s0 = pl0 + t_star * dl0
    s1 = pl1 + t_star * dl1
    s0 = np.where(at_ref, 1.0 / np.sqrt(inv_a2[:, 0]), s0)  # arbitrary but finite at the ref
    s1 = np.where(at_ref, 0.0, s1)
    g0 = s0 * inv_a2[:, 0]
    g1 = s1 * inv_a2[:, 1]
    gn = np.sqrt(g0 * g0 + g1 * g1)
    g0 = g0 / gn
    g1 = g1 / gn
    normal = np.stack([cos * g0 - sin * g1, sin * g0 + cos * g1], axis=-1)
    ray_len = np.sqrt(dl0 * dl0 + dl1 * dl1)
    # signed distance to the boundary along the ray: ‖x − p‖ − R = ‖x − p‖(1 − t*)
    dist = ray_len * (1.0 - t_star)
    ref_world = centers + np.stack([cos * pl0 - sin * pl1, sin * pl0 + cos * pl1], axis=-1)
    return gamma, normal, dist, at_ref, ref_world


def _smoothstep(z):
    z = np.clip(z, 0.0, 1.0)
    return z * z * (3.0 - 2.0 * z)


def modulated_field(
    points,
    f,
    centers,
    axes,
    angles,
    ref_points=None,
    velocities=None,
    angular_velocities=None,
    config: ModulationConfig = ModulationConfig(),
    attractor: Optional[np.ndarray] = None,
) -> ModulationResult:
    """Modulated DS at M points against N ellipses (Alg. 3 vectorised; see module docstring).

    ``points`` (M, 2), ``f`` (M, 2) the initial DS at the points; ``centers``/``axes`` (N, 2)
    (semi-axes, margins already added), ``angles`` (N,), ``ref_points`` (N, 2) the (shared)
    reference points (None = centres), ``velocities`` (N, 2), ``angular_velocities`` (N,).
    ``attractor`` is needed only with ``config.attractor_as_obstacle``.  The velocity returned is
    saturated to ``config.max_speed_mps``.  Non-finite obstacle rows must be removed beforehand
    (the planner does it).
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    f = np.asarray(f, dtype=float).reshape(-1, 2)
    centers = np.asarray(centers, dtype=float).reshape(-1, 2)
    n_obs = centers.shape[0]
    m = pts.shape[0]
    if n_obs == 0:
        v = saturate(f, config.max_speed_mps)
        empty = np.zeros((m, 0))
        return ModulationResult(v, empty, empty, np.zeros(m, dtype=bool), empty.astype(bool))
    axes = np.asarray(axes, dtype=float).reshape(-1, 2)
    angles = np.asarray(angles, dtype=float).reshape(-1)
    cos, sin = np.cos(angles), np.sin(angles)
    continuous = config.mode == "continuous"

    d = pts[:, None, :] - centers[None, :, :]  # (M, N, 2)
    gamma, normal, dist, at_ref, ray_origin = _ray_geometry(
        d, cos, sin, axes, centers, ref_points, config.gamma_power_h, config.gamma_c
    )
    n0 = normal[..., 0]
    n1 = normal[..., 1]

    # reference direction r (Eq. 5.7) from the shared reference point, bent so that r·n ≥ δ
    refs = centers if ref_points is None else np.asarray(ref_points, dtype=float).reshape(-1, 2)
    rv = pts[:, None, :] - refs[None, :, :]
    r0 = rv[..., 0]
    r1 = rv[..., 1]
    rn = np.sqrt(r0 * r0 + r1 * r1)
    good = rn > _TINY
    r0 = np.where(good, r0 / np.where(good, rn, 1.0), n0)
    r1 = np.where(good, r1 / np.where(good, rn, 1.0), n1)
    cos_rn = r0 * n0 + r1 * n1
    delta = config.min_basis_cos
    bend = np.maximum(0.0, delta - cos_rn) * 2.0
    r0 = r0 + bend * n0
    r1 = r1 + bend * n1
    rl = np.sqrt(r0 * r0 + r1 * r1)
    r0 = r0 / rl
    r1 = r1 / rl
    # tangent e ⟂ n (Alg. 2 l. 42-44); det[r e] = r·n > 0
    e0 = -n1
    e1 = n0
    det = r0 * n0 + r1 * n1

    # obstacle velocity at x (Eq. 5.14, correct ω × r sign), optionally decayed with Γ
    if velocities is None and angular_velocities is None:
        u0 = u1 = None
    else:
        vel, om = _obstacle_motion(velocities, angular_velocities, n_obs)
        u0 = vel[:, 0] - om * d[..., 1]
        u1 = vel[:, 1] + om * d[..., 0]
        if config.obstacle_velocity_decay:
            decay = np.exp(-(np.maximum(gamma, 1.0) - 1.0))
            u0 = u0 * decay
            u1 = u1 * decay

    fx = f[:, 0:1]
    fy = f[:, 1:2]
    if u0 is None:
        g0 = np.broadcast_to(fx, gamma.shape)
        g1 = np.broadcast_to(fy, gamma.shape)
    else:
        g0 = fx - u0
        g1 = fy - u1
    # coordinates of (f − u) in E = [r, e]
    alpha = (g0 * e1 - g1 * e0) / det
    beta = (r0 * g1 - r1 * g0) / det

    inside_k = gamma < 1.0
    inv_g = 1.0 / np.maximum(gamma, 1.0)
    lam_r = 1.0 - inv_g  # Eq. 5.10 (0 on and inside the boundary)
    lam_e = 1.0 + inv_g
    if not config.tail_effect:
        lam_r = np.where(alpha > 0.0, 1.0, lam_r)
    v0 = lam_r * alpha * r0 + lam_e * beta * e0
    v1 = lam_r * alpha * r1 + lam_e * beta * e1
    if u0 is not None:
        v0 = v0 + u0
        v1 = v1 + u1

    # influence radius per obstacle (§5.2)
    radius = config.influence_radius_m
    if continuous:
        fade = _smoothstep((radius - dist) / max(radius * config.influence_fade_fraction, 1e-9))
        v0 = fade * v0 + (1.0 - fade) * fx
        v1 = fade * v1 + (1.0 - fade) * fy
        # inside: blend from the boundary field (s = 0 at Γ = 1) to the default mode's outward
        # push (s = 1 for Γ ≤ 1 − inside_ramp_gamma): continuous across the boundary
        blend = _smoothstep((1.0 - gamma) / config.inside_ramp_gamma)
        speed = config.inside_repulsion_speed_mps
        rep0 = speed * r0 + (0.0 if u0 is None else u0)
        rep1 = speed * r1 + (0.0 if u0 is None else u1)
        v0 = (1.0 - blend) * v0 + blend * rep0
        v1 = (1.0 - blend) * v1 + blend * rep1
        w = fade / (np.maximum(gamma - 1.0, 0.0) + _W_EPS)
        active = fade > 0.0
    else:
        active = dist <= radius
        w = np.where(active, 1.0 / np.maximum(gamma - 1.0, _TINY), 0.0)
        w = np.where(inside_k, 1.0 / _TINY, w)

    mags = np.sqrt(v0 * v0 + v1 * v1)  # (M, N)
    if config.attractor_as_obstacle and attractor is not None:
        ga = 1.0 + np.sqrt(np.sum((pts - np.asarray(attractor, float)) ** 2, axis=1))
        ga = ga / config.attractor_gamma_scale_m + (1.0 - 1.0 / config.attractor_gamma_scale_m)
        w_att = (1.0 / np.maximum(ga - 1.0, _TINY))[:, None]
        v0 = np.concatenate([v0, fx], axis=1)
        v1 = np.concatenate([v1, fy], axis=1)
        mags = np.concatenate([mags, np.sqrt(fx * fx + fy * fy)], axis=1)
        w = np.concatenate([w, np.where(np.any(active, axis=1, keepdims=True), w_att, 0.0)], 1)
    wsum = np.sum(w, axis=1, keepdims=True)
    none_active = wsum[:, 0] <= 0.0
    wn = w / np.where(wsum > 0.0, wsum, 1.0)

    # κ-space direction averaging about n^f (Eq. 5.19-5.24, Alg. 3 l. 42-61)
    fnorm = np.sqrt(fx * fx + fy * fy)
    sum0 = np.sum(wn * v0, axis=1, keepdims=True)
    sum1 = np.sum(wn * v1, axis=1, keepdims=True)
    snorm = np.sqrt(sum0 * sum0 + sum1 * sum1)
    use_f = fnorm > _TINY
    # f = 0 (at the equilibrium): average about the weighted sum instead (or x if that is 0)
    use_s = snorm > _TINY
    alt0 = np.where(use_s, sum0 / np.maximum(snorm, _TINY), 1.0)
    alt1 = np.where(use_s, sum1 / np.maximum(snorm, _TINY), 0.0)
    safe_f = np.where(use_f, fnorm, 1.0)
    nf0 = np.where(use_f, fx / safe_f, alt0)
    nf1 = np.where(use_f, fy / safe_f, alt1)
    kappa = np.arctan2(
        nf0 * v1 - nf1 * v0, nf0 * v0 + nf1 * v1
    )  # Eq. 5.21, angle κ of each modulated velocity from f
    kbar = np.sum(wn * kappa, axis=1, keepdims=True)  # Eq. 5.22, weighted mean angle
    ck = np.cos(kbar)
    sk = np.sin(kbar)
    mag = np.sum(wn * mags, axis=1, keepdims=True)  # Eq. 5.18, weighted mean magnitude
    out0 = mag * (ck * nf0 - sk * nf1)  # Eq. 5.23-5.24, velocity from the mean angle
    out1 = mag * (sk * nf0 + ck * nf1)
    out = np.concatenate([out0, out1], axis=1)

    inside = np.any(inside_k, axis=1)
    if not continuous and np.any(inside):
        # repulsion inside (§5.5): outward along r of the obstacle we are deepest in
        score = np.where(inside_k, gamma, np.inf)
        k = np.argmin(score, axis=1)
        rows = np.arange(m)
        rep = np.stack([r0[rows, k], r1[rows, k]], axis=1) * config.inside_repulsion_speed_mps
        if u0 is not None and u1 is not None:  # set together
            rep = rep + np.stack([u0[rows, k], u1[rows, k]], axis=1)
        out = np.where(inside[:, None], rep, out)
    out = np.where(none_active[:, None] & ~inside[:, None], f, out)
    out = saturate(out, config.max_speed_mps)
    out = np.where(np.isfinite(out), out, 0.0)
    return ModulationResult(out, gamma, wn[:, :n_obs], inside, active)


def modulated_velocity(
    x,
    f,
    centers,
    axes,
    angles,
    ref_points=None,
    velocities=None,
    angular_velocities=None,
    config: ModulationConfig = ModulationConfig(),
    attractor: Optional[np.ndarray] = None,
) -> ModulationResult:
    """:func:`modulated_field` for one point: ``velocity`` (2,), ``gamma``/``weights`` (N,)."""
    if np.asarray(centers).size:
        return _modulate_point(
            x,
            f,
            centers,
            axes,
            angles,
            ref_points,
            velocities,
            angular_velocities,
            config,
            attractor,
        )
    res = modulated_field(
        np.asarray(x, float).reshape(1, 2),
        np.asarray(f, float).reshape(1, 2),
        centers,
        axes,
        angles,
        ref_points,
        velocities,
        angular_velocities,
        config,
        attractor,
    )
    return ModulationResult(  # one point: ``inside`` is a bool (documented on the class)
        res.velocity[0],
        res.gamma[0],
        res.weights[0],
        bool(res.inside[0]),  # type: ignore[arg-type]
        res.active[0],
    )


def _modulate_point(
    x, f, centers, axes, angles, ref_points, velocities, angular_velocities, config, attractor
):
    """Fast path of :func:`modulated_field` for one point (same numbers, fewer numpy calls).

    Complex numbers stand for planar vectors (rotation = multiplication by e^{iθ}); arrays are
    (N,).  Tested against :func:`modulated_field` for equality.
    """
    x = np.asarray(x, float).reshape(2)
    f = np.asarray(f, float).reshape(2)
    xz = complex(x[0], x[1])
    fz = complex(f[0], f[1])
    c = np.asarray(centers, float).reshape(-1, 2)
    n_obs = c.shape[0]
    ax = np.asarray(axes, float).reshape(-1, 2)
    cz = c[:, 0] + 1j * c[:, 1]
    rot = np.exp(1j * np.asarray(angles, float).reshape(-1))
    crot = rot.conjugate()
    ia = 1.0 / ax[:, 0] ** 2
    ib = 1.0 / ax[:, 1] ** 2
    d = xz - cz
    xl = d * crot
    if ref_points is None:
        refz = cz
        pl = np.zeros(n_obs, complex)
    else:
        rp = np.asarray(ref_points, float).reshape(-1, 2)
        refz = rp[:, 0] + 1j * rp[:, 1]
        pl = (refz - cz) * crot
        plr, pli = pl.real, pl.imag
        pl = np.where(plr * plr * ia + pli * pli * ib < 1.0 - 1e-6, pl, 0.0)
    dl = xl - pl
    dr, di, pr, pi = dl.real, dl.imag, pl.real, pl.imag
    qa = dr * dr * ia + di * di * ib
    qb = 2.0 * (pr * dr * ia + pi * di * ib)
    qc = pr * pr * ia + pi * pi * ib - 1.0
    disc = np.sqrt(np.maximum(qb * qb - 4.0 * qa * qc, 0.0))
    t_star = np.where(
        qb >= 0.0,
        -2.0 * qc / np.maximum(qb + disc, _TINY),
        (disc - qb) / np.maximum(2.0 * qa, _TINY),
    )
    at_ref = qa <= _TINY
    inv_t = np.where(at_ref, 0.0, 1.0 / np.maximum(t_star, _TINY))
    h = config.gamma_power_h
    gamma = inv_t * inv_t if h == 1 else inv_t ** (2 * h)
    if config.gamma_c != 1.0:
        gamma = (gamma - 1.0) / config.gamma_c + 1.0
    s = pl + t_star * dl
    s = np.where(at_ref, 1.0 / np.sqrt(ia), s)
    g = (s.real * ia + 1j * s.imag * ib) * rot
    nz = g / np.abs(g)  # outward unit normal (world)
    dist = np.abs(dl) * (1.0 - t_star)

    rv = xz - refz
    rn = np.abs(rv)
    good = rn > _TINY
    rz = np.where(good, rv / np.where(good, rn, 1.0), nz)
    cos_rn = rz.real * nz.real + rz.imag * nz.imag
    bend = np.maximum(0.0, config.min_basis_cos - cos_rn) * 2.0
    if bend.any():
        rz = rz + bend * nz
        rz = rz / np.abs(rz)
    ez = 1j * nz  # tangent
    det = rz.real * nz.real + rz.imag * nz.imag

    if velocities is None and angular_velocities is None:
        uz = None
        gz = fz
    else:
        vel, om = _obstacle_motion(velocities, angular_velocities, n_obs)
        uz = (vel[:, 0] + 1j * vel[:, 1]) + 1j * om * d
        if config.obstacle_velocity_decay:
            uz = uz * np.exp(-(np.maximum(gamma, 1.0) - 1.0))
        gz = fz - uz
    # coordinates in E = [r, e]:  α = cross(g, e)/det,  β = cross(r, g)/det
    alpha = (gz.real * ez.imag - gz.imag * ez.real) / det
    beta = (rz.real * gz.imag - rz.imag * gz.real) / det
    inside_k = gamma < 1.0
    inv_g = 1.0 / np.maximum(gamma, 1.0)
    lam_r = 1.0 - inv_g
    if not config.tail_effect:
        lam_r = np.where(alpha > 0.0, 1.0, lam_r)
    vz = (lam_r * alpha) * rz + ((1.0 + inv_g) * beta) * ez
    if uz is not None:
        vz = vz + uz
    radius = config.influence_radius_m
    if config.mode == "continuous":
        fade = _smoothstep((radius - dist) / max(radius * config.influence_fade_fraction, 1e-9))
        vz = fade * vz + (1.0 - fade) * fz
        blend = _smoothstep((1.0 - gamma) / config.inside_ramp_gamma)
        rep = config.inside_repulsion_speed_mps * rz
        if uz is not None:
            rep = rep + uz
        vz = (1.0 - blend) * vz + blend * rep
        w = fade / (np.maximum(gamma - 1.0, 0.0) + _W_EPS)
        active = fade > 0.0
    else:
        active = dist <= radius
        w = np.where(active, 1.0 / np.maximum(gamma - 1.0, _TINY), 0.0)
        w = np.where(inside_k, 1.0 / _TINY, w)
    mags = np.abs(vz)
    if config.attractor_as_obstacle and attractor is not None and active.any():
        ga = 1.0 + abs(xz - complex(*np.asarray(attractor, float)))
        ga = ga / config.attractor_gamma_scale_m + (1.0 - 1.0 / config.attractor_gamma_scale_m)
        vz = np.append(vz, fz)
        mags = np.append(mags, abs(fz))
        w = np.append(w, 1.0 / max(ga - 1.0, _TINY))
    wsum = w.sum()
    inside = bool(inside_k.any())
    if wsum <= 0.0 and not inside:
        out = fz
        wn = w
    else:
        wn = w / wsum if wsum > 0.0 else w
        if abs(fz) > _TINY:
            nf = fz / abs(fz)
        else:
            sm = complex(np.dot(wn, vz))
            nf = sm / abs(sm) if abs(sm) > _TINY else 1.0 + 0.0j
        kappa = np.angle(vz * nf.conjugate())  # Eq. 5.21, angle κ of each modulated velocity from f
        kbar = float(np.dot(wn, kappa))  # Eq. 5.22, weighted mean angle
        out = (
            float(np.dot(wn, mags)) * nf * complex(np.cos(kbar), np.sin(kbar))
        )  # Eq. 5.23-5.24, velocity from the mean angle
        if inside:
            if config.mode != "continuous":
                k = int(np.argmin(np.where(inside_k, gamma, np.inf)))
                out = complex(rz[k]) * config.inside_repulsion_speed_mps
                if uz is not None:
                    out = out + complex(uz[k])
    speed = abs(out)
    if speed > config.max_speed_mps:
        out = out * (config.max_speed_mps / speed)
    v = np.array([out.real, out.imag])
    if not np.isfinite(v).all():
        v = np.zeros(2)
    return ModulationResult(v, gamma, wn[:n_obs], inside, active)
