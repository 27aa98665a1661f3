"""Thesis-equivalent baselines, for ``qolo bench`` ratios only (never used by the planner).

* :func:`loop_modulated_velocity` — Alg. 2 + Alg. 3 as written: a Python loop over obstacles,
  the ray/ellipse intersection through the line y = m x + q and ``np.roots`` (Alg. 2 l. 22-38),
  E D E⁻¹ with ``np.linalg.inv``, the product-form weights of Eq. 5.17 with nested loops
  (Alg. 3 l. 28-39), κ per obstacle (l. 52-58).  Same numbers as the vectorised default mode
  with ``tail_effect=True``, no obstacle velocity decay, no influence radius, no saturation
  (checked in the tests) — only slower.
* :func:`sampling_reference_points` — the library's style of ``update_reference_points``: a Python
  loop over pairs, an inexact boundary-sampling intersection test (``exact=False``) or an
  iterative optimisation of max(q1, q2) with scipy (``exact=True``), union-find in Python and the
  mean of the sampled intersection points as the shared reference point.
* :class:`ThesisPlanner` — the DS planner with the velocity of :func:`loop_modulated_velocity`
  and the obstacle centres as reference points: the thesis's planner in closed loop.
"""

from __future__ import annotations

from typing import List, Tuple

import numpy as np
from scipy.optimize import minimize

from pipeline.planning.modulation import ModulationResult, ellipse_gamma, saturate
from pipeline.planning.planner import DSPlanner

__all__ = ["ThesisPlanner", "loop_modulated_velocity", "sampling_reference_points"]


