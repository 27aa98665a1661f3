"""Static obstacles in the plane: their outlines, the map the crowd models see, and how deep the
robot's footprint overlaps one (pure numpy, no MuJoCo: the loader uses it before a model exists).

A circle is a disc; a box, a wall (a rectangle of its thickness along the segment) and an ellipse
(an inscribed 32-gon) are polygons.  The corridor layout of a crowd adds two walls of its own.
"""

from __future__ import annotations

from typing import List, Optional, Sequence, Tuple

import numpy as np

from sim.config import ObstacleSpec
from sim.crowd.geometry import point_segment_distance
from sim.crowd.spawn import CrowdSpec, corridor_walls

__all__ = ["corridor_wall_specs", "obstacle_polygon", "static_map", "capsule_overlap"]

#: Thickness and height of a corridor layout's side walls (m).
CORRIDOR_WALL_THICKNESS_M = 0.1
CORRIDOR_WALL_HEIGHT_M = 1.5
#: Vertices of the polygon standing for an ellipse in the plane.
ELLIPSE_VERTICES = 32


def corridor_wall_specs(crowd: Optional[CrowdSpec]) -> Tuple[ObstacleSpec, ...]:
    """The side walls a ``corridor`` crowd adds to the world (none for other crowds)."""
    if crowd is None or crowd.layout != "corridor":
        return ()
    return tuple(
        ObstacleSpec(
            shape="wall",
            start=tuple(w[0]),
            end=tuple(w[1]),
            thickness_m=CORRIDOR_WALL_THICKNESS_M,
            height_m=CORRIDOR_WALL_HEIGHT_M,
            name=f"corridor_wall_{i}",
        )
        for i, w in enumerate(corridor_walls(crowd))
    )


def obstacle_polygon(ob: ObstacleSpec) -> Optional[np.ndarray]:
    """The outline (V, 2) of a box, wall or ellipse in the world; None for a circle (a disc:
    ``center``, ``radius_m``)."""
    if ob.shape == "circle":
        return None
    if ob.shape == "wall":
        p0, p1 = np.asarray(ob.start, float), np.asarray(ob.end, float)
        d = (p1 - p0) / np.linalg.norm(p1 - p0)
        nrm = np.array([-d[1], d[0]]) * ob.thickness_m / 2
        return np.array([p0 + nrm, p1 + nrm, p1 - nrm, p0 - nrm])
    if ob.shape == "box":
        hx, hy = ob.half_extents
        local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    else:  # ellipse
        t = 2 * np.pi * np.arange(ELLIPSE_VERTICES) / ELLIPSE_VERTICES
        local = np.stack([ob.semi_axes[0] * np.cos(t), ob.semi_axes[1] * np.sin(t)], 1)
    c, s = np.cos(ob.angle_rad), np.sin(ob.angle_rad)
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(ob.center, float)


def static_map(obstacles: Sequence[ObstacleSpec]) -> Tuple[np.ndarray, np.ndarray]:
    """Static obstacles as boundary segments (W, 2, 2) and discs (C, 3) for the crowd models."""
    segs: List[np.ndarray] = []
    circles: List[Tuple[float, float, float]] = []
    for ob in obstacles:
        poly = obstacle_polygon(ob)
        if poly is None:
            circles.append((ob.center[0], ob.center[1], ob.radius_m))
        else:
            segs.extend(np.stack([poly, np.roll(poly, -1, axis=0)], axis=1))
    return np.asarray(segs, float).reshape(-1, 2, 2), np.asarray(circles, float).reshape(-1, 3)


def _inside(point: np.ndarray, poly: np.ndarray) -> bool:
    """Even-odd rule: ``point`` (2,) strictly inside the polygon (V, 2)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    crosses = (a[:, 1] > point[1]) != (b[:, 1] > point[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        x = a[:, 0] + (point[1] - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return bool(np.count_nonzero(crosses & (point[0] < x)) % 2)


def _segments_cross(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether the segment p–q (2,) properly crosses each segment a–b (E, 2)."""

    def side(o, u, v):
        return np.sign(
            (u[..., 0] - o[..., 0]) * (v[..., 1] - o[..., 1])
            - (u[..., 1] - o[..., 1]) * (v[..., 0] - o[..., 0])
        )

    return (side(p, q, a) * side(p, q, b) < 0) & (side(a, b, p) * side(a, b, q) < 0)


def capsule_overlap(segment: np.ndarray, radius_m: float, ob: ObstacleSpec) -> float:
    """How deep (m) the capsule of axis ``segment`` (2, 2) and radius ``radius_m`` reaches into
    ``ob``: the radius minus the axis's signed distance to the obstacle's surface (> 0: they
    overlap, <= 0: apart by that much)."""
    p, q = np.asarray(segment, float)
    poly = obstacle_polygon(ob)
    if poly is None:
        return float(radius_m + ob.radius_m - point_segment_distance(np.asarray(ob.center), p, q))
    a, b = poly, np.roll(poly, -1, axis=0)
    if _inside(p, poly) or _inside(q, poly) or _segments_cross(p, q, a, b).any():
        # the axis is (partly) inside: at least the radius deep, plus how far inside it reaches
        d = point_segment_distance(np.stack([p, q])[:, None], a[None], b[None]).min(axis=1)
        inner = max(d[0] if _inside(p, poly) else 0.0, d[1] if _inside(q, poly) else 0.0)
        return float(radius_m + inner)
    d = min(
        point_segment_distance(p, a, b).min(),
        point_segment_distance(q, a, b).min(),
        point_segment_distance(a, p, q).min(),
    )
    return float(radius_m - d)
