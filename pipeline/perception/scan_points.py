"""LIDAR scans to world-frame points from several sensors, cropped to the view/analysis radii (thesis Eq 7.28–7.30, §7.2.3)."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from pipeline.types import Scan, sensor_world_pose

__all__ = ["ScanPoints", "scans_to_points", "sensor_world_pose"]

_LOG = logging.getLogger(__name__)


def _ro(arr):
    arr = np.ascontiguousarray(arr)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class ScanPoints:
    """Valid scan points of all sensors, in each sensor's angle order.

    ``points[M,2]`` world frame; ``sensor[M]`` index of the scan it came from; ``beam[M]`` index of
    the beam in that scan's angle-sorted order (consecutive values = adjacent beams);
    ``n_beams[S]`` beams per scan; ``full_circle[S]`` whether scan S covers 360° (its first and
    last beams are neighbours); ``origins[S,2]`` sensor positions in the world;
    ``beam_step_rad[S]`` angular resolution; ``ranges_m[M]`` measured ranges.
    ``status`` is "ok", "empty_scan" (no valid point) or "bad_pose" (non-finite robot pose).
    """

    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    sensor: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    beam: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    ranges_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    n_beams: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    full_circle: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    origins: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    beam_step_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    status: str = "ok"

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def viewpoints(self) -> np.ndarray:
        """Sensor origin of each point, ``[M,2]``."""
        if len(self) == 0:
            return np.zeros((0, 2))
        return self.origins[self.sensor]

    @classmethod
    def from_points(cls, points, origin=(0.0, 0.0)) -> ScanPoints:
        """Wrap bare points ``[M,2]`` (one virtual sensor at ``origin``, no beam adjacency)."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        m = pts.shape[0]
        return cls(
            points=_ro(pts),
            sensor=_ro(np.zeros(m, np.int64)),
            beam=_ro(np.arange(m, dtype=np.int64) * 2),  # every point its own segment
            ranges_m=_ro(np.linalg.norm(pts - np.asarray(origin, float), axis=1)),
            n_beams=_ro(np.array([max(2 * m, 1)], np.int64)),
            full_circle=_ro(np.array([False])),
            origins=_ro(np.asarray(origin, float).reshape(1, 2)),
            beam_step_rad=_ro(np.array([np.deg2rad(1.0)])),
            status="ok" if m else "empty_scan",
        )


def scans_to_points(
    scans: Sequence[Scan],
    robot_pose,
    max_view_rad_m: float = 6.0,
    analysis_rad_m: float = 3.0,
    min_range_m: float = 0.05,
    shrink_m: float = 0.0,
) -> ScanPoints:
    """World points of all scans (Eq 7.28–7.29), composing the robot pose with each mount pose.

    Beams with NaN/inf ranges, ranges ≤ ``min_range_m`` or beyond ``max_view_rad_m`` (the thesis'
    ``max_view_rad``) are dropped, and so are points farther than ``analysis_rad_m`` from the
    robot centre (``analysis_rad``).  ``shrink_m`` > 0 pulls every point towards its sensor by
    that distance (Eq 7.30 with ``shrink_m = r_robot + ε_safe``, used by GMM approach 1 only).
    """
    scans = [s for s in (scans or []) if s is not None]
    pose = np.asarray(robot_pose, dtype=float).reshape(-1)
    if pose.shape[0] != 3 or not np.isfinite(pose).all():
        return ScanPoints(status="bad_pose")
    if not scans:
        return ScanPoints(status="empty_scan")
    # Per-scan metadata (scalar work), then one vectorised pass over all beams of all scans.
    ang_l, rng_l, ok_l = [], [], []
    n_beams, full, poses, steps = [], [], [], []
    for scan in scans:
        sp = sensor_world_pose(pose, scan.mount_pose)
        if not np.isfinite(sp).all():
            sp = pose.copy()
        ang = scan.angles_rad
        rng = scan.ranges_m
        n = ang.shape[0]
        finite_ang = np.isfinite(ang)
        all_finite = bool(finite_ang.all())
        if n > 1 and not (all_finite and np.all(ang[1:] > ang[:-1])):
            order = np.argsort(np.where(finite_ang, ang, np.inf), kind="stable")
            ang, rng = ang[order], rng[order]
            finite_ang = finite_ang[order]
        n_beams.append(n)
        poses.append(sp)
        if n >= 2 and all_finite:
            span = float(ang[-1] - ang[0])
            step = span / (n - 1)
            steps.append(step if step > 0 else np.deg2rad(1.0))
            full.append(bool(span + 1.5 * step >= 2.0 * np.pi))
        else:
            steps.append(np.deg2rad(1.0))
            full.append(False)
        max_r = min(
            float(max_view_rad_m),
            float(scan.max_range_m) if np.isfinite(scan.max_range_m) else np.inf,
        )
        ok = (rng > max(min_range_m, shrink_m)) & (rng <= max_r)  # NaN compares False
        if not all_finite:
            ok &= finite_ang
        ang_l.append(ang)
        rng_l.append(rng)
        ok_l.append(ok)
    poses_a = np.asarray(poses, float).reshape(-1, 3)
    common = dict(
        n_beams=_ro(np.asarray(n_beams, np.int64)),
        full_circle=_ro(np.asarray(full, bool)),
        origins=_ro(poses_a[:, :2].copy()),
        beam_step_rad=_ro(np.asarray(steps, float)),
    )
    nb = np.asarray(n_beams, np.int64)
    ok = np.concatenate(ok_l) if len(ok_l) > 1 else ok_l[0]
    idx = np.nonzero(ok)[0]
    if idx.size == 0:
        return ScanPoints(status="empty_scan", **common)
    offs = np.cumsum(nb) - nb
    sensor = np.repeat(np.arange(len(scans), dtype=np.int64), nb)[idx]
    rng_all = (np.concatenate(rng_l) if len(rng_l) > 1 else rng_l[0])[idx]
    ang_all = (np.concatenate(ang_l) if len(ang_l) > 1 else ang_l[0])[idx]
    sp = poses_a[sensor]
    r = rng_all - shrink_m
    a = ang_all + sp[:, 2]
    px = sp[:, 0] + r * np.cos(a)
    py = sp[:, 1] + r * np.sin(a)
    inside = (px - pose[0]) ** 2 + (py - pose[1]) ** 2 <= analysis_rad_m * analysis_rad_m
    if not inside.any():
        return ScanPoints(status="empty_scan", **common)
    sel = np.nonzero(inside)[0]
    sensor = sensor[sel]
    return ScanPoints(
        points=_ro(np.stack([px[sel], py[sel]], axis=1)),
        sensor=_ro(sensor),
        beam=_ro(idx[sel] - offs[sensor]),
        ranges_m=_ro(rng_all[sel]),
        status="ok",
        **common,
    )
