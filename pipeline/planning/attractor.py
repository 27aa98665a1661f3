"""Attractor placement (thesis §5.9, §5.10.2; Alg. 4 and Alg. 5).

* :func:`side_attractor` — fixed moving attractor on the left/right of the target (Alg. 4).
* :class:`LocalAttractor` — moving local attractor held by an angular spring and pushed by the
  obstacles (Alg. 5, Eq. 5.33).  Its state (θa) is explicit and reset by :meth:`reset`.
* :func:`project_equilibrium_outside` — §5.9: if the DS equilibrium ξa + A⁻¹ξ̇a lies inside an
  obstacle (cases c, d), move the attractor so that the equilibrium sits just outside.

Deliberate differences:

* Alg. 4's matrix [[cos, sin], [−sin, cos]] with θrot = +π/2 for "Left" is a rotation by −π/2,
  i.e. it puts the attractor on the target's *right*.  Here "left" is the geometric left of the
  target's heading (counter-clockwise +90°, REP-103).
* With a (near-)zero target velocity Alg. 4 divides by zero; we keep the last valid heading
  (initially the direction from the robot to the target).
* Alg. 5 rotates the *current* attractor direction by the *total* angle θa (l. 25-26), which
  compounds the rotation every step; we rotate the rest direction by θa, which is what Eq. 5.33
  describes.  The "ahead of the rest position" clamp (l. 27-31) is kept: the attractor may swing
  only backwards (behind the target), by at most ``max_swing_rad``.
"""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

__all__ = ["side_attractor", "LocalAttractor", "project_equilibrium_outside", "heading_of"]


