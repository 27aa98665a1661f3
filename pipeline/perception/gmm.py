"""Gaussian-mixture obstacle models: sklearn GMM(15) with warm start, periodic reset and component fusion (thesis §7.2.3, Alg 9), and approaches 1–2 with known centroids (§7.2.1–7.2.2, Eq 7.30–7.31)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Optional

import numpy as np

from pipeline.perception.common import SQRT3, Detections, cov_to_ellipse
from pipeline.perception.lof import LOFConfig, lof_inlier_mask

__all__ = [
    "GMMConfig",
    "GMMApproachConfig",
    "full_covariances",
    "fuse_components",
    "detect_gmm",
    "GMMDetector",
    "mirror_points",
    "detect_gmm_approach",
]

if TYPE_CHECKING:
    from sklearn.mixture import GaussianMixture


@dataclass(frozen=True)
class GMMConfig:
    """Thesis §7.2.3 Test 4/6: 15 components, 'full' (or 'diag'/'spherical'), warm start,
    reset every T_reset = 1 s, max_iter 20, fusion distance d_fuse = 0.7 m (Alg 9).

    ``min_weight`` drops components with (almost) no support (the thesis' "reduces the number
    of components automatically").  ``fuse_cov`` = "sum" sums the fused covariances as Alg 9
    line 20 does; "mean" averages them.
    """

    n_components: int = field(
        default=15,
        metadata={"doc": "Gaussian components of the mixture (§7.2.3: 15)", "range": "[1, 100]"},
    )
    covariance_type: str = field(
        default="full", metadata={"doc": "sklearn covariance type: full, diag or spherical"}
    )
    warm_start: bool = field(
        default=True, metadata={"doc": "start each fit from the previous frame's mixture"}
    )
    reset_period_s: float = field(
        default=1.0,
        metadata={
            "doc": "with warm_start, fit from scratch every this long (T_reset, §7.2.3) (s)",
            "range": "[0, 10000]",
        },
    )
    max_iter: int = field(
        default=20, metadata={"doc": "EM iterations per fit (§7.2.3: 20)", "range": "[1, 1000]"}
    )
    d_fuse_m: float = field(
        default=0.7,
        metadata={
            "doc": "components whose means are closer are fused (Alg. 9, d_fuse) (m)",
            "range": "[0, 10]",
        },
    )
    min_weight: float = field(
        default=0.01,
        metadata={"doc": "components with a smaller mixture weight are dropped", "range": "[0, 1]"},
    )
    reg_covar: float = field(
        default=1e-4,
        metadata={
            "doc": "sklearn reg_covar: added to the covariance diagonals (m²)",
            "range": "(0, 1]",
        },
    )
    fuse_cov: str = field(
        default="sum",
        metadata={"doc": "fused covariance: sum (Alg. 9 line 20) or mean of the fused components'"},
    )
    literal_thesis_axes: bool = field(
        default=False,
        metadata={
            "doc": "semi-axes √3 × the variances as written in Eq. 7.32-7.33 (false: √3 × the standard deviations)"
        },
    )


def full_covariances(gm: GaussianMixture) -> np.ndarray:
    """The fitted covariances as ``[K,2,2]`` whatever the covariance type."""
    c = gm.covariances_
    k = gm.means_.shape[0]
    t = gm.covariance_type
    if t == "full":
        return np.asarray(c).reshape(k, 2, 2)
    if t == "diag":
        out = np.zeros((k, 2, 2))
        out[:, 0, 0], out[:, 1, 1] = c[:, 0], c[:, 1]
        return out
    if t == "spherical":
        out = np.zeros((k, 2, 2))
        out[:, 0, 0] = out[:, 1, 1] = c
        return out
    return np.broadcast_to(np.asarray(c), (k, 2, 2)).copy()  # tied


def fuse_components(means: np.ndarray, covs: np.ndarray, d_fuse_m: float = 0.7, mode: str = "sum"):
    """Alg 9: greedily average means closer than ``d_fuse_m`` to an unfused seed; sum (line 20)
    or average their covariances.  Returns ``(means[F,2], covs[F,2,2], counts[F])``."""
    mu = np.asarray(means, float).reshape(-1, 2)
    cv = np.asarray(covs, float).reshape(-1, 2, 2)
    k = mu.shape[0]
    taken = np.zeros(k, bool)
    d = np.hypot(mu[:, None, 0] - mu[None, :, 0], mu[:, None, 1] - mu[None, :, 1])
    om, oc, on = [], [], []
    for i in range(k):
        if taken[i]:
            continue
        grp = np.nonzero((d[i] < d_fuse_m) & ~taken)[0]
        grp = grp[grp >= i]
        taken[grp] = True
        om.append(mu[grp].mean(0))
        oc.append(cv[grp].sum(0) if mode == "sum" else cv[grp].mean(0))
        on.append(len(grp))
    return np.array(om).reshape(-1, 2), np.array(oc).reshape(-1, 2, 2), np.array(on, np.int64)


def _fit(gm: GaussianMixture, pts: np.ndarray) -> GaussianMixture:
    from sklearn.exceptions import ConvergenceWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        gm.fit(pts)
    return gm


def _to_detections(means, covs, weights, n_points, cfg_min_weight, d_fuse_m, fuse_mode, literal):
    keep = weights >= cfg_min_weight
    means, covs, n_points = means[keep], covs[keep], n_points[keep]
    fm, fc, _ = fuse_components(means, covs, d_fuse_m, fuse_mode)
    axes, ang = cov_to_ellipse(fc, SQRT3, literal)
    # Support of each fused component: points of the components fused into it.
    return Detections(
        center=fm,
        axes_m=axes,
        angle_rad=ang,
        n_points=np.full(fm.shape[0], max(int(n_points.sum()) // max(len(fm), 1), 1)),
    )


def detect_gmm(
    points: np.ndarray,
    cfg: GMMConfig = GMMConfig(),
    seed: int = 0,
    model: Optional[GaussianMixture] = None,
):
    """One GMM fit (§7.2.3) + Alg 9 fusion on ``points[M,2]``; returns ``(Detections, model)``.

    Pass the previous ``model`` to warm-start (``cfg.warm_start``).  With fewer points than
    components the number of components is reduced to M // 2 (at least 1).
    """
    pts = np.asarray(points, float).reshape(-1, 2)
    m = pts.shape[0]
    if m < 2:
        return Detections.empty(), None
    k = min(cfg.n_components, max(m // 2, 1))
    from sklearn.mixture import GaussianMixture  # sklearn costs seconds to import

    if model is None or model.n_components != k or not cfg.warm_start:
        model = GaussianMixture(
            n_components=k,
            covariance_type=cfg.covariance_type,
            warm_start=cfg.warm_start,
            max_iter=cfg.max_iter,
            reg_covar=cfg.reg_covar,
            random_state=seed,
        )
    model = _fit(model, pts)
    if not (np.isfinite(model.means_).all() and np.isfinite(model.weights_).all()):
        return Detections.empty(), None
    covs = full_covariances(model)
    counts = model.weights_ * m
    det = _to_detections(
        model.means_,
        covs,
        model.weights_,
        counts,
        cfg.min_weight,
        cfg.d_fuse_m,
        cfg.fuse_cov,
        cfg.literal_thesis_axes,
    )
    return det, model


class GMMDetector:
    """GMM detector with warm start reset every ``reset_period_s`` (Test 4), optional LOF."""

    def __init__(
        self, cfg: GMMConfig = GMMConfig(), seed: int = 0, lof: Optional[LOFConfig] = None
    ):
        self.cfg, self.seed, self.lof = cfg, int(seed), lof
        self.reset()

    def reset(self) -> None:
        self.walls = Detections.empty()  # emits no static segments (Detector protocol)
        self.model: Any = None  # the previous frame's GaussianMixture (warm start)
        self.t_reset: Optional[float] = None

    def detect(self, sp, t_s: float, people) -> Detections:
        pts = sp.points if hasattr(sp, "points") else np.asarray(sp, float)
        if self.lof is not None:
            pts = pts[lof_inlier_mask(pts, self.lof)]
        if (
            self.t_reset is None
            or not np.isfinite(t_s)
            or t_s - self.t_reset >= self.cfg.reset_period_s
            or t_s < self.t_reset
        ):
            self.model = None
            self.t_reset = t_s if np.isfinite(t_s) else None
        det, self.model = detect_gmm(pts, self.cfg, self.seed, self.model)
        return det


@dataclass(frozen=True)
class GMMApproachConfig:
    """Approaches 1–2 (§7.2.1–7.2.2): points assigned to the nearest known centroid within
    ``max_assign_m``; approach 1 fits K = 2 'full' components per cluster (points shrunk by
    r_robot + ε_safe, Eq 7.30) and reports their moment-matched union; approach 2 mirrors the
    points about the centroid (Eq 7.31) and fits one ``covariance_type`` component."""

    max_assign_m: float = field(
        default=1.0,
        metadata={
            "doc": "a point is assigned to the nearest people detection within this (m)",
            "range": "(0, 10]",
        },
    )
    covariance_type: str = field(
        default="spherical",
        metadata={
            "used_when": ("method", ("gmm_approach2",)),
            "doc": "covariance type of the one component fitted per person (Eq. 7.31)",
        },
    )
    min_points: int = field(
        default=2,
        metadata={"doc": "people with fewer assigned points are dropped", "range": "[1, 1000]"},
    )
    max_iter: int = field(
        default=20, metadata={"doc": "EM iterations per fit", "range": "[1, 1000]"}
    )


def mirror_points(points: np.ndarray, centroid) -> np.ndarray:
    """Eq 7.31: M = −(p − c) + c, i.e. the points reflected through the centroid."""
    c = np.asarray(centroid, float).reshape(1, 2)
    return 2.0 * c - np.asarray(points, float).reshape(-1, 2)


def detect_gmm_approach(
    points: np.ndarray,
    centroids: np.ndarray,
    approach: int = 2,
    cfg: GMMApproachConfig = GMMApproachConfig(),
    seed: int = 0,
) -> Detections:
    """GMM approach 1 or 2 on ``points[M,2]`` with known obstacle ``centroids[P,2]``."""
    pts = np.asarray(points, float).reshape(-1, 2)
    cen = np.asarray(centroids, float).reshape(-1, 2)
    cen = cen[np.isfinite(cen).all(axis=1)]
    if pts.shape[0] == 0 or cen.shape[0] == 0:
        return Detections.empty()
    from sklearn.mixture import GaussianMixture  # sklearn costs seconds to import

    d = np.hypot(pts[:, None, 0] - cen[None, :, 0], pts[:, None, 1] - cen[None, :, 1])
    lab = np.argmin(d, axis=1)
    near = d[np.arange(len(pts)), lab] <= cfg.max_assign_m
    out_c, out_cov, out_n = [], [], []
    for j in range(cen.shape[0]):
        cp = pts[near & (lab == j)]
        if cp.shape[0] < cfg.min_points:
            continue
        if approach == 1:
            k = 2 if cp.shape[0] >= 4 else 1
            gm = _fit(
                GaussianMixture(
                    n_components=k,
                    covariance_type="full",
                    max_iter=cfg.max_iter,
                    reg_covar=1e-4,
                    random_state=seed,
                ),
                cp,
            )
            w = gm.weights_
            mu = (w[:, None] * gm.means_).sum(0)
            dm = gm.means_ - mu
            cov = (w[:, None, None] * (gm.covariances_ + dm[:, :, None] * dm[:, None, :])).sum(0)
        else:
            both = np.concatenate([cp, mirror_points(cp, cen[j])])
            gm = _fit(
                GaussianMixture(
                    n_components=1,
                    covariance_type=cfg.covariance_type,
                    max_iter=cfg.max_iter,
                    reg_covar=1e-4,
                    random_state=seed,
                ),
                both,
            )
            mu = gm.means_[0]
            cov = full_covariances(gm)[0]
        out_c.append(mu)
        out_cov.append(cov)
        out_n.append(cp.shape[0])
    if not out_c:
        return Detections.empty()
    axes, ang = cov_to_ellipse(np.array(out_cov))
    return Detections(center=np.array(out_c), axes_m=axes, angle_rad=ang, n_points=np.array(out_n))
