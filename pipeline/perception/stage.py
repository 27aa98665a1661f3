"""The perception stage: scans + robot state + people detections → tracked, enlarged Obstacles and the Target (thesis ch. 7, §8.2)."""

from __future__ import annotations

import dataclasses
import functools
import logging
from dataclasses import dataclass, field
from typing import Optional, Sequence, Tuple

import numpy as np

from pipeline.perception.common import Detections, SingleThread
from pipeline.perception.dbscan import DBSCANConfig, detect_dbscan
from pipeline.perception.enlargement import ENLARGEMENTS, enlarge_obstacles
from pipeline.perception.gmm import GMMApproachConfig, GMMConfig, GMMDetector, detect_gmm_approach
from pipeline.perception.kmeans import KMeansConfig, KMeansDetector
from pipeline.perception.lof import LOFConfig
from pipeline.perception.scan_points import ScanPoints, scans_to_points
from pipeline.perception.segmentation import SegmentationConfig, detect_segments
from pipeline.perception.target_choice import TargetChoiceConfig, TargetChooser
from pipeline.perception.tracking import MultiTargetTracker, TrackerConfig, TrackSet
from pipeline.perception.velocity import VELOCITY_FILTERS
from pipeline.types import Obstacles, PeopleDetections, RobotState, Scan, Target

__all__ = ["METHODS", "PerceptionConfig", "PerceptionOutput", "Perception", "make_detector"]

_LOG = logging.getLogger(__name__)

#: Detection methods.  "segments" (default, ours): adjacent-beam segmentation + radius-prior
#: circle fit; "dbscan": DBSCAN clusters + the same circle fit; "kmeans": thesis §7.3
#: (K = 10, Alg 11 fusion, spherical r = max distance); "gmm": thesis §7.2.3 GMM(15) + Alg 9
#: fusion; "gmm_lof": LOF outlier removal then GMM (the thesis' Python path); "gmm_approach1" /
#: "gmm_approach2": §7.2.1/§7.2.2 with the people detections as known centroids.
METHODS = ("segments", "dbscan", "kmeans", "gmm", "gmm_lof", "gmm_approach1", "gmm_approach2")


@dataclass(frozen=True)
class PerceptionConfig:
    """Perception configuration; defaults are the thesis values where the thesis has one.

    ``robot_radius_m`` 0.3 and ``safety_margin_m`` 0.2 are the thesis ch. 8 values used in the
    enlargement (``enlargement`` "linear" Eq 8.4, "sqrt" Eq 8.11, "none").  ``max_view_rad_m`` /
    ``analysis_rad_m`` are the thesis' max_view_rad / analysis_rad (§7.2.3).  The top-level
    ``velocity_filter`` and ``initial_target_hint`` override the ones in ``tracker``/``target``.
    ``limit_threads`` runs the sklearn-based detectors with one BLAS/OpenMP thread (see
    :class:`~pipeline.perception.common.SingleThread`); our "segments" detector needs none.
    """

    method: str = "segments"
    velocity_filter: str = "kalman"
    enlargement: str = "linear"
    robot_radius_m: float = 0.3
    safety_margin_m: float = 0.2
    max_view_rad_m: float = 6.0
    analysis_rad_m: float = 3.0
    initial_target_hint: Optional[Tuple[float, float]] = None
    exclude_target: bool = True
    limit_threads: bool = True
    segmentation: SegmentationConfig = SegmentationConfig()
    dbscan: DBSCANConfig = DBSCANConfig()
    kmeans: KMeansConfig = KMeansConfig()
    gmm: GMMConfig = GMMConfig()
    lof: LOFConfig = LOFConfig()
    gmm_approach: GMMApproachConfig = GMMApproachConfig()
    tracker: TrackerConfig = TrackerConfig()
    target: TargetChoiceConfig = TargetChoiceConfig()

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.velocity_filter not in VELOCITY_FILTERS:
            raise ValueError(f"velocity_filter must be one of {VELOCITY_FILTERS}, got {self.velocity_filter!r}")
        if self.enlargement not in ENLARGEMENTS:
            raise ValueError(f"enlargement must be one of {ENLARGEMENTS}, got {self.enlargement!r}")


@dataclass(frozen=True)
class PerceptionOutput:
    """Result of one perception step.

    ``obstacles``: confirmed tracks, target excluded, axes enlarged (Eq 8.4/8.11), velocities,
    stable ``track_id``.  ``raw_obstacles``: the same before enlargement.  ``tracks``: all
    output tracks *including* the target, not enlarged (for evaluation).  ``points_world[M,2]``:
    scan points after cropping.  ``n_detections``: detections this frame (before tracking).
    ``status``: "ok", "bad_pose", "empty_scan", "detector_error", "target_occluded",
    "target_lost" or "no_target".
    """

    obstacles: Obstacles
    target: Target
    raw_obstacles: Obstacles
    points_world: np.ndarray
    n_detections: int
    status: str
    detections: Detections = field(default_factory=Detections)
    track_set: Optional[TrackSet] = None
    track_mask: Optional[np.ndarray] = None

    @functools.cached_property
    def tracks(self) -> Obstacles:
        """All output tracks including the target, not enlarged (built on first access)."""
        if self.track_set is None:
            return Obstacles()
        return self.track_set.to_obstacles(self.track_mask)