def _rot(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def heading_of(velocity, fallback) -> np.ndarray:
    """Unit direction of ``velocity`` or of ``fallback`` (unit x if both vanish)."""
    v = np.asarray(velocity, float)
    n = float(np.hypot(v[0], v[1]))
    if np.isfinite(n) and n > 1e-6:
        return v / n
    fb = np.asarray(fallback, float)
    n = float(np.hypot(fb[0], fb[1]))
    if np.isfinite(n) and n > 1e-9:
        return fb / n
    return np.array([1.0, 0.0])


def side_attractor(target_xy, heading, side: str, r_max: float) -> np.ndarray:
    """ξa = ξtar + r_max · Rot(±π/2) n_tar (Alg. 4), geometric left (+π/2) or right (−π/2)."""
    theta = np.pi / 2 if side == "left" else -np.pi / 2
    return np.asarray(target_xy, float) + r_max * (_rot(theta) @ np.asarray(heading, float))


class LocalAttractor:
    """Moving local attractor with angular spring (Alg. 5, Eq. 5.33).

    θ̇a = −k_attr θa + k_rep θ̇rep with θ̇rep = ⟨Σ_o (ξa − Co)/‖ξa − Co‖², t⟩ / r_max, t the
    counter-clockwise tangent of the circle of radius r_max about the target at ξa (the thesis
    writes −k_rep θ̇rep with its clockwise angle convention; the effect, a push away from the
    obstacles, is the same).  θ̇a is bounded, integrated with dt, and θa is clamped to the
    "behind" side of the rest position.
    """

    def __init__(
        self,
        k_attr: float = 3.0,
        k_rep: float = 5.0,
        max_theta_dot: float = 1.5,
        max_swing: float = 3.0,
    ) -> None:
        self.k_attr = float(k_attr)
        self.k_rep = float(k_rep)
        self.max_theta_dot = float(max_theta_dot)
        self.max_swing = float(max_swing)
        self.theta_a: Optional[float] = None

    def reset(self) -> None:
        self.theta_a = None

    def update(
        self, target_xy, heading, side: str, r_max: float, obstacle_centers, dt: float
    ) -> Tuple[np.ndarray, float]:
        """Advance θa by ``dt`` and return (ξa, θa).  ``obstacle_centers`` exclude the target."""
        target_xy = np.asarray(target_xy, float)
        rest_dir = _rot(np.pi / 2 if side == "left" else -np.pi / 2) @ np.asarray(heading, float)
        # "behind" is counter-clockwise from the left rest position, clockwise from the right one
        back = 1.0 if side == "left" else -1.0
        if self.theta_a is None:  # Alg. 5 l. 5-6
            self.theta_a = 0.0
            return target_xy + r_max * rest_dir, 0.0
        xa = target_xy + r_max * (_rot(self.theta_a) @ rest_dir)
        centers = np.asarray(obstacle_centers, float).reshape(-1, 2)
        theta_dot_rep = 0.0
        if centers.shape[0]:
            rep = xa - centers
            n2 = np.sum(rep * rep, axis=1)
            ok = n2 > 1e-12
            tot = np.sum(rep[ok] / n2[ok, None], axis=0)  # Alg. 5 l. 13: unit / distance
            radial = (xa - target_xy) / max(r_max, 1e-9)
            tangent = np.array([-radial[1], radial[0]])
            theta_dot_rep = float(tot @ tangent) / max(r_max, 1e-9)  # l. 18
        theta_dot = (
            -self.k_attr * self.theta_a + self.k_rep * theta_dot_rep
        )  # Eq. 5.33, angular spring of the local attractor
        theta_dot = float(np.clip(theta_dot, -self.max_theta_dot, self.max_theta_dot))  # l. 21
        theta = self.theta_a + dt * theta_dot  # l. 23
        if not np.isfinite(theta):
            theta = 0.0
        # l. 27-31: never ahead of the rest position; at most max_swing behind it
        theta = float(np.clip(back * theta, 0.0, self.max_swing)) * back
        self.theta_a = theta
        return target_xy + r_max * (_rot(theta) @ rest_dir), theta


def _diagonal_gamma(points, centers, axes, angles, refs) -> np.ndarray:
    """Γ of points[k] w.r.t. ellipse k only (K,), via the shared Alg. 2 geometry."""
    from pipeline.planning.modulation import _ray_geometry

    d = (points - centers)[None]
    return _ray_geometry(
        d, np.cos(angles), np.sin(angles), axes, centers, refs, 1, 1.0, gamma_only=True
    )[0][0]


def project_equilibrium_outside(
    attractor,
    attractor_velocity,
    gain: float,
    centers,
    axes,
    angles,
    ref_points,
    toward,
    clearance: float = 0.05,
    iterations: int = 4,
    velocities=None,
) -> Tuple[np.ndarray, bool]:
    """§5.9: shift ξa so that the DS equilibrium is outside every obstacle (cases c, d).

    Seen from obstacle k (moving with v_k), the modulated relative field −A(ξ − ξa) + ξ̇a − v_k
    has its equilibrium at ξ*_k = ξa + (ξ̇a − v_k)/A: for a static obstacle the thesis's point
    ξa + ξ̇a/A, for the target obstacle (v_k = ξ̇a) the attractor itself.  Each ξ*_k inside its
    obstacle (grown by ``clearance``) is pushed out along the ray from the obstacle's reference
    point (towards ``toward`` — the robot — in case (d), ξ*_k = ξr), and ξa moves by the same
    amount; a few passes handle clusters.  Returns (new attractor, moved?).
    """
    xa = np.asarray(attractor, float).copy()
    centers = np.asarray(centers, float).reshape(-1, 2)
    n = centers.shape[0]
    if n == 0:
        return xa, False
    va = np.asarray(attractor_velocity, float)
    vel = np.zeros((n, 2)) if velocities is None else np.asarray(velocities, float).reshape(-1, 2)
    offsets = (va - vel) / gain  # ξ*_k − ξa
    grown = np.asarray(axes, float) + clearance
    angles = np.asarray(angles, float).reshape(-1)
    refs = np.asarray(ref_points, float).reshape(-1, 2)
    moved = False
    bound2 = np.max(grown, axis=1) ** 2  # bounding circles of the grown ellipses
    for _ in range(iterations):
        eq = xa + offsets  # (N, 2): obstacle k's own equilibrium
        dc = centers - eq
        dc2 = dc[:, 0] ** 2 + dc[:, 1] ** 2
        if (dc2 > bound2).all():
            break  # cheap exit: outside every bounding circle
        # Γ of ξ*_k w.r.t. obstacle k only (the diagonal of the (N, N) evaluation)
        gamma = np.full(n, np.inf)
        cand = np.flatnonzero(dc2 <= bound2)
        gamma[cand] = _diagonal_gamma(
            eq[cand], centers[cand], grown[cand], angles[cand], refs[cand]
        )
        k = int(np.argmin(gamma))
        if not gamma[k] < 1.0:
            break
        moved = True
        # the ray origin _ray_geometry used: the reference point if strictly inside, else the centre
        c_k, s_k = np.cos(angles[k]), np.sin(angles[k])
        rl = refs[k] - centers[k]
        loc = np.array([c_k * rl[0] + s_k * rl[1], -s_k * rl[0] + c_k * rl[1]]) / grown[k]
        origin = refs[k] if float(loc @ loc) < 1.0 - 1e-6 else centers[k]
        ray = eq[k] - origin
        g_k = float(gamma[k])
        if float(np.hypot(*ray)) < 1e-9 or g_k <= 0.0:  # case (d): equilibrium on the reference
            ray = np.asarray(toward, float) - origin
            if float(np.hypot(*ray)) < 1e-9:
                ray = np.array([1.0, 0.0])
            ray = 1e-6 * ray / np.hypot(*ray)
            g_k = float(
                _diagonal_gamma(
                    (origin + ray)[None],
                    centers[k : k + 1],
                    grown[k : k + 1],
                    angles[k : k + 1],
                    refs[k : k + 1],
                )[0]
            )
        # Γ = (|x − p|/R)^2  →  the boundary along the ray is at p + ray / sqrt(Γ)
        new_eq = origin + ray / np.sqrt(max(g_k, 1e-30)) * (1.0 + 1e-6)
        xa = xa + (new_eq - eq[k])
    return xa, moved
