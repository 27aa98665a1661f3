"""DBSCAN clustering of scan points + the radius-prior circle fit of our segment detector (alternative to thesis §7.3 K-means)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.perception.common import Detections
from pipeline.perception.segmentation import SegmentationConfig, fit_circles

__all__ = ["DBSCANConfig", "dbscan_labels", "detect_dbscan"]


@dataclass(frozen=True)
class DBSCANConfig:
    """``eps_m`` neighbourhood, ``min_samples`` core size; clusters wider than ``max_width_m``
    (walls) are dropped."""

    eps_m: float = field(
        default=0.25, metadata={"doc": "DBSCAN neighbourhood radius (m)", "range": "(0, 10]"}
    )
    min_samples: int = field(
        default=3,
        metadata={
            "doc": "DBSCAN: points within eps_m that make a core point",
            "range": "[1, 1000]",
        },
    )
    max_width_m: float = field(
        default=1.0,
        metadata={
            "doc": "clusters wider than this are walls and are dropped (m)",
            "range": "(0, 100]",
        },
    )


def dbscan_labels(points: np.ndarray, cfg: DBSCANConfig = DBSCANConfig()) -> np.ndarray:
    """DBSCAN label per point (-1 = noise)."""
    from sklearn.cluster import DBSCAN  # sklearn costs seconds to import; only when clustering

    pts = np.asarray(points, float).reshape(-1, 2)
    if pts.shape[0] == 0:
        return np.zeros(0, np.int64)
    return DBSCAN(eps=cfg.eps_m, min_samples=cfg.min_samples).fit_predict(pts).astype(np.int64)


def detect_dbscan(
    points: np.ndarray,
    viewpoints=None,
    cfg: DBSCANConfig = DBSCANConfig(),
    seg: SegmentationConfig = SegmentationConfig(),
) -> Detections:
    """``points[M,2]`` → circle detections; ``viewpoints[M,2]`` (sensor origin of each point,
    default the origin) place the initial centre behind the visible arc."""
    pts = np.asarray(points, float).reshape(-1, 2)
    if pts.shape[0] == 0:
        return Detections.empty()
    vp = np.zeros_like(pts) if viewpoints is None else np.asarray(viewpoints, float).reshape(-1, 2)
    lab = dbscan_labels(pts, cfg)
    use = lab >= 0
    if not use.any():
        return Detections.empty()
    pts, vp, lab = pts[use], vp[use], lab[use]
    n = int(lab.max()) + 1
    cnt = np.bincount(lab, minlength=n).astype(float)
    mean = (
        np.stack([np.bincount(lab, weights=pts[:, k], minlength=n) for k in range(2)], 1)
        / cnt[:, None]
    )
    vpm = (
        np.stack([np.bincount(lab, weights=vp[:, k], minlength=n) for k in range(2)], 1)
        / cnt[:, None]
    )
    dev = pts - mean[lab]
    spread = np.sqrt(np.bincount(lab, weights=np.sum(dev * dev, 1), minlength=n) / cnt)
    u = mean - vpm
    u /= np.maximum(np.hypot(u[:, 0], u[:, 1]), 1e-9)[:, None]
    c0 = mean + seg.radius_prior_m * u
    center, radius, rms = fit_circles(pts, lab, n, c0, seg)
    ok = (np.sqrt(6.0) * spread <= cfg.max_width_m) & (rms <= seg.max_rms_m)
    return Detections.circles(center[ok], radius[ok], n_points=cnt[ok].astype(np.int64))
