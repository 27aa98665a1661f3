"""Top-down map of one control step, rasterised with Pillow: obstacles, scan, tracks, DS field,
MPC horizon, target, following point and the robot's trail, centred on the robot."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Optional, Sequence, Tuple

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from sim.config import ObstacleSpec
from sim.constants import FOOTPRINT_FRONT_X_M, FOOTPRINT_RADIUS_M, FOOTPRINT_REAR_X_M

__all__ = ["FrameState", "MapView", "static_outlines", "footprint_outline", "COLORS", "font"]

# One palette for the video map and the rerun recording (RGB).
COLORS = {
    "background": (246, 246, 242),
    "grid": (222, 222, 216),
    "obstacle": (95, 95, 105),
    "pedestrian": (235, 180, 60),
    "target": (30, 170, 60),
    "scan": (220, 30, 30),
    "track": (60, 90, 230),
    "enlarged": (150, 165, 250),
    "field": (150, 150, 150),
    "horizon": (0, 170, 40),
    "robot": (30, 110, 240),
    "trail": (120, 160, 235),
    "target_estimate": (0, 120, 0),
    "following_point": (200, 0, 200),
    "text": (20, 20, 25),
}


@lru_cache(maxsize=16)
def font(size: int, mono: bool = False) -> ImageFont.FreeTypeFont:
    """DejaVu Sans (or Sans Mono) at ``size`` px, from the copy matplotlib ships (it has ω, θ, ±)."""
    import matplotlib

    name = "DejaVuSansMono.ttf" if mono else "DejaVuSans.ttf"
    return ImageFont.truetype(str(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / name), int(size))


def static_outlines(obstacles: Sequence[ObstacleSpec]) -> Tuple[np.ndarray, np.ndarray]:
    """Static obstacles as boundary segments (W, 2, 2) and discs (C, 3): the world's own map
    (the one the crowd models see)."""
    from sim.world import _static_map

    return _static_map(obstacles)


def footprint_outline(pose: np.ndarray, n: int = 17) -> np.ndarray:
    """Qolo's footprint capsule (sim.constants) as a closed polygon in the world frame (2n+1, 2)."""
    t = np.linspace(-np.pi / 2, np.pi / 2, n)
    r = FOOTPRINT_RADIUS_M
    front = np.stack([FOOTPRINT_FRONT_X_M + r * np.cos(t), r * np.sin(t)], 1)
    rear = np.stack([FOOTPRINT_REAR_X_M - r * np.cos(t), -r * np.sin(t)], 1)
    loc = np.vstack([front, rear, front[:1]])
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return loc @ np.array([[c, s], [-s, c]]) + np.asarray(pose[:2], float)


@dataclass(frozen=True)
class FrameState:
    """What one video frame shows (world frame, metres; None = not available this step)."""

    t_s: float
    pose: np.ndarray  # (3,) true pose
    command: Tuple[float, float]  # (v m/s, ω rad/s)
    command_status: str
    perception_status: str
    peds: np.ndarray  # (P, 2), NaN = absent
    ped_radii: np.ndarray  # (P,)
    target_index: int
    trail: np.ndarray  # (N, 2) past positions, oldest first
    scan_points: Optional[np.ndarray] = None  # (M, 2)
    track_centers: Optional[np.ndarray] = None  # (K, 2)
    track_radii: Optional[np.ndarray] = None  # (K,)
    track_ids: Optional[np.ndarray] = None  # (K,)
    enlarged: Optional[np.ndarray] = None  # (K, 3) obstacles the planner avoids, enlarged radii
    field_points: Optional[np.ndarray] = None  # (G, 2)
    field_vectors: Optional[np.ndarray] = None  # (G, 2)
    horizon: Optional[np.ndarray] = None  # (N, ≥2) MPC predicted states
    target_estimate: Optional[np.ndarray] = None  # (2,)
    following_point: Optional[np.ndarray] = None  # (2,) the DS attractor
    goal: Optional[np.ndarray] = None  # (2,)
    following_error_m: Optional[float] = None
    min_clearance_m: Optional[float] = None


def _finite_rows(a: Optional[np.ndarray], width: int) -> np.ndarray:
    if a is None:
        return np.zeros((0, width))
    a = np.asarray(a, float).reshape(-1, width)
    return a[np.all(np.isfinite(a), axis=1)]


