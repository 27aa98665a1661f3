"""Obstacle radius enlargement by the robot radius and a safety margin: linear (thesis Eq 8.4), square-root (Eq 8.11) or none."""

from __future__ import annotations

import numpy as np

from pipeline.types import Obstacles

__all__ = ["ENLARGEMENTS", "enlarge_radius", "enlarge_obstacles"]

ENLARGEMENTS = ("linear", "sqrt", "none")


def enlarge_radius(
    r_m,
    mode: str = "linear",
    robot_radius_m: float = 0.3,
    safety_margin_m: float = 0.2,
    factor: float = 1.1,
) -> np.ndarray:
    """Enlarged radius (or semi-axis) ``r_m`` (array).

    - "linear" (Eq 8.4): r·1.1 + r_robot + ε_safe (1.1 absorbs LIDAR noise);
    - "sqrt" (Eq 8.11): √r + r_robot + ε_safe (the thesis calls it arbitrary; for r < 1 m it
      inflates small obstacles much more than Eq 8.4: √0.25 = 0.5);
    - "none": r unchanged.
    Negative/NaN radii are treated as 0.  Defaults r_robot = 0.3 m, ε_safe = 0.2 m (thesis §8.1).
    """
    r = np.asarray(r_m, dtype=float)
    r = np.where(np.isfinite(r) & (r > 0.0), r, 0.0)
    if mode == "linear":
        return r * factor + robot_radius_m + safety_margin_m
    if mode == "sqrt":
        return np.sqrt(r) + robot_radius_m + safety_margin_m
    if mode == "none":
        return r
    raise ValueError(f"enlargement must be one of {ENLARGEMENTS}, got {mode!r}")


def enlarge_obstacles(
    obs: Obstacles, mode: str = "linear", robot_radius_m: float = 0.3, safety_margin_m: float = 0.2
) -> Obstacles:
    """``obs`` with both semi-axes enlarged (the enlargement is folded into ``axes_m``)."""
    if len(obs) == 0:
        return obs
    return Obstacles(
        center=obs.center,
        velocity=obs.velocity,
        axes_m=enlarge_radius(obs.axes_m, mode, robot_radius_m, safety_margin_m),
        angle_rad=obs.angle_rad,
        margin_m=obs.margin_m,
        track_id=obs.track_id,
        angular_velocity_radps=obs.angular_velocity_radps,
    )
