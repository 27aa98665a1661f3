"""Episode metrics: measured every control step, summarised into metrics.json.

Definitions (frames and formulas; docs/metrics.md repeats them):
- ``min_clearance_m`` covers pedestrians other than the target and static obstacles; the target's
  own clearance is ``min_clearance_target_m`` (following keeps the robot close to it on purpose).
- Distances to pedestrians are *surface* distances between the robot footprint capsule (axis from
  x +0.05 to −0.50 m in the robot frame, radius 0.40 m) and the pedestrian's circle (radius r):
  ``dist(point, segment) − 0.40 − r``; to static obstacles, MuJoCo's ``mj_geomDistance`` between
  the footprint and the obstacle geom.  Negative = interpenetration.
- ``collisions``: number of contact *events*: a robot contact with a pedestrian or obstacle that was
  not in contact at the previous control step (MuJoCo contacts of the footprint geom), split into
  ``collisions_at_fault`` / ``collisions_not_at_fault`` by the robot's approach speed at onset
  (``experiments.social_metrics``, which also defines the ``social`` section).
- ``motion.max_accel`` / ``max_jerk``: from the executed command (v, ω) at 20 Hz, finite differences
  (Eq. 6.20); ``derivative_cost`` = Σ|a_v| + Σ|a_ω| (Eq. 6.21); ``distance_cost`` = Σ_k ‖p_k − p*‖ with
  p* the goal or the desired following point (thesis §6.2 grid search).
- Following: error = ‖p_robot − p_follow‖ with p_follow the target's true position offset by
  ``follow_offset_m`` to its ``follow_side`` (perpendicular to its velocity); time in band = time
  with error ≤ ``band_m``; lost frames = steps where perception reports the target not visible.
- ``discomfort_frequency``: share of steps with a pedestrian surface distance < ``discomfort_m``.
- ``target.band_share``: share of the run's steps with the following error ≤ ``band_m``
  (``time_in_band_s`` / ``sim_time_s``); ``control.fallback_share``: share of the steps whose
  executed command was not the controller's own (status ``fallback`` or ``brake``, the steps
  counted in ``solver_failures``).
- ``success`` is true only for something that happened, and because of the robot:
  - no collision;
  - the controller's own commands drove: ``control.fallback_share`` ≤ ``max_fallback_share``
    (a run braking or falling back on every step is never a success);
  - the robot moved when the task needed it: ``motion.path_length_m`` ≥ ``min_path_m`` unless a
    robot standing at its start would have achieved it (a goal always needs motion; following
    needs it when a robot left at its start would have been out of the band at a step with the
    target present);
  - and per task
    - goal: the robot centre came within ``tolerance_m`` (finite) of a finite goal at a step after
      the first (a robot that starts within tolerance has achieved nothing);
    - following: the target was present on at least ``min_seen_share`` of the steps
      (``target.present_ratio``), perception reported it visible on at least that share
      (``target.visibility_ratio``, when the policy reports visibility), the robot was in the
      following band on at least ``min_band_share`` of the steps (``target.band_share``) and the
      p95 following error is within 3·``band_m`` + ``follow_offset_m``.
  A scenario with a target whose target never exists, or with neither task, is not a success.
- Compute: wall-clock ms per stage (median / p99 / max); deadline misses = steps over 50 ms.
- ``nav``: the reference social-navigation metric set (outcome, failure to progress, stalled time,
  SPL, collisions by kind, velocity / acceleration / jerk, clearing distance, space compliance,
  time to collision, command fluency, relative jerk) and ``thresholds`` / ``threshold_profile``:
  every threshold of this file and its hash (``experiments.navmetrics``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from experiments.config import MetricsConfig
from experiments.navmetrics import (
    DENSITY_RADII_M,
    nav_summary,
    profile_hash,
    threshold_profile,
    time_to_collision,
)
from experiments.social_metrics import at_fault, path_irregularity, zone_summary
from pipeline.types import DEADLINE_MS
from sim.constants import FOOTPRINT_RADIUS_M
from sim.robot import footprint_segment

__all__ = ["MetricsRecorder", "StepMeasures", "StepMeter", "capsule_point_distance", "follow_point",
           "FOOTPRINT_RADIUS_M"]


def capsule_point_distance(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance (m) from each point (P, 2) to the footprint capsule's axis segment of ``pose``."""
    a, b = footprint_segment(pose)
    ab = b - a
    t = np.minimum(np.maximum(((points - a) @ ab) / float(ab @ ab), 0.0), 1.0)
    q = points - (a + t[:, None] * ab)
    return np.sqrt(q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1])  # = np.linalg.norm(q, axis=1)