class MapView:
    """Draws ``FrameState``s into a (width, height) RGB image, ``span_m`` across the shorter side."""

    def __init__(self, width: int, height: int, span_m: float,
                 obstacles: Sequence[ObstacleSpec] = ()) -> None:
        self.width, self.height = int(width), int(height)
        self.scale = min(self.width, self.height) / float(span_m)  # px per metre
        self._walls, self._discs = static_outlines(tuple(obstacles))
        self._small = font(max(10, int(self.height / 56)))
        self._legend_img, self._legend_xy = self._make_legend()

    def _px(self, xy: np.ndarray, centre: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, float).reshape(-1, 2)
        return np.stack([(xy[:, 0] - centre[0]) * self.scale + self.width / 2,
                         self.height / 2 - (xy[:, 1] - centre[1]) * self.scale], axis=1)

    def robot_pixel(self, state: FrameState) -> np.ndarray:
        """Where the robot's centre is drawn (column, row): the map is centred on it."""
        return self._px(state.pose[:2], state.pose[:2])[0]

    def draw(self, state: FrameState) -> np.ndarray:
        """The map of ``state`` as an (H, W, 3) uint8 array."""
        img = Image.new("RGB", (self.width, self.height), COLORS["background"])
        d = ImageDraw.Draw(img)
        centre = np.asarray(state.pose[:2], float)
        s = self.scale
        half = np.array([self.width, self.height]) / (2 * s)
        # 1 m grid
        for axis in (0, 1):
            lo, hi = centre[axis] - half[axis], centre[axis] + half[axis]
            for g in np.arange(np.ceil(lo), np.floor(hi) + 1):
                if axis == 0:
                    x = (g - centre[0]) * s + self.width / 2
                    d.line([(x, 0), (x, self.height)], fill=COLORS["grid"], width=1)
                else:
                    y = self.height / 2 - (g - centre[1]) * s
                    d.line([(0, y), (self.width, y)], fill=COLORS["grid"], width=1)
        # static obstacles
        for seg in self._walls:
            p = self._px(seg, centre)
            d.line([tuple(p[0]), tuple(p[1])], fill=COLORS["obstacle"], width=3)
        for c in self._discs:
            self._circle(d, c[:2], c[2], centre, fill=COLORS["obstacle"])
        # DS field (unit arrows: direction only)
        fp, fv = _finite_rows(state.field_points, 2), _finite_rows(state.field_vectors, 2)
        if len(fp) and len(fp) == len(fv):
            n = np.linalg.norm(fv, axis=1, keepdims=True)
            u = np.where(n > 1e-9, fv / np.maximum(n, 1e-9), 0.0)
            a, b = self._px(fp, centre), self._px(fp + 0.28 * u, centre)
            for p0, p1 in zip(a, b):
                d.line([tuple(p0), tuple(p1)], fill=COLORS["field"], width=1)
                d.ellipse([p1[0] - 1.5, p1[1] - 1.5, p1[0] + 1.5, p1[1] + 1.5], fill=COLORS["field"])
        # trail
        tr = _finite_rows(state.trail, 2)
        if len(tr) > 1:
            d.line([tuple(p) for p in self._px(tr, centre)], fill=COLORS["trail"], width=2)
        # enlarged obstacles (what the planner avoids) and raw tracks with their ids
        for c in _finite_rows(state.enlarged, 3):
            self._circle(d, c[:2], c[2], centre, outline=COLORS["enlarged"], width=2)
        tc = _finite_rows(state.track_centers, 2) if state.track_centers is not None else np.zeros((0, 2))
        if len(tc) and state.track_radii is not None and state.track_ids is not None:
            for c, r, i in zip(np.asarray(state.track_centers, float), np.asarray(state.track_radii, float),
                               np.asarray(state.track_ids)):
                if not (np.all(np.isfinite(c)) and np.isfinite(r)):
                    continue
                self._circle(d, c, r, centre, outline=COLORS["track"], width=2)
                p = self._px(c, centre)[0]
                d.text((p[0] + r * s + 2, p[1] - r * s - 2), str(int(i)), font=self._small,
                       fill=COLORS["track"], anchor="lb")
        # pedestrians (ground truth)
        peds = np.asarray(state.peds, float).reshape(-1, 2)
        for k, (p, r) in enumerate(zip(peds, np.asarray(state.ped_radii, float))):
            if not np.all(np.isfinite(p)):
                continue
            col = COLORS["target"] if k == state.target_index else COLORS["pedestrian"]
            self._circle(d, p, r, centre, fill=col)
        # scan points
        sp = _finite_rows(state.scan_points, 2)
        if len(sp):
            q = self._px(sp, centre)
            q = q[(q[:, 0] >= 0) & (q[:, 0] < self.width) & (q[:, 1] >= 0) & (q[:, 1] < self.height)]
            for dx in (0, 1):
                for dy in (0, 1):
                    d.point([(x + dx, y + dy) for x, y in q], fill=COLORS["scan"])
        # robot
        poly = self._px(footprint_outline(state.pose), centre)
        d.polygon([tuple(p) for p in poly], fill=COLORS["robot"], outline=(10, 40, 120))
        ahead = 0.7 * np.array([np.cos(state.pose[2]), np.sin(state.pose[2])])
        head = self._px(state.pose[:2] + ahead, centre)[0]
        rc = self._px(state.pose[:2], centre)[0]
        d.line([tuple(rc), tuple(head)], fill=(255, 255, 255), width=3)
        # MPC horizon
        hz = _finite_rows(None if state.horizon is None else np.asarray(state.horizon, float)[:, :2], 2)
        if len(hz) > 1:
            q = self._px(hz, centre)
            d.line([tuple(p) for p in q], fill=COLORS["horizon"], width=3)
            for x, y in q:
                d.ellipse([x - 2.5, y - 2.5, x + 2.5, y + 2.5], fill=COLORS["horizon"])
        # target estimate, following point, goal
        if state.target_estimate is not None and np.all(np.isfinite(state.target_estimate)):
            x, y = self._px(state.target_estimate, centre)[0]
            d.line([(x - 7, y - 7), (x + 7, y + 7)], fill=COLORS["target_estimate"], width=3)
            d.line([(x - 7, y + 7), (x + 7, y - 7)], fill=COLORS["target_estimate"], width=3)
        if state.following_point is not None and np.all(np.isfinite(state.following_point)):
            x, y = self._px(state.following_point, centre)[0]
            d.polygon([(x, y - 8), (x + 8, y), (x, y + 8), (x - 8, y)], outline=COLORS["following_point"],
                      width=3)
        if state.goal is not None:
            x, y = self._px(state.goal, centre)[0]
            d.rectangle([x - 6, y - 6, x + 6, y + 6], outline=COLORS["following_point"], width=3)
        img.paste(self._legend_img, self._legend_xy)
        self._scale_bar(d)
        return np.asarray(img)

    def _circle(self, d, c, r, centre, fill=None, outline=None, width=1) -> None:
        x, y = self._px(c, centre)[0]
        rp = max(float(r) * self.scale, 1.5)
        d.ellipse([x - rp, y - rp, x + rp, y + rp], fill=fill, outline=outline, width=width)

    def _make_legend(self) -> Tuple[Image.Image, Tuple[int, int]]:
        """The legend strip, drawn once (text rendering is the costly part of a map frame)."""
        items = (("robot", "Qolo"), ("target", "target"), ("pedestrian", "people"),
                 ("scan", "scan"), ("track", "tracks (id)"), ("enlarged", "enlarged r"),
                 ("horizon", "MPC horizon"), ("following_point", "following pt"), ("field", "DS field"))
        f = self._small
        line_h = f.size + 4
        rows = (len(items) + 2) // 3
        w, h = self.width - 8, line_h * rows + 8
        img = Image.new("RGB", (w, h), (255, 255, 255))
        d = ImageDraw.Draw(img)
        col_w = (w - 8) // 3
        for k, (key, label) in enumerate(items):
            x, y = 4 + (k % 3) * col_w, 4 + (k // 3) * line_h
            d.rectangle([x, y + 2, x + 12, y + line_h - 4], fill=COLORS[key])
            d.text((x + 18, y), label, font=f, fill=COLORS["text"])
        return img, (4, self.height - h - 4)

    def _scale_bar(self, d) -> None:
        bar = self.scale  # 1 m
        d.line([(self.width - 12 - bar, 12), (self.width - 12, 12)], fill=COLORS["text"], width=3)
        d.text((self.width - 12 - bar, 16), "1 m", font=self._small, fill=COLORS["text"])
