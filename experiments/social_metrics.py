"""Social-navigation metrics: at-fault contacts, proxemic zones and path irregularity.

Definitions (docs/metrics.md repeats them):

- **At fault** (``collisions_at_fault`` / ``collisions_not_at_fault``): at the onset of a contact
  with a pedestrian (the first control step at which MuJoCo reports it), the *approach speed* of
  the robot toward the person is the rigid-body velocity of the footprint point nearest to the
  person — the point q of the capsule's axis segment closest to the person's centre p, moving at
  ``v (cos θ, sin θ) + ω × (q − c)`` with c the robot's reference point — projected on the unit
  vector from q to p.  Above ``metrics.at_fault_speed_mps`` (0.1 m/s) the robot drove into the
  person: at fault; otherwise (the robot stopped, moving away, or passing tangentially) the
  person walked into the robot: not at fault; reversing into someone is at fault.  Only the
  robot's own motion counts; the person's velocity does not excuse the robot.  Contacts with
  static obstacles are always at fault (an obstacle never moves into the robot).  The two counts
  sum to ``collisions``.
- **Proxemic zones** (``social.*``): Hall's intimate (< 0.45 m) and personal (< 1.2 m) distances,
  the radii navmet's ``personal_disturbance`` uses (Okal & Arras; SocNavBench itself has no zone
  metric, its social costs are an asymmetric-Gaussian personal-space cost and the closest
  pedestrian distance).  navmet measures point to point between centres; Qolo is a 0.8 m wide,
  1.35 m long capsule, so we measure the *surface* distance footprint capsule → person's circle
  (the distance of ``min_clearance_m``), which keeps the zones a statement about the gap between
  bodies.  The target is left out (following keeps the robot close to it on purpose).  Zones are
  inclusive: the personal zone contains the intimate one.  ``time_*_s``: time during which at
  least one pedestrian is in the zone; ``intrusions_*``: entries into the zone (outside at the
  previous step, or present inside at the first step), summed over pedestrians.
- **Group intrusion** (``social.group_intrusion_s``, ``social.group_intrusions``): a group's space
  is the disc centred on its members' centroid whose radius is the largest distance of a member's
  centre from that centroid (for a pair: the circle with the two people on its diameter; the
  space between them).  The robot is inside when its footprint capsule overlaps that disc (the
  capsule axis within disc radius + capsule radius of the centroid).  Groups of two or more people
  present at that step only (``crowd.group_size``); ``group_intrusion_s``: time during which the
  robot is inside at least one group's space; ``group_intrusions``: entries into a group's space
  (counted as the zones' ``intrusions_*``), summed over groups.  0 without groups.
- **Path irregularity** (``social.path_irregularity_rad``): SocNavBench's definition
  (``metrics/cost_functions.py`` ``path_irregularity``): the mean over the path's points of the
  absolute angle between the robot's heading and the straight line from the point to the goal
  (rad; 0 = always heading straight at the goal; driving backwards toward it counts π).
  SocNavBench's code takes the angle between the line to the goal and the *position vector* of
  the point, not the heading, which its own docstring does not describe; we use the heading.
  Points within the goal tolerance are left out (the line to the goal is undefined there).  Goal
  scenarios only (null for following).
- **Time to goal** is ``goal.time_to_goal_s`` (null when not reached), not repeated here.
"""

from __future__ import annotations

from typing import Any, Dict, Optional, Tuple

import numpy as np

from sim.robot import footprint_segment

__all__ = [
    "approach_speed",
    "at_fault",
    "zone_summary",
    "path_irregularity",
    "group_discs",
    "group_intrusion_summary",
]