class _SegmentsDetector:
    def __init__(self, cfg: SegmentationConfig):
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:

        self.walls = Detections.empty()

    def detect(self, sp: ScanPoints, t_s: float, people) -> Detections:
        if not self.cfg.emit_walls:
            return detect_segments(sp, self.cfg)
        out: list = []
        det = detect_segments(sp, self.cfg, walls_out=out)
        self.walls = out[0] if out else Detections.empty()
        return det


class _DBSCANDetector:
    def __init__(self, cfg: DBSCANConfig, seg: SegmentationConfig):
        self.cfg, self.seg = cfg, seg

    def reset(self) -> None:
        pass

    def detect(self, sp: ScanPoints, t_s: float, people) -> Detections:
        return detect_dbscan(sp.points, sp.viewpoints, self.cfg, self.seg)


class _GMMApproachDetector:
    def __init__(self, cfg: GMMApproachConfig, approach: int, seed: int, shrink_m: float):
        self.cfg, self.approach, self.seed, self.shrink_m = cfg, approach, seed, shrink_m

    def reset(self) -> None:
        pass

    def detect(self, sp: ScanPoints, t_s: float, people) -> Detections:
        if people is None or len(people) == 0:
            return Detections.empty()
        return detect_gmm_approach(sp.points, people.positions, self.approach, self.cfg, self.seed)


def make_detector(config: PerceptionConfig, seed: int = 0):
    """The stateful detector object of ``config.method`` (``detect(ScanPoints, t_s, people)``)."""
    m = config.method
    if m == "segments":
        return _SegmentsDetector(config.segmentation)
    if m == "dbscan":
        return _DBSCANDetector(config.dbscan, config.segmentation)
    if m == "kmeans":
        return KMeansDetector(config.kmeans, seed)
    if m == "gmm":
        return GMMDetector(config.gmm, seed, lof=None)
    if m == "gmm_lof":
        return GMMDetector(config.gmm, seed, lof=config.lof)
    if m == "gmm_approach1":
        return _GMMApproachDetector(config.gmm_approach, 1, seed,
                                    config.robot_radius_m + config.safety_margin_m)
    if m == "gmm_approach2":
        return _GMMApproachDetector(config.gmm_approach, 2, seed, 0.0)
    raise ValueError(m)


class Perception:
    """Perception stage with explicit state (detector warm starts, tracks, target choice)."""

    def __init__(self, config: PerceptionConfig = PerceptionConfig(), seed: int = 0):
        self.config = config
        self.seed = int(seed)
        self._tracker_cfg = dataclasses.replace(config.tracker, velocity_filter=config.velocity_filter)
        self._target_cfg = dataclasses.replace(config.target, initial_target_hint=config.initial_target_hint)
        self.detector = make_detector(config, self.seed)
        self._threads = SingleThread(config.limit_threads and config.method != "segments")
        self.tracker = MultiTargetTracker(self._tracker_cfg)
        self.chooser = TargetChooser(self._target_cfg)

    def reset(self, initial_target_hint=None) -> None:
        """Forget all state; ``initial_target_hint`` (world xy) replaces the configured one."""
        hint = initial_target_hint if initial_target_hint is not None else self.config.initial_target_hint
        self.detector = make_detector(self.config, self.seed)
        self.tracker.reset()
        self.chooser.reset(hint)

    def step(self, scans: Sequence[Scan], robot: RobotState, people: Optional[PeopleDetections],
             t_s: float) -> PerceptionOutput:
        cfg = self.config
        t = float(t_s) if t_s is not None and np.isfinite(t_s) else float("nan")
        pose = robot.pose if robot is not None else np.full(3, np.nan)
        shrink = cfg.robot_radius_m + cfg.safety_margin_m if cfg.method == "gmm_approach1" else 0.0
        sp = scans_to_points(scans, pose, cfg.max_view_rad_m, cfg.analysis_rad_m, shrink_m=shrink)
        status = sp.status
        det = None
        if len(sp):
            try:
                with self._threads():
                    det = self.detector.detect(sp, t, people)
            except (ValueError, FloatingPointError, np.linalg.LinAlgError, IndexError) as exc:
                _LOG.warning("perception: detector %s failed: %s", cfg.method, exc)
                status = "detector_error"
        if det is None:
            det = Detections.empty()
        rp = pose[:2] if np.isfinite(pose).all() else None
        tracks = self.tracker.step(det, t, rp, cfg.analysis_rad_m)
        target, tstatus = self.chooser.step(tracks, people, t)
        show = tracks.output_mask(self._tracker_cfg.output_max_misses)
        is_target = show & (tracks.track_id == target.track_id) & (target.track_id >= 0)
        raw = tracks.to_obstacles(show & ~is_target if cfg.exclude_target else show)
        walls = getattr(self.detector, "walls", None) if len(sp) else None
        if walls is not None and len(walls):  # static, untracked (emit_walls)
            raw = Obstacles.concatenate([raw, Obstacles(center=walls.center, axes_m=walls.axes_m,
                                                        angle_rad=walls.angle_rad)])
        enlarged = enlarge_obstacles(raw, cfg.enlargement, cfg.robot_radius_m, cfg.safety_margin_m)
        if status == "ok":
            status = {"ok": "ok", "coasting": "target_occluded", "target_lost": "target_lost",
                      "searching": "no_target"}[tstatus]
        return PerceptionOutput(obstacles=enlarged, target=target, raw_obstacles=raw,
                                points_world=sp.points, n_detections=len(det),
                                status=status, detections=det, track_set=tracks, track_mask=show)
