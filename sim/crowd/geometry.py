"""Vectorised 2-D geometry for crowd models: closest points on segments, capsule distances.

All functions broadcast over leading dimensions (numpy rules) and never loop in Python.
"""

from __future__ import annotations

from typing import Tuple

import numpy as np

__all__ = [
    "closest_point_on_segment",
    "point_segment_distance",
    "capsule_surface_distance",
    "pairwise_offsets",
]

_EPS = 1e-12


def closest_point_on_segment(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Closest point to ``points`` (..., 2) on the segments ``a``–``b`` (..., 2), broadcast."""
    points = np.asarray(points, dtype=float)
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ab = b - a
    denom = np.sum(ab * ab, axis=-1)
    t = np.sum((points - a) * ab, axis=-1) / np.maximum(denom, _EPS)
    t = np.clip(np.where(denom > _EPS, t, 0.0), 0.0, 1.0)
    return a + t[..., None] * ab


def point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distance from ``points`` to segments ``a``–``b`` (broadcast, shape ``...``)."""
    c = closest_point_on_segment(points, a, b)
    return np.linalg.norm(np.asarray(points, dtype=float) - c, axis=-1)


def capsule_surface_distance(
    points: np.ndarray, radii: np.ndarray, segment: np.ndarray, capsule_radius_m: float
) -> np.ndarray:
    """Surface-to-surface distance between discs (``points``, ``radii``) and a capsule.

    ``segment`` is the capsule axis, shape (..., 2, 2) broadcastable against ``points`` (..., 2).
    Negative values are penetration depths.  NaN points give NaN.
    """
    seg = np.asarray(segment, dtype=float)
    d = point_segment_distance(points, seg[..., 0, :], seg[..., 1, :])
    return d - np.asarray(radii, dtype=float) - float(capsule_radius_m)


def pairwise_offsets(x: np.ndarray, y: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Offsets ``x[i] - y[j]`` (N, M, 2) and their norms (N, M)."""
    d = np.asarray(x, dtype=float)[:, None, :] - np.asarray(y, dtype=float)[None, :, :]
    return d, np.linalg.norm(d, axis=-1)
