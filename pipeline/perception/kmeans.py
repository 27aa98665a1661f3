"""The thesis' K-means obstacle detector: sklearn KMeans, centroid fusion (Alg 11), full/diag/spherical shapes (Eq 7.34–7.37) and label association across frames (Alg 12) (thesis §7.3)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Optional, Tuple

import numpy as np

from pipeline.perception.common import SQRT3, Detections, cov_to_ellipse

__all__ = [
    "KMeansConfig",
    "fuse_centroids",
    "change_labels",
    "cluster_shapes",
    "detect_kmeans",
    "KMeansDetector",
]

SHAPES = ("full", "diag", "spherical")


@dataclass(frozen=True)
class KMeansConfig:
    """Thesis §7.3/§8.1 values: K = 10, max_iter = 20, n_init = 3, d_fuse = 0.7 m, 'spherical'.

    ``min_points`` drops clusters with fewer points (a stray beam is not a person).
    """

    n_clusters: int = field(
        default=10, metadata={"doc": "K of K-means (§7.3: 10)", "range": "[1, 100]"}
    )
    max_iter: int = field(
        default=20, metadata={"doc": "K-means iterations per run (§7.3: 20)", "range": "[1, 1000]"}
    )
    n_init: int = field(
        default=3, metadata={"doc": "K-means restarts, best kept (§7.3: 3)", "range": "[1, 100]"}
    )
    d_fuse_m: float = field(
        default=0.7,
        metadata={
            "doc": "clusters whose centroids are closer are fused (Alg. 11, d_fuse) (m)",
            "range": "[0, 10]",
        },
    )
    shape: str = field(
        default="spherical",
        metadata={
            "doc": "cluster shape: spherical (radius = max distance to the centroid, Eq. 7.37), full or diag ellipse from the covariance (Eq. 7.34-7.36)"
        },
    )
    min_points: int = field(
        default=2, metadata={"doc": "clusters with fewer points are dropped", "range": "[1, 1000]"}
    )
    literal_thesis_axes: bool = field(
        default=False,
        metadata={
            "used_when": ("shape", ("full", "diag")),
            "doc": "semi-axes √3 × the variances as written in Eq. 7.34-7.35 (false: √3 × the standard deviations)",
        },
    )


def fuse_centroids(centroids: np.ndarray, d_fuse_m: float = 0.7) -> Tuple[np.ndarray, np.ndarray]:
    """Alg 11: greedily average centroids closer than ``d_fuse_m`` to an unfused seed centroid.

    Returns the fused centroids ``[F,2]`` and ``link_labels[K]`` (0-based: original cluster k
    → fused index).  Unlike the listing, a centroid already taken is not fused twice.
    """
    c = np.asarray(centroids, float).reshape(-1, 2)
    k = c.shape[0]
    link = np.full(k, -1, np.int64)
    out: list = []
    d = np.hypot(c[:, None, 0] - c[None, :, 0], c[:, None, 1] - c[None, :, 1])
    for i in range(k):
        if link[i] >= 0:
            continue
        grp = np.nonzero((d[i] < d_fuse_m) & (link < 0))[0]
        grp = grp[grp >= i]
        link[grp] = len(out)
        out.append(c[grp].mean(axis=0))
    return (np.array(out).reshape(-1, 2), link)


def change_labels(
    new_vect: np.ndarray,
    old_vect: Optional[np.ndarray],
    n: int,
    labels: Optional[np.ndarray] = None,
):
    """Alg 12: reorder ``new_vect`` so that ``new[i]`` is the centroid nearest to ``old[i]``.

    Both are padded with ``[inf, inf]`` rows to length ``n`` (line 9–10).  We solve the
    nearest-assignment of line 13–17 as a Hungarian assignment, so two new centroids cannot
    take the same slot.  ``labels`` (fused label of each point or each unfused centroid) are
    mapped to the new slots.  Returns ``(new_padded[n,2], perm, new_labels)`` where
    ``perm[j]`` is the slot of the j-th new centroid.
    """
    nv = np.asarray(new_vect, float).reshape(-1, 2)
    la = min(nv.shape[0], n)
    nv = nv[:la]
    new_p = np.full((n, 2), np.inf)
    new_p[:la] = nv
    old_p = np.full((n, 2), np.inf)
    if old_vect is not None:
        ov = np.asarray(old_vect, float).reshape(-1, 2)[:n]
        old_p[: ov.shape[0]] = ov
    with np.errstate(invalid="ignore"):
        d = np.hypot(new_p[:, None, 0] - old_p[None, :, 0], new_p[:, None, 1] - old_p[None, :, 1])
    fin_new = np.isfinite(new_p).all(axis=1)
    fin_old = np.isfinite(old_p).all(axis=1)
    # inf/NaN costs: a real centroid prefers a real old one (1e3), padding goes with padding (0).
    cost = np.where(np.isfinite(d), d, 1e3)
    cost[np.ix_(~fin_new, ~fin_old)] = 0.0
    from scipy.optimize import linear_sum_assignment  # scipy.optimize costs a second to import

    rows, cols = linear_sum_assignment(cost)
    slot = np.empty(n, np.int64)
    slot[rows] = cols
    out = np.full((n, 2), np.inf)
    out[slot] = new_p
    perm = slot[:la]
    new_labels = None if labels is None else perm[np.asarray(labels, np.int64)]
    return out, perm, new_labels


def cluster_shapes(
    points: np.ndarray,
    labels: np.ndarray,
    centers: np.ndarray,
    shape: str = "spherical",
    literal_thesis: bool = False,
):
    """Shapes of clusters (Eq 7.34–7.37), vectorised: returns ``axes[F,2]``, ``angle[F]``, ``count[F]``.

    'full': ellipse from ``np.cov`` of the cluster (axes √3·σ on the principal axes, see
    :func:`cov_to_ellipse`); 'diag': the same without the off-diagonal term (axis-aligned);
    'spherical': circle of radius max‖centroid − point‖ (Eq 7.37).
    """
    if shape not in SHAPES:
        raise ValueError(f"shape must be one of {SHAPES}, got {shape!r}")
    f = centers.shape[0]
    cnt = np.bincount(labels, minlength=f).astype(float)
    dev = points - centers[labels]
    if shape == "spherical":
        r = np.zeros(f)
        np.maximum.at(r, labels, np.hypot(dev[:, 0], dev[:, 1]))
        return np.stack([r, r], 1), np.zeros(f), cnt
    den = np.maximum(cnt - 1.0, 1.0)  # np.cov normalisation
    sxx = np.bincount(labels, weights=dev[:, 0] ** 2, minlength=f) / den
    syy = np.bincount(labels, weights=dev[:, 1] ** 2, minlength=f) / den
    sxy = np.bincount(labels, weights=dev[:, 0] * dev[:, 1], minlength=f) / den
    if shape == "diag":
        sxy = np.zeros(f)
    cov = np.stack([np.stack([sxx, sxy], 1), np.stack([sxy, syy], 1)], 1)
    axes, ang = cov_to_ellipse(cov, SQRT3, literal_thesis)
    if shape == "diag" and not literal_thesis:
        axes = SQRT3 * np.sqrt(np.stack([sxx, syy], 1))
        ang = np.zeros(f)
    return axes, ang, cnt


def detect_kmeans(points: np.ndarray, cfg: KMeansConfig = KMeansConfig(), seed: int = 0, init=None):
    """K-means (§7.3 steps 1–5, 7) on ``points[M,2]``: returns ``(Detections, fused_centroids,
    point_labels)``; ``init`` optionally warm-starts the centroids."""
    pts = np.asarray(points, float).reshape(-1, 2)
    m = pts.shape[0]
    if m == 0:
        return Detections.empty(), np.zeros((0, 2)), np.zeros(0, np.int64)
    k = min(cfg.n_clusters, m)
    from sklearn.cluster import KMeans  # sklearn costs seconds to import; only when clustering

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # duplicate points → fewer distinct clusters
        if init is not None and len(init) == k:
            km = KMeans(
                n_clusters=k,
                init=np.asarray(init, float),
                n_init=1,
                max_iter=cfg.max_iter,
                random_state=seed,
            )
        else:
            km = KMeans(n_clusters=k, max_iter=cfg.max_iter, n_init=cfg.n_init, random_state=seed)
        lab = km.fit_predict(pts)
    fused, link = fuse_centroids(km.cluster_centers_, cfg.d_fuse_m)
    plab = link[lab]
    # Centroid of a fused cluster = mean of its points (Alg 11 averages the centroids; the
    # point mean weighs them by their support, which is what the shape step uses anyway).
    f = fused.shape[0]
    cnt = np.bincount(plab, minlength=f).astype(float)
    present = cnt > 0
    cen = fused.copy()
    cen[present] = (
        np.stack([np.bincount(plab, weights=pts[:, j], minlength=f) for j in range(2)], 1)[present]
        / cnt[present, None]
    )
    axes, ang, cnt = cluster_shapes(pts, plab, cen, cfg.shape, cfg.literal_thesis_axes)
    ok = cnt >= cfg.min_points
    det = Detections(
        center=cen[ok], axes_m=axes[ok], angle_rad=ang[ok], n_points=cnt[ok].astype(np.int64)
    )
    return det, cen[ok], plab


class KMeansDetector:
    """K-means detector with the thesis' label persistence (Alg 12) across frames."""

    def __init__(self, cfg: KMeansConfig = KMeansConfig(), seed: int = 0):
        self.cfg = cfg
        self.seed = int(seed)
        self.reset()

    def reset(self) -> None:
        self.walls = Detections.empty()  # emits no static segments (Detector protocol)
        self.old_vect: Optional[np.ndarray] = None
        self.slots = np.zeros(0, np.int64)

    def detect(self, sp, t_s: float, people) -> Detections:
        pts = sp.points if hasattr(sp, "points") else np.asarray(sp, float)
        det, cen, _ = detect_kmeans(pts, self.cfg, self.seed)
        padded, perm, _ = change_labels(cen, self.old_vect, max(self.cfg.n_clusters, len(cen)))
        self.old_vect = padded
        self.slots = perm
        return det