def follow_point(target_xy: np.ndarray, target_vel: np.ndarray, cfg: MetricsConfig,
                 last_dir: np.ndarray) -> np.ndarray:
    """Desired following position: beside the target (left/right of its heading) or behind it."""
    speed = float(np.hypot(*target_vel))
    d = target_vel / speed if speed > 0.05 else last_dir
    if cfg.follow_side == "behind":
        return target_xy - cfg.follow_offset_m * d
    n = np.array([-d[1], d[0]])
    sign = 1.0 if cfg.follow_side == "left" else -1.0
    return target_xy + sign * cfg.follow_offset_m * n


def _stats(x: List[float]) -> Dict[str, float]:
    a = np.asarray(x, dtype=float)
    if a.size == 0:
        return {"median": 0.0, "p99": 0.0, "max": 0.0}
    return {
        "median": float(np.median(a)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


@dataclass(frozen=True)
class StepMeasures:
    """What one control step measured on the ground truth (one definition: metrics.json and the
    environments' rewards both read it).

    ``surface_m``: surface distance footprint → every pedestrian (inf when absent);
    ``clearance_pedestrians_m``: its minimum over the pedestrians *other than the target* (inf when
    none); ``clearance_target_m``: the target's (None without an active target);
    ``discomfort``: ``clearance_pedestrians_m < discomfort_m`` (the target excluded: following keeps
    the robot close to it on purpose); ``follow_error_m``: ‖p_robot − p_follow‖ (NaN without an
    active target); ``new_contacts_pedestrians`` / ``new_contacts_obstacles``: contact events (not in
    contact at the previous step), ``new_contacts_pedestrians_at_fault`` those of them the robot
    drove into (``experiments.social_metrics.at_fault``); ``goal_distance_m``: robot centre to
    the goal (None without one); ``still_follow_error_m``: the following error of a robot that had
    stayed at its first measured position (NaN without an active target: does the task need motion);
    ``density_2_5m`` / ``density_5m``: people per m² whose centre is within 2.5 / 5 m (None when
    nobody is present); ``new_contacts_walls``: those of ``new_contacts_obstacles`` with a wall;
    ``ttc_s``: the smallest constant-velocity time to collision with a pedestrian other than the
    target (``experiments.navmetrics.time_to_collision``; inf when none is on a collision course
    or the velocities are unknown).
    """

    surface_m: np.ndarray
    clearance_pedestrians_m: float
    clearance_target_m: Optional[float]
    discomfort: bool
    follow_error_m: float
    new_contacts_pedestrians: int
    new_contacts_obstacles: int
    goal_distance_m: Optional[float]
    density_2_5m: Optional[float]
    density_5m: Optional[float]
    new_contacts_pedestrians_at_fault: int = 0
    still_follow_error_m: float = float("nan")
    new_contacts_walls: int = 0
    ttc_s: float = float("inf")

    @property
    def new_contacts(self) -> int:
        return self.new_contacts_pedestrians + self.new_contacts_obstacles


class StepMeter:
    """Per-episode state of the per-step measures (previous contacts, the target's last heading)."""

    def __init__(self, config: MetricsConfig, goal: Optional[np.ndarray] = None,
                 walls: Sequence[int] = ()) -> None:
        """``walls``: the obstacle indices that are walls (``nav.collisions_wall``)."""
        self.config = config
        self.goal = None if goal is None else np.asarray(goal, float)
        self.walls = frozenset(int(i) for i in walls)
        self.reset()

    def reset(self) -> None:
        self._prev_contacts: frozenset = frozenset()
        self._last_dir = np.array([1.0, 0.0])
        self._start_xy: Optional[np.ndarray] = None

    def measure(self, pose_true: np.ndarray, ped_positions: np.ndarray, ped_radii: np.ndarray,
                ped_active: np.ndarray, target_index: int, target_velocity: Optional[np.ndarray],
                contacts_peds: np.ndarray, contacts_obs: np.ndarray,
                robot_twist: Optional[np.ndarray] = None,
                ped_velocities: Optional[np.ndarray] = None) -> StepMeasures:
        """``robot_twist`` (v, ω) true: judges who is at fault in new pedestrian contacts (None:
        the robot is taken as still, never at fault); with ``ped_velocities`` (P, 2) it also gives
        the time to collision."""
        pose = np.asarray(pose_true, dtype=float)
        if self._start_xy is None:
            self._start_xy = pose[:2].copy()
        act = np.asarray(ped_active, bool)
        # Surface distance of every present pedestrian, once; target / others / per-pedestrian
        # minima are all read from it.
        surf = np.full(act.shape[0], np.inf)
        if act.any():
            surf[act] = capsule_point_distance(pose, ped_positions[act]) - FOOTPRINT_RADIUS_M - ped_radii[act]
        target_clear = None
        if 0 <= target_index < len(act) and act[target_index]:
            target_clear = float(surf[target_index])
        others = act.copy()
        if 0 <= target_index < len(act):
            others[target_index] = False
        clear = float(surf[others].min()) if others.any() else np.inf
        d25 = d5 = None
        if act.any():
            dp = ped_positions[act] - pose[:2]
            centre_d = np.sqrt(dp[:, 0] * dp[:, 0] + dp[:, 1] * dp[:, 1])
            r_in, r_out = DENSITY_RADII_M
            d25 = float((centre_d <= r_in).sum() / (np.pi * r_in**2))
            d5 = float((centre_d <= r_out).sum() / (np.pi * r_out**2))
        ttc = float("inf")
        if others.any() and robot_twist is not None and ped_velocities is not None:
            v = float(robot_twist[0])
            vr = np.array([v * np.cos(pose[2]), v * np.sin(pose[2])])
            ttc = float(time_to_collision(pose, vr, ped_positions[others],
                                          np.asarray(ped_velocities, float)[others],
                                          ped_radii[others]).min())
        now = frozenset([("p", int(i)) for i in contacts_peds] + [("o", int(j)) for j in contacts_obs])
        new = now - self._prev_contacts
        self._prev_contacts = now
        new_peds = np.array(sorted(i for k, i in new if k == "p"), dtype=np.int64)
        fault = 0
        if new_peds.size and robot_twist is not None:
            fault = int(at_fault(pose, np.asarray(robot_twist, float), ped_positions[new_peds],
                                 self.config.at_fault_speed_mps).sum())
        err = still = float("nan")
        if target_index >= 0 and target_velocity is not None and act[target_index]:
            tv = np.asarray(target_velocity, float)
            sp = float(np.hypot(*tv))
            if sp > 0.05:
                self._last_dir = tv / sp
            fp = follow_point(ped_positions[target_index], tv, self.config, self._last_dir)
            err = float(np.linalg.norm(pose[:2] - fp))
            still = float(np.linalg.norm(self._start_xy - fp))
        goal_d = None if self.goal is None else float(np.linalg.norm(pose[:2] - self.goal))
        return StepMeasures(
            surface_m=surf, clearance_pedestrians_m=clear, clearance_target_m=target_clear,
            discomfort=bool(clear < self.config.discomfort_m), follow_error_m=err,
            new_contacts_pedestrians=int(new_peds.size),
            new_contacts_pedestrians_at_fault=fault,
            new_contacts_obstacles=sum(1 for k, _ in new if k == "o"),
            new_contacts_walls=sum(1 for k, j in new if k == "o" and j in self.walls),
            ttc_s=ttc,
            goal_distance_m=goal_d, density_2_5m=d25, density_5m=d5, still_follow_error_m=still,
        )


@dataclass
class MetricsRecorder:
    """Accumulates one episode's :class:`StepMeasures`; ``summary()`` returns the metrics.json dict."""

    config: MetricsConfig
    dt_s: float
    goal: Optional[np.ndarray] = None
    goal_tolerance_m: float = 0.3
    deadline_ms: float = DEADLINE_MS
    has_target: bool = False  # the scenario has a target to follow (following task)
    t: List[float] = field(default_factory=list)
    pose: List[np.ndarray] = field(default_factory=list)
    cmd: List[tuple] = field(default_factory=list)
    status: List[str] = field(default_factory=list)
    ped_clear: List[float] = field(default_factory=list)
    target_clear: List[float] = field(default_factory=list)
    ped_min_clear: Optional[np.ndarray] = None  # per pedestrian, over the episode
    surface: List[np.ndarray] = field(default_factory=list)  # per step, per pedestrian (m)
    target_index: int = -1
    obs_clear: List[float] = field(default_factory=list)
    contact_force: List[float] = field(default_factory=list)
    follow_err: List[float] = field(default_factory=list)
    target_visible: List[bool] = field(default_factory=list)
    timings: Dict[str, List[float]] = field(default_factory=lambda: {
        "perception": [], "planning": [], "control": [], "step": []})
    solver_failures: int = 0
    collisions: int = 0
    ped_collisions: int = 0
    obstacle_collisions: int = 0
    wall_collisions: int = 0
    ttc: List[float] = field(default_factory=list)  # per step, s (inf: no collision course)
    collisions_at_fault: int = 0
    goal_time: Optional[float] = None
    discomfort_steps: int = 0
    density_25: List[float] = field(default_factory=list)
    density_5: List[float] = field(default_factory=list)
    target_dist_cost: float = 0.0
    still_out_steps: int = 0  # steps a robot standing at its start would have been out of the band
    detection: Dict[str, Any] = field(default_factory=dict)
    extra: Dict[str, Any] = field(default_factory=dict)

    def record(
        self,
        t_s: float,
        pose_true: np.ndarray,
        command: tuple,
        status: str,
        m: StepMeasures,
        contact_force_n: float,
        obstacle_clearance_m: float,
        timings_ms: Dict[str, float],
        target_visible: Optional[bool],
    ) -> None:
        """Add one control step: the executed command and its status, the step's measures."""
        self.t.append(float(t_s))
        self.pose.append(np.asarray(pose_true, dtype=float).copy())
        self.cmd.append((float(command[0]), float(command[1])))
        self.status.append(status)
        if self.ped_min_clear is None:
            self.ped_min_clear = m.surface_m.copy()
        else:
            np.minimum(self.ped_min_clear, m.surface_m, out=self.ped_min_clear)
        self.surface.append(m.surface_m)
        if m.clearance_target_m is not None:
            self.target_clear.append(m.clearance_target_m)
        self.ped_clear.append(m.clearance_pedestrians_m)
        self.discomfort_steps += int(m.discomfort)
        if m.density_2_5m is not None:
            self.density_25.append(m.density_2_5m)
            self.density_5.append(m.density_5m)
        self.obs_clear.append(float(obstacle_clearance_m))
        self.contact_force.append(float(contact_force_n))
        self.collisions += m.new_contacts
        self.ped_collisions += m.new_contacts_pedestrians
        self.obstacle_collisions += m.new_contacts_obstacles
        self.wall_collisions += m.new_contacts_walls
        self.ttc.append(m.ttc_s)
        self.collisions_at_fault += m.new_contacts_pedestrians_at_fault + m.new_contacts_obstacles
        for k in self.timings:
            if k in timings_ms:
                self.timings[k].append(float(timings_ms[k]))
        if status in ("fallback", "brake"):
            self.solver_failures += 1
        if np.isfinite(m.follow_error_m):
            self.follow_err.append(m.follow_error_m)
            self.target_dist_cost += m.follow_error_m
        self.still_out_steps += int(m.still_follow_error_m > self.config.band_m)
        if target_visible is not None:
            self.target_visible.append(bool(target_visible))
        if self.goal_time is None and m.goal_distance_m is not None:
            if m.goal_distance_m <= self.goal_tolerance_m:
                self.goal_time = float(t_s)

    @property
    def goal_reached(self) -> bool:
        return self.goal_time is not None

    def clearance_by_class(self, classes) -> Dict[str, Optional[float]]:
        """Minimum surface distance per pedestrian class (``World.pedestrian_classes``)."""
        if self.ped_min_clear is None or not len(classes):
            return {}
        cls = np.asarray(classes)
        out: Dict[str, Optional[float]] = {}
        for c in sorted(set(cls.tolist())):
            v = float(self.ped_min_clear[cls == c].min())
            out[c] = v if np.isfinite(v) else None
        return out

    def social_summary(self, pose: np.ndarray) -> Dict[str, Any]:
        """Proxemic zones and path irregularity (``experiments.social_metrics``)."""
        surf = np.asarray(self.surface, float).reshape(len(self.surface), -1)
        out = zone_summary(surf, self.dt_s, self.target_index, self.config.intimate_zone_m,
                           self.config.personal_zone_m)
        out["path_irregularity_rad"] = path_irregularity(pose, self.goal, self.goal_tolerance_m)
        return out

    def _success(self, fe: np.ndarray, steps: int, visibility: Optional[float], path_m: float,
                 fallback_share: float) -> bool:
        """The module docstring's ``success``: no collision, the scenario's task achieved, by the
        controller's own commands and, when the task needed it, by the robot's own travel."""
        if steps == 0 or self.collisions:
            return False
        cfg = self.config
        tasks = []
        needs_motion = False
        if self.goal is not None:
            tasks.append(bool(
                self.goal_time is not None and self.goal_time > 0.0
                and np.all(np.isfinite(self.goal)) and np.isfinite(self.goal_tolerance_m)))
            needs_motion = True  # reached after the start: it began outside the tolerance
        if self.has_target:
            present = fe.size > 0 and fe.size / steps >= cfg.min_seen_share
            seen = visibility is None or visibility >= cfg.min_seen_share
            bound = 3.0 * cfg.band_m + cfg.follow_offset_m
            in_band = fe.size > 0 and float((fe <= cfg.band_m).sum()) / steps >= cfg.min_band_share
            tasks.append(bool(present and seen and in_band
                              and float(np.percentile(fe, 95)) <= bound))
            needs_motion |= self.still_out_steps > 0
        own = fallback_share <= cfg.max_fallback_share
        moved = path_m >= cfg.min_path_m or not needs_motion
        return bool(tasks and all(tasks) and own and moved)

    def summary(self, scenario: str, seed: int, realtime_factor: float, wall_s: float) -> Dict[str, Any]:
        pose = np.asarray(self.pose).reshape(-1, 3)
        cmd = np.asarray(self.cmd, float).reshape(-1, 2)
        dt = self.dt_s
        path = float(np.linalg.norm(np.diff(pose[:, :2], axis=0), axis=1).sum()) if len(pose) > 1 else 0.0
        acc = np.diff(cmd, axis=0) / dt if len(cmd) > 1 else np.zeros((0, 2))
        jerk = np.diff(acc, axis=0) / dt if len(acc) > 1 else np.zeros((0, 2))
        if self.goal is not None:
            dist_cost = float(np.linalg.norm(pose[:, :2] - self.goal, axis=1).sum())
        else:
            dist_cost = float(self.target_dist_cost)
        fe = np.asarray(self.follow_err, float)
        steps = len(self.t)
        in_band = int((fe <= self.config.band_m).sum())
        # one definition of "not the controller's own command": the steps counted as solver failures
        fallback_share = float(self.solver_failures / steps) if steps else 0.0
        min_ped = float(np.min(self.ped_clear)) if self.ped_clear else float("inf")
        min_obs = float(np.min(self.obs_clear)) if self.obs_clear else float("inf")
        step_ms = self.timings["step"]
        target: Dict[str, Any] = {
            "mean_error_m": float(fe.mean()) if fe.size else None,
            "p95_error_m": float(np.percentile(fe, 95)) if fe.size else None,
            "lost_frames": int(sum(1 for v in self.target_visible if not v)),
            "time_in_band_s": float(in_band * dt),
            "band_share": float(in_band / steps) if steps else 0.0,
            "visibility_ratio": (
                float(np.mean(self.target_visible)) if self.target_visible else None
            ),
        }
        target["present_ratio"] = float(fe.size / steps) if steps else 0.0
        success = self._success(fe, steps, target["visibility_ratio"], path, fallback_share)
        finite = lambda x: None if not np.isfinite(x) else float(x)  # noqa: E731
        out: Dict[str, Any] = {
            "scenario": scenario,
            "seed": int(seed),
            "sim_time_s": float(steps * dt),
            "steps": steps,
            "success": success,
            "collisions": int(self.collisions),
            "collisions_pedestrians": int(self.ped_collisions),
            "collisions_obstacles": int(self.obstacle_collisions),
            "collisions_at_fault": int(self.collisions_at_fault),
            "collisions_not_at_fault": int(self.collisions - self.collisions_at_fault),
            "max_contact_force_n": float(max(self.contact_force, default=0.0)),
            "min_clearance_m": finite(min(min_ped, min_obs)),
            "min_clearance_pedestrians_m": finite(min_ped),
            "min_clearance_obstacles_m": finite(min_obs),
            "min_clearance_target_m": finite(min(self.target_clear)) if self.target_clear else None,
            "discomfort_frequency": float(self.discomfort_steps / steps) if steps else 0.0,
            "crowd_density_2_5m_ppsm": float(np.mean(self.density_25)) if self.density_25 else 0.0,
            "crowd_density_5m_ppsm": float(np.mean(self.density_5)) if self.density_5 else 0.0,
            "target": target,
            "goal": {
                "reached": bool(self.goal_reached) if self.goal is not None else None,
                "time_to_goal_s": self.goal_time,
            },
            "motion": {
                "max_accel": float(np.abs(acc[:, 0]).max()) if len(acc) else 0.0,
                "max_ang_accel": float(np.abs(acc[:, 1]).max()) if len(acc) else 0.0,
                "max_jerk": float(np.abs(jerk[:, 0]).max()) if len(jerk) else 0.0,
                "max_ang_jerk": float(np.abs(jerk[:, 1]).max()) if len(jerk) else 0.0,
                "distance_cost": dist_cost,
                "derivative_cost": float(np.abs(acc).sum()) if len(acc) else 0.0,
                "path_length_m": path,
            },
            "compute": {
                **{f"{k}_ms": _stats(v) for k, v in self.timings.items()},
                "deadline_misses": int(sum(1 for x in step_ms if x > self.deadline_ms)),
            },
            "realtime_factor": float(realtime_factor),
            "wall_time_s": float(wall_s),
            "solver_failures": int(self.solver_failures),
            "command_status": {s: self.status.count(s) for s in sorted(set(self.status))},
            "control": {"fallback_share": fallback_share},
            "detection": dict(self.detection),
            "social": self.social_summary(pose),
            "nav": nav_summary(
                success=success, goal_reached=self.goal_reached if self.goal is not None else None,
                has_task=self.goal is not None or self.has_target,
                collisions={"wall": self.wall_collisions, "person": self.ped_collisions,
                            "obstacle": self.obstacle_collisions - self.wall_collisions},
                positions=pose[:, :2], goal=self.goal, path_m=path, dt_s=dt, cmd=cmd,
                cmd_jerk=jerk, obstacle_clearance_m=np.asarray(self.obs_clear, float),
                surface_m=np.asarray(self.surface, float).reshape(steps, -1) if steps else
                np.zeros((0, 0)), target_index=self.target_index,
                ttc_s=np.asarray(self.ttc, float)),
        }
        thresholds = threshold_profile(self.config, self.deadline_ms)
        out["thresholds"] = thresholds
        out["threshold_profile"] = profile_hash(thresholds)
        out.update(self.extra)
        return out
