"""The reference social-navigation metric set (``nav.*`` in metrics.json) and the threshold profile.

The metrics of Francis et al. 2023, *Principles and Guidelines for Evaluating Social Robot
Navigation Algorithms*, Table 1, as Robot SF implements them, and of the CrowdBot evaluation
tools (Qolo's command fluency and relative jerk), computed from the per-step arrays
:class:`experiments.metrics.MetricsRecorder` already holds.  Names follow the source; where this
testbed measures differently it says so.

- ``outcome``: one of ``success`` (the ``success`` flag), ``collision`` (any contact event),
  ``failure`` (the task ended without success: goal reached with too many fallback commands, or
  no task), ``failure_to_progress`` (goal task, at least one progress failure, below) or
  ``timeout`` (the duration ran out).  ``timeout`` (TO) is also given as a flag.
- ``failure_to_progress`` (FP, goal tasks; null otherwise): number of windows of
  ``nav.progress_window_s`` (5 s) over which the distance robot centre → goal dropped by less
  than ``nav.progress_m`` (0.1 m): FP = #{k : d_k − d_{k+W−1} < δ}, W = ⌈window / dt⌉ steps.
- ``stalled_time_s`` (ST): Σ_k 𝟙(‖v_k‖ < ``nav.stalled_speed_mps``) · dt, v_k the robot's
  measured velocity (finite difference of the true positions).
- ``spl`` (SPL, Anderson et al. 2018; goal tasks): S · ℓ / max(p, ℓ) with S the ``success`` flag,
  p ``motion.path_length_m`` and ℓ the straight-line distance start → goal (obstacles ignored:
  ℓ is a lower bound of the shortest path, so SPL is at most the true value).
- ``collisions_wall`` / ``collisions_obstacle`` / ``collisions_person``: the contact events of
  ``collisions`` split by what was hit (walls: obstacles of shape ``wall`` and a corridor's side
  walls; they sum to ``collisions``).  A collision is a MuJoCo contact (surface distance 0), not a
  centre distance below a radius as some testbeds count it (0.25 m).
- ``velocity_{min,avg,max}_mps``, ``acceleration_{min,avg,max}_mps2``, ``jerk_{min,avg,max}_mps3``
  (V, A, J): min / mean / max over the steps of ‖v‖, ‖a‖, ‖j‖ with v, a, j the first, second and
  third finite differences of the true positions (m/s, m/s², m/s³).
- ``clearing_distance_{min,avg}_m`` (CD): min / mean over the steps of the surface distance
  footprint → nearest static obstacle (the distance of ``min_clearance_obstacles_m``; Robot SF
  measures centre to obstacle points); null without obstacles.
- ``space_compliance`` (SC): share of the steps with a pedestrian other than the target within
  ``nav.personal_space_m`` (0.5 m, Robot SF's default) surface distance of the footprint.
- ``time_to_collision_min_s`` (TTC): minimum over the steps and the pedestrians other than the
  target of the time until the footprint capsule and the person's circle touch if both kept
  their velocity (the robot's translation v·(cos θ, sin θ), its turning ignored); 0 in contact,
  null when no one is ever on a collision course.
- ``command_fluency`` (CrowdBot): over the steps k ≥ 1 with a nonzero command,
  F_v = mean(1 − |v_k − v_{k−1}| / max|v|), F_ω likewise; fluency = min(F_v, F_ω) (1 = a constant
  command).
- ``relative_jerk`` (CrowdBot): (Σ_k ‖(j_v, j_ω)_k‖ · dt) / T / ``nav.relative_jerk_baseline``,
  j the jerk of the executed command (its second difference / dt², the jerk of
  ``motion.max_jerk``, Eq. 6.20), T the episode's duration; the baseline 13.80 is CrowdBot's
  (their reference drive), so 1 = as jerky as it.
- Crowd density within 2.5 m and 5 m is ``crowd_density_2_5m_ppsm`` / ``crowd_density_5m_ppsm``,
  not repeated here.

**Threshold profile** (``thresholds`` and ``threshold_profile``): every distance, speed, share and
window the metrics of ``experiments.metrics``, ``experiments.social_metrics``,
``experiments.counterfactual`` and this module compare with, name → value (the ``metrics.*`` /
``pipeline.*`` names are configuration keys; ``nav.*`` are this module's constants), and a
12-hex-digit hash of the table.  Two episodes measured with different thresholds are not
comparable: ``experiments.aggregate`` refuses to mix them.  The goal tolerance and the following
point are the task's, not metric thresholds, and are not part of the profile; nor, yet, are the
detection scores' radii (``detection``) and the pedestrians' path-efficiency minimum track.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, fields
from typing import Any, Dict, Mapping, Optional

import numpy as np

from sim.constants import FOOTPRINT_RADIUS_M
from sim.robot import footprint_segment

__all__ = ["NavThresholds", "NAV_THRESHOLDS", "DENSITY_RADII_M", "threshold_profile",
           "profile_hash", "time_to_collision", "failure_to_progress", "command_fluency",
           "nav_summary"]

#: Radii (m) of the crowd densities (``crowd_density_2_5m_ppsm``, ``crowd_density_5m_ppsm``).
DENSITY_RADII_M = (2.5, 5.0)


@dataclass(frozen=True)
class NavThresholds:
    """The reference metric set's thresholds (Robot SF's defaults; CrowdBot's jerk baseline)."""

    stalled_speed_mps: float = 0.05
    progress_m: float = 0.1
    progress_window_s: float = 5.0
    personal_space_m: float = 0.5
    relative_jerk_baseline: float = 13.80


