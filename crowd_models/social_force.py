"""Social-force terms (Helbing & Molnár 1995; Helbing, Farkas & Vicsek 2000), vectorised over pairs.

Pure numpy, shared by the social-force pedestrians (``sim.crowd.social_force``, where the model,
its parameters and their sources are documented) and the social-force robot policy
(``pipeline.policy.social_force``): one definition of the forces.  Per unit mass, on agent i with
desired direction e_i and heading h_i:

    a_i = (v0_i e_i − v_i) / τ                                     goal relaxation (HM 1995)
        + Σ_j [ w(φ_ij) A e^{−s_ij/B} + k g(−s_ij) ] n_ij          social + body force
              + κ g(−s_ij) ((v_j − v_i)·t_ij) t_ij                 sliding friction (HFV 2000)
              + (side-step around what lies ahead, own addition)

with s the surface distance, n the unit normal away from the other body, t its tangent, g(x) =
max(x, 0) and w the visual-field weight (1 inside ``fov_half_angle_rad``, ``behind_weight``
behind).
"""

from __future__ import annotations

import math
from typing import Optional, Protocol, Tuple

import numpy as np

__all__ = [
    "SocialForceTerms",
    "relaxation",
    "repulsion",
    "norm2",
    "unit",
    "finite_or_zero",
    "closest_on_segment",
]

_EPS = 1e-9


class SocialForceTerms(Protocol):
    """What :func:`repulsion` reads from a configuration."""

    @property
    def fov_half_angle_rad(self) -> float: ...

    @property
    def behind_weight(self) -> float: ...

    @property
    def body_stiffness_ps2(self) -> float: ...

    @property
    def friction_coeff_pmps(self) -> float: ...

    @property
    def evasion_gain(self) -> float: ...

    @property
    def right_bias(self) -> float: ...


def relaxation(
    desired_speed: np.ndarray, direction: np.ndarray, velocity: np.ndarray, tau_s: float
) -> np.ndarray:
    """Goal relaxation (v0 e − v) / τ (HM 1995): (n,) speeds, (n, 2) unit directions, velocities."""
    return (desired_speed[:, None] * direction - velocity) / tau_s


def repulsion(
    groups,
    heading: np.ndarray,
    desired: np.ndarray,
    cfg: SocialForceTerms,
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


def norm2(d: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis of (..., 2) offsets (bitwise as ``np.linalg.norm``)."""
    dx = d[..., 0]
    dy = d[..., 1]
    return np.sqrt(dx * dx + dy * dy)


def unit(d: np.ndarray, dist: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Unit vectors of ``d`` (..., 2) and their norms (``dist``: the norms, if already known)."""
    if dist is None:
        dist = norm2(d)
    ok = dist > _EPS
    safe = np.where(ok, dist, 1.0)
    n = d / safe[..., None]
    # Coincident centres: push along +x (deterministic) rather than NaN.
    if not ok.all():
        n[~ok] = (1.0, 0.0)
    return n, dist


def finite_or_zero(a: np.ndarray) -> np.ndarray:
    """``np.nan_to_num(a)`` (a copy), skipping the work when everything is finite."""
    return a.copy() if np.isfinite(a).all() else np.nan_to_num(a)


def closest_on_segment(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``geometry.closest_point_on_segment`` for float arrays (same arithmetic, fewer calls)."""
    ab = b - a
    abx = ab[..., 0]
    aby = ab[..., 1]
    pa = points - a
    denom = abx * abx + aby * aby
    t = (pa[..., 0] * abx + pa[..., 1] * aby) / np.maximum(denom, 1e-12)
    t = np.minimum(np.maximum(np.where(denom > 1e-12, t, 0.0), 0.0), 1.0)
    return a + t[..., None] * ab
