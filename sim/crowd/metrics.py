"""Crowd metrics from logged trajectories (pure numpy, vectorised over time and pedestrians).

Definitions (documented, as users ask — USERS.md §8):
- **crowd density** around the robot: number of present pedestrians whose *centre* lies within
  ``radius_m`` of the robot reference point, divided by π·radius² (people per m²); per step.
  The usual radii are 2.5 m and 5 m (``DENSITY_RADII_M``).
- **surface distance** robot–pedestrian: distance from the pedestrian's disc to the robot's
  footprint capsule (axis segment + radius), negative when they interpenetrate.
- **discomfort**: a step is uncomfortable when the smallest surface distance is below
  ``threshold_m`` = 0.2 m (CrowdNav's discomfort distance); the frequency is the share of such
  steps among the steps with at least one pedestrian present.
- **path efficiency** of a pedestrian: straight-line distance first → last position divided by the
  travelled path length (1 = straight), per track; NaN for tracks shorter than ``min_path_m``
  (people standing still).  With ``ids`` a replayed body reused by several people gives one track
  per person.

Shapes: T steps, P pedestrians; absent pedestrians are NaN rows (as in ``CrowdContext``).
"""

from __future__ import annotations

from typing import Dict, Optional, Sequence

import numpy as np

from sim.crowd.geometry import capsule_surface_distance

__all__ = [
    "DENSITY_RADII_M",
    "DISCOMFORT_DISTANCE_M",
    "density_around",
    "crowd_density",
    "robot_surface_distances",
    "discomfort",
    "path_efficiency",
]

DENSITY_RADII_M = (2.5, 5.0)
DISCOMFORT_DISTANCE_M = 0.2


def density_around(center_xy: np.ndarray, positions: np.ndarray, radius_m: float) -> np.ndarray:
    """People per m² within ``radius_m`` of ``center_xy`` (T, 2) for positions (T, P, 2) → (T,)."""
    c = np.asarray(center_xy, dtype=float).reshape(-1, 1, 2)
    p = np.asarray(positions, dtype=float)
    if p.ndim == 2:
        p = p[None]
    d = np.linalg.norm(p - c, axis=-1)
    inside = np.where(np.isfinite(d), d <= radius_m, False)
    return inside.sum(axis=-1) / (np.pi * radius_m**2)


def crowd_density(
    center_xy: np.ndarray, positions: np.ndarray, radii_m: Sequence[float] = DENSITY_RADII_M
) -> Dict[str, Dict[str, float]]:
    """Mean and max density per radius, keyed ``"r2.5"``, ``"r5"``, … (people per m²)."""
    out = {}
    for r in radii_m:
        dens = density_around(center_xy, positions, r)
        out[f"r{float(r):g}"] = {
            "mean_ppsm": float(dens.mean()) if dens.size else 0.0,
            "max_ppsm": float(dens.max()) if dens.size else 0.0,
        }
    return out


def robot_surface_distances(
    robot_segments: np.ndarray, robot_radius_m: float, positions: np.ndarray, radii: np.ndarray
) -> np.ndarray:
    """Surface distances (T, P) between the robot capsule (T, 2, 2) and pedestrians (T, P, 2)."""
    seg = np.asarray(robot_segments, dtype=float).reshape(-1, 1, 2, 2)
    p = np.asarray(positions, dtype=float)
    return capsule_surface_distance(p, np.asarray(radii, dtype=float), seg, robot_radius_m)


def discomfort(
    robot_segments: np.ndarray,
    robot_radius_m: float,
    positions: np.ndarray,
    radii: np.ndarray,
    threshold_m: float = DISCOMFORT_DISTANCE_M,
) -> Dict[str, float]:
    """Discomfort frequency, count and the minimum surface distance (see module docstring)."""
    s = robot_surface_distances(robot_segments, robot_radius_m, positions, radii)
    present = np.any(np.isfinite(s), axis=1)
    smin = np.full(s.shape[0], np.inf)
    smin[present] = np.nanmin(s[present], axis=1)
    bad = smin < threshold_m
    n = int(present.sum())
    return {
        "frequency": float(bad.sum() / n) if n else 0.0,
        "steps": int(bad.sum()),
        "min_distance_m": float(smin.min()) if smin.size else float("inf"),
    }


def path_efficiency(
    trajectories: np.ndarray, ids: Optional[np.ndarray] = None, min_path_m: float = 0.5
) -> np.ndarray:
    """Straight-line / travelled distance per track (see module docstring) → (tracks,)."""
    x = np.asarray(trajectories, dtype=float)
    t, p = x.shape[0], x.shape[1]
    ok = np.all(np.isfinite(x), axis=-1)
    lab = np.where(ok, 0, -1) if ids is None else np.where(ok, np.asarray(ids).reshape(t, p), -1)
    # Track key per (column, id); steps count only between consecutive samples of the same track.
    same = ok[1:] & ok[:-1] & (lab[1:] == lab[:-1])
    step = np.where(same, np.linalg.norm(np.diff(x, axis=0), axis=-1), 0.0)
    cols = np.broadcast_to(np.arange(p), (t, p))
    key = np.where(ok, cols.astype(np.int64) * (1 << 32) + lab.astype(np.int64), -1)
    keys = np.unique(key[key >= 0])
    out = np.full(keys.shape[0], np.nan)
    step_key = key[1:]
    for i, k in enumerate(keys):  # one entry per track (not per step)
        mask = key == k
        rows, col = np.nonzero(mask)
        first, last = x[rows.min(), col[0]], x[rows.max(), col[0]]
        travelled = step[(step_key == k) & same].sum()
        if travelled >= min_path_m:
            out[i] = np.linalg.norm(last - first) / travelled
    return out