NAV_THRESHOLDS = NavThresholds()

#: The ``metrics.*`` configuration keys that are thresholds of a metric.  The following point
#: (``follow_offset_m``, ``follow_side``) is the task, like the goal and its tolerance; the
#: counterfactual switch chooses what is computed, not how it is measured.
_CONFIG_THRESHOLDS = ("band_m", "discomfort_m", "at_fault_speed_mps",
                      "intimate_zone_m", "personal_zone_m", "path_changed_m", "min_seen_share",
                      "min_band_share", "max_fallback_share", "min_path_m")


def threshold_profile(config: Any, deadline_ms: float,
                      nav: NavThresholds = NAV_THRESHOLDS) -> Dict[str, float]:
    """Every threshold metrics.json is measured with, name → value (sorted by name)."""
    out: Dict[str, float] = {f"metrics.{k}": float(getattr(config, k)) for k in _CONFIG_THRESHOLDS}
    out["pipeline.deadline_ms"] = float(deadline_ms)
    out["nav.collision_surface_m"] = 0.0  # a collision is a contact
    out["nav.density_inner_radius_m"], out["nav.density_outer_radius_m"] = DENSITY_RADII_M
    out.update({f"nav.{f.name}": float(getattr(nav, f.name)) for f in fields(nav)})
    return dict(sorted(out.items()))


def profile_hash(thresholds: Mapping[str, Any]) -> str:
    """12 hex digits of the SHA-256 of the table as sorted JSON: equal tables, equal hashes."""
    text = json.dumps(dict(thresholds), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:12]


