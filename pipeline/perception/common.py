"""Shared perception data (per-frame detections) and covariance/ellipse geometry (thesis Eq 7.32–7.37)."""

from __future__ import annotations

import contextlib
import importlib
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "Detections",
    "cov_to_ellipse",
    "SQRT3",
    "SingleThread",
]

SQRT3 = float(np.sqrt(3.0))


def _ro(a, shape_tail, dtype=np.float64):
    arr = np.array(a, dtype=dtype, copy=True)
    if arr.size == 0:
        arr = np.zeros((0,) + shape_tail, dtype=dtype)
    arr = arr.reshape((-1,) + shape_tail)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Detections:
    """One frame of detected obstacles (before tracking), world frame.

    ``center[K,2]``; ``axes_m[K,2]`` semi-axes; ``angle_rad[K]`` ellipse orientation;
    ``n_points[K]`` scan points supporting each detection.  K = 0 is valid.
    """

    center: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    axes_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    angle_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    n_points: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def __post_init__(self) -> None:
        c = _ro(self.center, (2,))
        k = c.shape[0]
        ax = _ro(self.axes_m, (2,)) if np.size(self.axes_m) else np.full((k, 2), 0.25)
        ang = _ro(self.angle_rad, ()) if np.size(self.angle_rad) else np.zeros(k)
        npt = _ro(self.n_points, (), np.int64) if np.size(self.n_points) else np.zeros(k, np.int64)
        # Drop any row with a non-finite value: downstream stages never see NaN.
        ok = np.isfinite(c.sum(axis=1) + ax.sum(axis=1) + ang)
        if not ok.all():
            c, ax, ang, npt = c[ok], ax[ok], ang[ok], npt[ok]
        for name, arr in (("center", c), ("axes_m", ax), ("angle_rad", ang), ("n_points", npt)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return int(self.center.shape[0])

    @classmethod
    def empty(cls) -> Detections:
        return cls()

    @classmethod
    def circles(cls, center, radius_m, n_points=None) -> Detections:
        center = np.asarray(center, dtype=float).reshape(-1, 2)
        r = np.broadcast_to(np.asarray(radius_m, dtype=float), (center.shape[0],))
        npt = np.zeros(center.shape[0], np.int64) if n_points is None else n_points
        return cls(
            center=center, axes_m=np.stack([r, r], axis=1), angle_rad=np.zeros(len(r)), n_points=npt
        )


def cov_to_ellipse(cov: np.ndarray, scale: float = SQRT3, literal_thesis: bool = False):
    """Semi-axes and angle of ellipses from 2×2 covariances ``cov[K,2,2]`` (Eq 7.32–7.35).

    The thesis writes ``d_x = √3·a, d_y = √3·d`` with ``a, d`` the *variances* on the diagonal:
    dimensionally a variance, not a length, and it ignores the tilt.  By default we use
    ``√3·σ`` along the principal axes (a uniform distribution of half-width h has σ = h/√3),
    which is the reading that makes the axes a length; ``literal_thesis=True`` gives
    ``(√3·a, √3·d)`` with the principal-axis angle.
    """
    cov = np.asarray(cov, dtype=float).reshape(-1, 2, 2)
    a, b, d = cov[:, 0, 0], 0.5 * (cov[:, 0, 1] + cov[:, 1, 0]), cov[:, 1, 1]
    angle = 0.5 * np.arctan2(2.0 * b, a - d)
    if literal_thesis:
        axes = scale * np.stack([np.abs(a), np.abs(d)], axis=1)
        return axes, angle
    mean = 0.5 * (a + d)
    rad = np.sqrt(np.maximum(0.25 * (a - d) ** 2 + b * b, 0.0))
    l1 = np.maximum(mean + rad, 0.0)
    l2 = np.maximum(mean - rad, 0.0)
    axes = scale * np.sqrt(np.stack([l1, l2], axis=1))
    return axes, angle


class SingleThread:
    """Reusable context limiting the BLAS/OpenMP pools to one thread around sklearn calls.

    sklearn's KMeans/GMM use OpenMP; on a shared 2-core machine the default thread count makes
    KMeans(10) ≈ 10× slower (45 ms instead of 4 ms measured here).  Uses threadpoolctl (a
    scikit-learn dependency); the controller is built once, entering the limit costs ≈ 10 µs.
    """

    def __init__(self, enabled: bool = True):
        self._ctl = None
        if enabled:
            try:
                self._ctl = importlib.import_module("threadpoolctl").ThreadpoolController()
            except (ImportError, AttributeError):  # pragma: no cover - old threadpoolctl
                self._ctl = None

    def __call__(self):
        return self._ctl.limit(limits=1) if self._ctl is not None else contextlib.nullcontext()