def approach_speed(pose: np.ndarray, twist: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Speed (m/s) at which the robot's footprint moves toward each point (P, 2) (> 0: toward).

    The footprint axis point q nearest to the point moves at v·(cos θ, sin θ) + ω × (q − c) (a
    unicycle: no lateral velocity at the reference point c); its component along (p − q)/‖p − q‖.
    """
    pose = np.asarray(pose, float)
    pts = np.asarray(points, float).reshape(-1, 2)
    v, omega = float(twist[0]), float(twist[1])
    a, b = footprint_segment(pose)
    ab = b - a
    t = np.clip(((pts - a) @ ab) / float(ab @ ab), 0.0, 1.0)
    q = a + t[:, None] * ab
    r = q - pose[:2]
    vel = v * np.array([np.cos(pose[2]), np.sin(pose[2])]) + omega * np.column_stack(
        [-r[:, 1], r[:, 0]]
    )
    d = pts - q
    n = np.hypot(d[:, 0], d[:, 1])
    u = d / np.maximum(n, 1e-9)[:, None]
    return np.einsum("ij,ij->i", vel, u)


def at_fault(
    pose: np.ndarray, twist: np.ndarray, points: np.ndarray, threshold_mps: float
) -> np.ndarray:
    """Per point (P,): the robot drove into it (approach speed above ``threshold_mps``)."""
    return approach_speed(pose, twist, points) > threshold_mps


def _zone(inside: np.ndarray, dt_s: float) -> Dict[str, Any]:
    """Time with anyone inside and entries (outside → inside, or inside at the first step)."""
    if inside.size == 0:
        return {"time_s": 0.0, "intrusions": 0}
    prev = np.vstack([np.zeros((1, inside.shape[1]), bool), inside[:-1]])
    return {
        "time_s": float(inside.any(axis=1).sum() * dt_s),
        "intrusions": int((inside & ~prev).sum()),
    }


def zone_summary(
    surface_m: np.ndarray, dt_s: float, target_index: int, intimate_m: float, personal_m: float
) -> Dict[str, Any]:
    """Time in and entries into the intimate and personal zones from the (T, P) surface distances
    footprint → pedestrian (inf when absent); the target's column is left out."""
    s = np.asarray(surface_m, float)
    s = s.reshape(s.shape[0], -1) if s.size else np.zeros((s.shape[0] if s.ndim else 0, 0))
    if 0 <= target_index < s.shape[1]:
        s = np.delete(s, target_index, axis=1)
    intimate = _zone(s < intimate_m, dt_s)
    personal = _zone(s < personal_m, dt_s)
    return {
        "time_intimate_s": intimate["time_s"],
        "time_personal_s": personal["time_s"],
        "intrusions_intimate": intimate["intrusions"],
        "intrusions_personal": personal["intrusions"],
    }


def group_discs(positions: np.ndarray, groups: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Every group's space (module docstring) at one instant: centres (G, 2) and radii (G,) for
    the group ids 0 … G−1 of ``groups`` (P,) (−1: alone); NaN for a group with fewer than two
    present (finite) members."""
    x = np.asarray(positions, float).reshape(-1, 2)
    g = np.asarray(groups, np.int64).reshape(-1)
    n_groups = int(g.max()) + 1 if g.size else 0
    ok = (g >= 0) & np.isfinite(x).all(axis=1)
    rows = np.flatnonzero(ok)
    size = np.bincount(g[rows], minlength=n_groups).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        centres = np.column_stack([np.bincount(g[rows], x[rows, k], minlength=n_groups)
                                   for k in (0, 1)]) / size[:, None]
    spread = np.hypot(*(x[rows] - centres[g[rows]]).T)
    radii = np.zeros(n_groups)
    np.maximum.at(radii, g[rows], spread)
    few = size < 2
    centres[few] = np.nan
    radii[few] = np.nan
    return centres.reshape(n_groups, 2), radii


def group_intrusion_summary(inside: np.ndarray, dt_s: float) -> Dict[str, Any]:
    """Time with the robot inside any group's space and entries into one, from the (T, G) inside
    flags (module docstring)."""
    zone = _zone(np.asarray(inside, bool).reshape(len(inside), -1), dt_s)
    return {"group_intrusion_s": zone["time_s"], "group_intrusions": zone["intrusions"]}


def path_irregularity(
    pose: np.ndarray, goal: Optional[np.ndarray], tolerance_m: float
) -> Optional[float]:
    """Mean |angle| (rad) between the heading and the line to the goal over the path's points
    farther than ``tolerance_m`` from the goal (None without a goal or such points)."""
    if goal is None:
        return None
    p = np.asarray(pose, float).reshape(-1, 3)
    to_goal = np.asarray(goal, float)[:2] - p[:, :2]
    far = np.hypot(to_goal[:, 0], to_goal[:, 1]) > tolerance_m
    if not far.any():
        return None
    ang = np.arctan2(to_goal[far, 1], to_goal[far, 0]) - p[far, 2]
    return float(np.abs(np.angle(np.exp(1j * ang))).mean())