def _rot(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def _alg2(xi, rx, ry, C, theta, xi_r):
    """Alg. 2: modulation matrix and Γ for one ellipse (h = 1)."""
    Rm, Rp = _rot(-theta), _rot(theta)
    x0 = Rm @ (xi - C) + C
    r0 = Rm @ (xi_r - C) + C
    # the thesis's line/ellipse quadratic, written about the centre (origin-shifted)
    p, q_ = x0 - C, r0 - C
    if abs(p[0] - q_[0]) < 1e-12:
        xs = np.array([p[0], p[0]])
        ys_all = [ry * np.sqrt(max(0.0, 1 - (p[0] / rx) ** 2)) * s for s in (1, -1)]
        cands = [np.array([p[0], y]) for y in ys_all]
    else:
        m = (p[1] - q_[1]) / (p[0] - q_[0])
        qq = p[1] - m * p[0]
        a = 1.0 / rx**2 + m**2 / ry**2
        b = 2.0 * m * qq / ry**2
        c = qq**2 / ry**2 - 1.0
        xs = np.real(np.roots([a, b, c]))
        cands = []
        for xe in xs:
            for s in (1.0, -1.0):
                cands.append(np.array([xe, s * ry * np.sqrt(max(0.0, 1 - (xe / rx) ** 2))]))
    # the edge point is the one in the direction from ξr to ξ (Alg. 2 l. 39)
    dirn = (p - q_) / max(np.linalg.norm(p - q_), 1e-300)
    best, best_score = cands[0], -np.inf
    for cand in cands:
        v = cand - q_
        nv = np.linalg.norm(v)
        if nv < 1e-12:
            continue
        line_err = abs(v[0] * dirn[1] - v[1] * dirn[0])
        score = (v @ dirn) / nv - 10.0 * line_err
        if score > best_score:
            best, best_score = cand, score
    e0 = np.array([-best[1] / ry**2, best[0] / rx**2])  # tangent ⟂ normal (Alg. 2 l. 42-44)
    e = Rp @ e0
    e = e / np.linalg.norm(e)
    edge = Rp @ best + C
    r = (xi - xi_r) / np.linalg.norm(xi - xi_r)
    E = np.column_stack([r, e])
    d = np.linalg.norm(edge - xi_r)
    gamma = (np.linalg.norm(xi - xi_r) / d) ** 2
    D = np.diag([1 - 1 / gamma, 1 + 1 / gamma])
    return E @ D @ np.linalg.inv(E), gamma


def loop_modulated_velocity(xi, f, obstacles: List[dict]) -> np.ndarray:
    """Alg. 3 with a Python loop; ``obstacles`` = dicts (center, axes, angle, ref, lin_vel, ang_vel)."""
    xi = np.asarray(xi, float)
    nf = np.asarray(f, float)
    n_obs = len(obstacles)
    if n_obs == 0:
        return nf.copy()
    gammas, mods, mags, dirs = [], [], [], []
    for ob in obstacles:
        d = xi - ob["center"]
        obs_vel = np.asarray(ob.get("lin_vel", (0.0, 0.0)), float) + ob.get(
            "ang_vel", 0.0
        ) * np.array([-d[1], d[0]])
        M, g = _alg2(
            xi,
            ob["axes"][0],
            ob["axes"][1],
            np.asarray(ob["center"], float),
            ob["angle"],
            np.asarray(ob.get("ref", ob["center"]), float),
        )
        v = M @ (nf - obs_vel) + obs_vel
        mg = np.linalg.norm(v)
        gammas.append(g)
        mods.append(v)
        mags.append(mg)
        dirs.append(v / mg if mg > 0 else v)
    G = np.array(gammas) - 1.0
    W = []
    for j in range(n_obs):
        num = np.prod(np.delete(G, j))
        den = 0.0
        for k in range(n_obs):
            den += np.prod(np.delete(G, k))
        W.append(num / den)
    magn = sum(w * m for w, m in zip(W, mags))
    n = np.linalg.norm(nf)
    nfu = nf / n if n != 0 else nf
    ef = np.array([-nfu[1], nfu[0]])
    Rf = np.column_stack([nfu, ef])
    kbar = 0.0
    for j in range(n_obs):
        nh = Rf.T @ dirs[j]
        kappa = np.arccos(np.clip(nh[0], -1, 1))
        kbar += W[j] * (kappa if nh[1] >= 0 else -kappa)
    nbar = Rf @ np.array([np.cos(abs(kbar)), np.sin(abs(kbar)) * np.sign(kbar)])
    return nbar * magn


def _inside(p, c, A) -> bool:
    d = p - c
    return float(d @ A @ d) <= 1.0


def _mat(ax, th):
    R = _rot(th)
    return R @ np.diag(1.0 / np.asarray(ax, float) ** 2) @ R.T


def sampling_reference_points(
    centers, axes, angles, exact: bool = False, n_samples: int = 64
) -> Tuple[np.ndarray, np.ndarray]:
    """Library-style reference-point update (slow on purpose; see the module docstring)."""
    centers = np.asarray(centers, float)
    n = len(centers)
    mats = [_mat(axes[k], angles[k]) for k in range(n)]
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    inter_pts = {}
    th = np.linspace(0, 2 * np.pi, n_samples, endpoint=False)
    for i in range(n):
        for j in range(i + 1, n):
            pts = []
            if exact:

                def obj(p, i=i, j=j):
                    d1, d2 = p - centers[i], p - centers[j]
                    return max(d1 @ mats[i] @ d1, d2 @ mats[j] @ d2)

                res = minimize(
                    obj,
                    0.5 * (centers[i] + centers[j]),
                    method="Nelder-Mead",
                    options={"xatol": 1e-10, "fatol": 1e-12, "maxiter": 2000},
                )
                if res.fun <= 1.0:
                    pts.append(res.x)
            else:
                for k in range(n_samples):
                    p = centers[i] + _rot(angles[i]) @ np.array(
                        [axes[i][0] * np.cos(th[k]), axes[i][1] * np.sin(th[k])]
                    )
                    if _inside(p, centers[j], mats[j]):
                        pts.append(p)
                if _inside(centers[i], centers[j], mats[j]):
                    pts.append(centers[i])
                if _inside(centers[j], centers[i], mats[i]):
                    pts.append(centers[j])
            if pts:
                parent[find(i)] = find(j)
                inter_pts[(i, j)] = np.mean(pts, axis=0)
    labels = np.array([find(i) for i in range(n)])
    refs = centers.copy()
    for lab in set(labels.tolist()):
        members = [k for k in range(n) if labels[k] == lab]
        if len(members) < 2:
            continue
        cand = [p for (i, j), p in inter_pts.items() if labels[i] == lab]
        refs[members] = np.mean(cand, axis=0) if cand else centers[members[0]]
    _, labels = np.unique(labels, return_inverse=True)
    return refs, labels


class ThesisPlanner(DSPlanner):
    """DSPlanner with the thesis's per-obstacle Python loop (Alg. 2 + 3) for the velocity.

    Attractor handling, the target as obstacle and the §5.9 projection are the planner's own;
    reference points are the obstacle centres (the thesis did not use the library update in
    closed loop); the velocity is saturated as in Eq. 8.3 (max_ds, the DS speed saturation).  The
    thesis-configuration baseline ``qolo bench`` compares our planner with.
    """

    def _reference_points(self, arr, update):
        return arr.centers.copy()

    def _modulate(self, pts, f, arr, refs, xa):
        if pts.shape[0] != 1 or not arr.n:
            return super()._modulate(pts, f, arr, refs, xa)
        obs = [
            dict(
                center=arr.centers[k],
                axes=arr.axes[k],
                angle=float(arr.angles[k]),
                ref=refs[k],
                lin_vel=arr.velocities[k],
                ang_vel=float(arr.angular_velocities[k]),
            )
            for k in range(arr.n)
        ]
        with np.errstate(all="ignore"):
            v = loop_modulated_velocity(pts[0], f[0], obs)
        v = saturate(np.where(np.isfinite(v), v, 0.0).reshape(1, 2), self.config.max_speed_mps)
        gamma, _, _ = ellipse_gamma(pts, arr.centers, arr.axes, arr.angles)
        inside = np.array([bool(np.any(gamma[0] < 1.0))])
        return ModulationResult(v, gamma, np.zeros_like(gamma), inside, np.ones_like(gamma, bool))
