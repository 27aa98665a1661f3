"""Local Outlier Factor removal of spurious scan points before clustering (thesis §7.2.3, "Outliers exclusion")."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

__all__ = ["LOFConfig", "lof_inlier_mask", "remove_outliers"]


@dataclass(frozen=True)
class LOFConfig:
    """sklearn LocalOutlierFactor parameters of the thesis' Test 1 (§7.2.3); n_jobs = 1."""

    n_neighbors: int = field(
        default=20,
        metadata={
            "doc": "sklearn LocalOutlierFactor n_neighbors (§7.2.3 Test 1)",
            "range": "[1, 1000]",
        },
    )
    contamination: float = field(
        default=0.1, metadata={"doc": "share of points removed as outliers", "range": "(0, 0.5]"}
    )
    algorithm: str = field(
        default="ball_tree",
        metadata={"doc": "sklearn neighbour search: ball_tree, kd_tree, brute or auto"},
    )
    leaf_size: int = field(
        default=30, metadata={"doc": "leaf size of the ball or kd tree", "range": "[1, 1000]"}
    )
    n_jobs: int = field(
        default=1, metadata={"doc": "parallel jobs of the neighbour search", "range": "[1, 64]"}
    )


def lof_inlier_mask(points: np.ndarray, cfg: LOFConfig = LOFConfig()) -> np.ndarray:
    """Boolean ``[M]``: True for inliers.  Fewer than 3 points are all kept; with M ≤
    ``n_neighbors`` the neighbourhood shrinks to M − 1 (sklearn would warn and do the same)."""
    pts = np.asarray(points, float).reshape(-1, 2)
    m = pts.shape[0]
    if m < 3:
        return np.ones(m, bool)
    from sklearn.neighbors import LocalOutlierFactor  # sklearn costs seconds to import

    lof = LocalOutlierFactor(
        n_neighbors=min(cfg.n_neighbors, m - 1),
        contamination=cfg.contamination,
        algorithm=cfg.algorithm,
        leaf_size=cfg.leaf_size,
        n_jobs=cfg.n_jobs,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return lof.fit_predict(pts) == 1


def remove_outliers(points: np.ndarray, cfg: LOFConfig = LOFConfig()) -> np.ndarray:
    """``points[M,2]`` without the LOF outliers."""
    pts = np.asarray(points, float).reshape(-1, 2)
    return pts[lof_inlier_mask(pts, cfg)]