def _ray_circle(p: np.ndarray, u: np.ndarray, c: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Smallest t ≥ 0 with ‖p + t·u − c‖ = r per row (inf when never)."""
    d = p - c
    a = np.einsum("ij,ij->i", u, u)
    b = np.einsum("ij,ij->i", d, u)
    cc = np.einsum("ij,ij->i", d, d) - r * r
    disc = b * b - a * cc
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
    ok = (disc >= 0) & (a > 0) & (t >= 0)
    return np.where(ok, t, np.inf)


def time_to_collision(pose: np.ndarray, robot_velocity: np.ndarray, points: np.ndarray,
                      velocities: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Per person (P,): time (s) until the footprint capsule of ``pose`` (translating at
    ``robot_velocity``, world frame) touches the circle (``points``, ``radii``) moving at
    ``velocities``; 0 when already touching, inf when their constant-velocity paths never meet.

    In the robot's translating frame the person moves along p + t·u, u = v_person − v_robot; the
    capsule is every point within R = 0.40 m + r of its axis segment AB, so the first contact is
    the earliest entry of that ray into the two end discs or the band |(p + t·u − A)·n| ≤ R.
    """
    pts = np.asarray(points, float).reshape(-1, 2)
    if pts.shape[0] == 0:
        return np.zeros(0)
    u = np.asarray(velocities, float).reshape(-1, 2) - np.asarray(robot_velocity, float)[:2]
    big_r = FOOTPRINT_RADIUS_M + np.asarray(radii, float).reshape(-1)
    a, b = footprint_segment(np.asarray(pose, float))
    ab = b - a
    length = float(np.hypot(*ab))
    e = ab / length
    n = np.array([-e[1], e[0]])
    rel = pts - a
    s0 = np.clip(rel @ e, 0.0, length)
    gap = np.hypot(*(rel - s0[:, None] * e).T)
    t = np.minimum(_ray_circle(pts, u, np.broadcast_to(a, pts.shape), big_r),
                   _ray_circle(pts, u, np.broadcast_to(b, pts.shape), big_r))
    h0, un, s_rel, us = rel @ n, u @ n, rel @ e, u @ e
    for side in (1.0, -1.0):
        with np.errstate(divide="ignore", invalid="ignore"):  # parallel to the side: inf/nan
            ts = (side * big_r - h0) / un
            s = s_rel + ts * us
        ok = (un != 0) & (ts >= 0) & (s >= 0) & (s <= length)
        t = np.minimum(t, np.where(ok, ts, np.inf))
    return np.where(gap <= big_r, 0.0, t)


def failure_to_progress(goal_distance_m: np.ndarray, dt_s: float, window_s: float,
                        progress_m: float) -> int:
    """Robot SF's FP: windows of ⌈window/dt⌉ steps whose distance to the goal fell by < δ."""
    d = np.asarray(goal_distance_m, float)
    w = int(math.ceil(window_s / dt_s - 1e-9))
    if w < 1 or d.size < w:
        return 0
    return int(np.count_nonzero(d[: d.size - w + 1] - d[w - 1:] < progress_m))


def command_fluency(cmd: np.ndarray) -> Optional[float]:
    """CrowdBot's command fluency min(F_v, F_ω) of the (T, 2) executed commands (module docstring);
    None without a nonzero command after the first step."""
    c = np.asarray(cmd, float).reshape(-1, 2)
    if c.shape[0] < 2:
        return None
    moving = np.any(c[1:] != 0.0, axis=1)
    if not moving.any():
        return None
    step = np.abs(np.diff(c, axis=0))[moving]
    peak = np.abs(c).max(axis=0)
    f = [float(np.mean(1.0 - step[:, i] / peak[i])) if peak[i] > 0 else 1.0 for i in range(2)]
    return min(f)


def _mmm(x: np.ndarray, unit: str, name: str) -> Dict[str, Optional[float]]:
    m = np.hypot(x[:, 0], x[:, 1]) if len(x) else np.zeros(0)
    if m.size == 0:
        return {f"{name}_{k}_{unit}": None for k in ("min", "avg", "max")}
    return {f"{name}_min_{unit}": float(m.min()), f"{name}_avg_{unit}": float(m.mean()),
            f"{name}_max_{unit}": float(m.max())}


def nav_summary(*, success: bool, collisions: Mapping[str, int], goal_reached: Optional[bool],
                has_task: bool, positions: np.ndarray, goal: Optional[np.ndarray], path_m: float,
                dt_s: float, cmd: np.ndarray, cmd_jerk: np.ndarray, obstacle_clearance_m: np.ndarray,
                surface_m: np.ndarray, target_index: int, ttc_s: np.ndarray,
                nav: NavThresholds = NAV_THRESHOLDS) -> Dict[str, Any]:
    """The ``nav`` section of metrics.json (definitions: module docstring).

    ``collisions``: ``{"wall", "obstacle", "person"}`` event counts; ``positions`` (T, 2) true
    robot centres; ``cmd_jerk`` (T−2, 2) the executed command's jerk; ``obstacle_clearance_m`` (T,)
    (inf without obstacles); ``surface_m`` (T, P); ``ttc_s`` (T,) per-step minimum TTC."""
    p = np.asarray(positions, float).reshape(-1, 2)
    steps = p.shape[0]
    vel = np.diff(p, axis=0) / dt_s
    acc = np.diff(vel, axis=0) / dt_s
    jerk = np.diff(acc, axis=0) / dt_s
    speed = np.hypot(vel[:, 0], vel[:, 1]) if len(vel) else np.zeros(0)
    fp: Optional[int] = None
    spl: Optional[float] = None
    if goal is not None and steps:
        g = np.asarray(goal, float)[:2]
        fp = failure_to_progress(np.hypot(*(p - g).T), dt_s, nav.progress_window_s, nav.progress_m)
        shortest = float(np.hypot(*(g - p[0])))
        spl = float(success) * (shortest / max(path_m, shortest) if shortest > 0 else 1.0)
    n_coll = int(sum(collisions.values()))
    if success:
        outcome = "success"
    elif n_coll:
        outcome = "collision"
    elif goal_reached or not has_task:
        outcome = "failure"
    elif fp:
        outcome = "failure_to_progress"
    else:
        outcome = "timeout"
    oc = np.asarray(obstacle_clearance_m, float)
    oc = oc[np.isfinite(oc)]
    s = np.asarray(surface_m, float).reshape(steps, -1) if steps else np.zeros((0, 0))
    if 0 <= target_index < s.shape[1]:
        s = np.delete(s, target_index, axis=1)
    ttc = np.asarray(ttc_s, float)
    ttc_min = float(ttc.min()) if ttc.size and np.isfinite(ttc.min()) else None
    cj = np.asarray(cmd_jerk, float).reshape(-1, 2)
    duration = steps * dt_s
    rel_jerk = (float(np.hypot(cj[:, 0], cj[:, 1]).sum() * dt_s / duration / nav.relative_jerk_baseline)
                if duration > 0 else None)
    out: Dict[str, Any] = {
        "outcome": outcome,
        "timeout": outcome == "timeout",
        "failure_to_progress": fp,
        "stalled_time_s": float(np.count_nonzero(speed < nav.stalled_speed_mps) * dt_s),
        "spl": spl,
        "collisions_wall": int(collisions.get("wall", 0)),
        "collisions_obstacle": int(collisions.get("obstacle", 0)),
        "collisions_person": int(collisions.get("person", 0)),
    }
    out.update(_mmm(vel, "mps", "velocity"))
    out.update(_mmm(acc, "mps2", "acceleration"))
    out.update(_mmm(jerk, "mps3", "jerk"))
    out.update({
        "clearing_distance_min_m": float(oc.min()) if oc.size else None,
        "clearing_distance_avg_m": float(oc.mean()) if oc.size else None,
        "space_compliance": float((s < nav.personal_space_m).any(axis=1).mean()) if steps else 0.0,
        "time_to_collision_min_s": ttc_min,
        "command_fluency": command_fluency(cmd),
        "relative_jerk": rel_jerk,
    })
    return out
