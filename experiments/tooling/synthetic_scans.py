"""Deterministic synthetic LIDAR scans by analytic ray–circle/segment intersection with occlusion, and a walking crowd (test and bench inputs for ch. 7)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

from pipeline.types import sensor_world_pose
from pipeline.types import PeopleDetections, RobotState, Scan

__all__ = [
    "FRONT_MOUNT",
    "REAR_MOUNT",
    "ray_ranges",
    "synth_scans",
    "SyntheticCrowd",
    "CrowdFrame",
    "synth_people_detections",
]

FRONT_MOUNT = (0.035, 0.0, 0.0)
REAR_MOUNT = (-0.516, 0.0, np.pi)


def ray_ranges(origin, angles_world, centers, radii, walls=None, max_range_m=6.0):
    """Ranges of rays from ``origin`` at ``angles_world[B]`` to circles and wall segments.

    ``walls[W,4]`` = (x0, y0, x1, y1).  Returns ``ranges[B]`` (inf = nothing within
    ``max_range_m``) and ``hit[B]`` (index of the circle hit, -1 = wall or nothing).
    """
    o = np.asarray(origin, float)
    d = np.stack([np.cos(angles_world), np.sin(angles_world)], axis=1)  # (B,2)
    best = np.full(d.shape[0], np.inf)
    hit = np.full(d.shape[0], -1, np.int64)
    c = np.asarray(centers, float).reshape(-1, 2)
    if c.shape[0]:
        r = np.broadcast_to(np.asarray(radii, float), (c.shape[0],))
        oc = c - o  # (C,2)
        b = d @ oc.T  # (B,C) projection
        disc = b * b - (np.sum(oc * oc, axis=1) - r * r)[None, :]
        with np.errstate(invalid="ignore"):
            t = b - np.sqrt(disc)
        t = np.where((disc >= 0) & (t > 0), t, np.inf)
        j = np.argmin(t, axis=1)
        tj = t[np.arange(t.shape[0]), j]
        best = tj
        hit = np.where(np.isfinite(tj), j, -1)
    if walls is not None and len(walls):
        w = np.asarray(walls, float).reshape(-1, 4)
        p0, p1 = w[:, :2], w[:, 2:]
        e = p1 - p0  # (W,2)
        # Solve o + t d = p0 + s e.
        den = d[:, None, 0] * (-e[None, :, 1]) - d[:, None, 1] * (-e[None, :, 0])
        q = p0[None] - o[None, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (q[..., 0] * (-e[None, :, 1]) - q[..., 1] * (-e[None, :, 0])) / den
            s = (d[:, None, 0] * q[..., 1] - d[:, None, 1] * q[..., 0]) / den
        t = np.where((np.abs(den) > 1e-12) & (t > 0) & (s >= 0) & (s <= 1), t, np.inf)
        tw = t.min(axis=1)
        closer = tw < best
        best = np.where(closer, tw, best)
        hit = np.where(closer, -1, hit)
    best = np.where(best <= max_range_m, best, np.inf)
    hit = np.where(np.isfinite(best), hit, -1)
    return best, hit


def synth_scans(
    robot_pose,
    centers,
    radii=0.25,
    walls=None,
    n_beams: int = 360,
    t_s: float = 0.0,
    noise_sigma_m: float = 0.0,
    rng: Optional[np.random.Generator] = None,
    mounts: Sequence[Tuple[float, float, float]] = (FRONT_MOUNT, REAR_MOUNT),
    max_range_m: float = 6.0,
    return_hits: bool = False,
):
    """Front and rear scans of circles (and walls) seen from a robot at ``robot_pose``."""
    angles = -np.pi + np.arange(n_beams) * (2 * np.pi / n_beams)
    scans, hits = [], []
    for k, mount in enumerate(mounts):
        sp = sensor_world_pose(robot_pose, mount)
        rng_m, hit = ray_ranges(sp[:2], angles + sp[2], centers, radii, walls, max_range_m)
        if noise_sigma_m > 0 and rng is not None:
            rng_m = rng_m + rng.normal(0.0, noise_sigma_m, size=rng_m.shape)
        scans.append(Scan(t_s=t_s, sensor=("front", "rear")[k] if k < 2 else f"s{k}",
                          mount_pose=np.asarray(mount, float), angles_rad=angles, ranges_m=rng_m,
                          max_range_m=max_range_m, origin_pose=sp))
        hits.append(hit)
    if return_hits:
        return scans, hits
    return scans


@dataclass(frozen=True)
class CrowdFrame:
    """One synthetic frame: inputs for perception plus the ground truth for evaluation."""

    t_s: float
    scans: tuple
    robot: RobotState
    people: PeopleDetections
    gt_positions: np.ndarray
    gt_ids: np.ndarray
    gt_visible: np.ndarray
    gt_velocities: np.ndarray = None


class SyntheticCrowd:
    """People of radius ``radius_m`` walking at constant speed in a square around a moving robot.

    They bounce off the square's border and keep apart from each other and the robot (a simple
    push), so their circles never overlap.  Deterministic for a given ``seed``.
    """

    def __init__(self, n_people: int = 10, seed: int = 0, half_size_m: float = 4.0,
                 speed_mps: float = 1.0, radius_m: float = 0.25, robot_velocity=(0.0, 0.0),
                 walls=None, min_visible_beams: int = 3):
        self.rng = np.random.default_rng(seed)
        self.half = half_size_m
        self.radius = radius_m
        self.robot_vel = np.asarray(robot_velocity, float)
        self.robot_xy = np.zeros(2)
        self.walls = walls
        self.min_visible_beams = min_visible_beams
        pos = []
        while len(pos) < n_people:
            p = self.rng.uniform(-half_size_m, half_size_m, 2)
            if np.hypot(*p) < 1.0 or any(np.hypot(*(p - q)) < 0.8 for q in pos):
                continue
            pos.append(p)
        self.pos = np.array(pos).reshape(-1, 2)
        heading = self.rng.uniform(-np.pi, np.pi, n_people)
        speed = speed_mps * self.rng.uniform(0.6, 1.2, n_people)
        self.vel = np.stack([np.cos(heading), np.sin(heading)], axis=1) * speed[:, None]
        self.ids = np.arange(n_people, dtype=np.int64)

    def advance(self, dt: float) -> None:
        self.robot_xy = self.robot_xy + self.robot_vel * dt
        self.pos = self.pos + self.vel * dt
        rel = self.pos - self.robot_xy
        for ax in range(2):
            out = np.abs(rel[:, ax]) > self.half
            self.vel[out, ax] = -np.sign(rel[out, ax]) * np.abs(self.vel[out, ax])
        # Keep people apart (≥ 2r + 0.1) and off the robot (≥ 0.9 m).
        for _ in range(2):
            d = self.pos[:, None, :] - self.pos[None, :, :]
            dist = np.hypot(d[..., 0], d[..., 1]) + np.eye(len(self.pos)) * 1e3
            push = np.clip(2 * self.radius + 0.1 - dist, 0, None)
            self.pos += 0.5 * np.sum(d / dist[..., None] * push[..., None], axis=1)
            rr = self.pos - self.robot_xy
            dr = np.hypot(rr[:, 0], rr[:, 1])
            inside = dr < 0.9
            self.pos[inside] = self.robot_xy + rr[inside] / np.maximum(dr[inside, None], 1e-6) * 0.9

    def frame(self, t_s: float, n_beams: int = 360, noise_sigma_m: float = 0.01,
              people_noise_m: float = 0.05, false_positives: int = 0,
              fresh: bool = True) -> CrowdFrame:
        heading = float(np.arctan2(self.robot_vel[1], self.robot_vel[0])) if np.any(self.robot_vel) else 0.0
        pose = np.array([self.robot_xy[0], self.robot_xy[1], heading])
        scans, hits = synth_scans(pose, self.pos, self.radius, self.walls, n_beams, t_s,
                                  noise_sigma_m, self.rng, return_hits=True)
        counts = np.zeros(len(self.pos), np.int64)
        for h in hits:
            counts += np.bincount(h[h >= 0], minlength=len(self.pos))
        visible = counts >= self.min_visible_beams
        people = synth_people_detections(self.pos, t_s, self.rng, people_noise_m, false_positives,
                                         center=self.robot_xy, fresh=fresh)
        return CrowdFrame(t_s=t_s, scans=tuple(scans),
                          robot=RobotState(t_s=t_s, pose=pose, twist=np.array([np.hypot(*self.robot_vel), 0.0])),
                          people=people, gt_positions=self.pos.copy(), gt_ids=self.ids.copy(),
                          gt_visible=visible, gt_velocities=self.vel.copy())


def synth_people_detections(positions, t_s, rng: np.random.Generator, noise_m=0.05,
                            false_positives: int = 0, miss_prob: float = 0.0, center=(0.0, 0.0),
                            fp_radius_m: float = 4.0, fresh: bool = True) -> PeopleDetections:
    """A people-detector output: noisy true positions, random misses and false positives."""
    pos = np.asarray(positions, float).reshape(-1, 2)
    keep = rng.uniform(size=len(pos)) >= miss_prob
    det = pos[keep] + rng.normal(0.0, noise_m, size=(int(keep.sum()), 2))
    if false_positives:
        fp = np.asarray(center, float) + rng.uniform(-fp_radius_m, fp_radius_m, (false_positives, 2))
        det = np.concatenate([det, fp])
    return PeopleDetections(t_s=t_s, positions=det, fresh=fresh)
