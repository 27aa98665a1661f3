"""The perception stage: scans + robot state + people detections → tracked, enlarged Obstacles and the Target (thesis ch. 7, §8.2)."""

from __future__ import annotations

import dataclasses
import functools
import logging
from dataclasses import dataclass, field
from typing import Optional, Sequence, Tuple

import numpy as np

from pipeline.perception.common import Detections, SingleThread
from pipeline.perception.dbscan import DBSCANConfig
from pipeline.perception.detectors import DETECTORS, make_detector
from pipeline.perception.enlargement import ENLARGEMENTS, enlarge_obstacles
from pipeline.perception.gmm import GMMApproachConfig, GMMConfig
from pipeline.perception.kmeans import KMeansConfig
from pipeline.perception.lof import LOFConfig
from pipeline.perception.scan_points import scans_to_points
from pipeline.perception.segmentation import SegmentationConfig
from pipeline.perception.target_choice import TargetChoiceConfig, TargetChooser
from pipeline.perception.tracking import MultiTargetTracker, TrackerConfig, TrackSet
from pipeline.perception.velocity import VELOCITY_FILTERS
from pipeline.types import WORLD_RANGE, Obstacles, PeopleDetections, RobotState, Scan, Target

__all__ = [
    "METHODS",
    "PerceptionConfig",
    "PerceptionOutput",
    "Perception",
    "make_detector",
]  # make_detector: re-exported

_LOG = logging.getLogger(__name__)

#: Detection methods: the names of the detector registry (``pipeline.perception.detectors``).
METHODS = tuple(DETECTORS)


@dataclass(frozen=True)
class PerceptionConfig:
    """Perception configuration; defaults are the thesis values where the thesis has one.

    ``robot_radius_m`` 0.3 and ``safety_margin_m`` 0.2 are the thesis ch. 8 values used in the
    enlargement (``enlargement`` "linear" Eq 8.4, "sqrt" Eq 8.11, "none").  ``max_view_rad_m`` /
    ``analysis_rad_m`` are the thesis' max_view_rad / analysis_rad (§7.2.3).  ``velocity_filter``
    and ``initial_target_hint`` are set here only: ``tracker`` and ``target`` get them on
    construction.  ``robot_radius_m`` and ``safety_margin_m`` are the one definition of r_robot
    and ε_safe: a stack hands them to the planner too (``StackConfig``).
    ``limit_threads`` runs the sklearn-based detectors with one BLAS/OpenMP thread (see
    :class:`~pipeline.perception.common.SingleThread`); our "segments" detector needs none.
    """

    method: str = field(
        default="segments",
        metadata={
            "doc": "obstacle detector: segments (ours), dbscan, kmeans (§7.3), gmm (§7.2.3), gmm_lof, gmm_approach1, gmm_approach2 (§7.2.1-7.2.2)",
            "choices": METHODS,
        },
    )
    velocity_filter: str = field(
        default="kalman",
        metadata={
            "doc": "track velocity estimate: kalman (ours), linear_weight (thesis, over tracker.t_filter frames) or finite_difference (Eq. 7.38)",
            "choices": VELOCITY_FILTERS,
        },
    )
    enlargement: str = field(
        default="linear",
        metadata={
            "doc": "obstacle enlargement: linear (Eq. 8.4: r + r_robot + ε_safe), sqrt (Eq. 8.11: √r + r_robot + ε_safe) or none",
            "choices": ENLARGEMENTS,
        },
    )
    robot_radius_m: float = field(
        default=0.3,
        metadata={
            "doc": "r_robot added to every obstacle (Eq. 8.4/8.11, Eq. 8.1 for the target) and the shrink of Eq. 7.30 (m, ch. 8: 0.3)",
            "range": "[0, 5]",
        },
    )
    safety_margin_m: float = field(
        default=0.2,
        metadata={
            "doc": "ε_safe added to every obstacle with r_robot (Eq. 8.4/8.11, Eq. 8.1 for the target) (m, ch. 8: 0.2)",
            "range": "[0, 5]",
        },
    )
    max_view_rad_m: float = field(
        default=6.0,
        metadata={
            "doc": "scan points further than this from the robot are dropped (max_view_rad, §7.2.3) (m)",
            "range": "(0, 100]",
        },
    )
    analysis_rad_m: float = field(
        default=3.0,
        metadata={
            "doc": "only points within this of the robot are clustered and tracked (analysis_rad, §7.2.3) (m)",
            "range": "(0, 100]",
        },
    )
    initial_target_hint: Optional[Tuple[float, float]] = field(
        default=None,
        metadata={
            "doc": "world x, y near which the target is first looked for (none: Alg. 13 on the people detections) (m)",
            "range": WORLD_RANGE,
        },
    )
    exclude_target: bool = field(
        default=True,
        metadata={"doc": "the target's track is removed from the obstacles handed to the planner"},
    )
    limit_threads: bool = field(
        default=True,
        metadata={
            "used_when": (
                "method",
                ("dbscan", "kmeans", "gmm", "gmm_lof", "gmm_approach1", "gmm_approach2"),
            ),
            "doc": "run the sklearn-based detectors with one BLAS/OpenMP thread",
        },
    )
    segmentation: SegmentationConfig = field(
        default=SegmentationConfig(), metadata={"used_when": ("method", ("segments", "dbscan"))}
    )
    dbscan: DBSCANConfig = field(
        default=DBSCANConfig(), metadata={"used_when": ("method", ("dbscan",))}
    )
    kmeans: KMeansConfig = field(
        default=KMeansConfig(), metadata={"used_when": ("method", ("kmeans",))}
    )
    gmm: GMMConfig = field(
        default=GMMConfig(), metadata={"used_when": ("method", ("gmm", "gmm_lof"))}
    )
    lof: LOFConfig = field(default=LOFConfig(), metadata={"used_when": ("method", ("gmm_lof",))})
    gmm_approach: GMMApproachConfig = field(
        default=GMMApproachConfig(),
        metadata={"used_when": ("method", ("gmm_approach1", "gmm_approach2"))},
    )
    tracker: TrackerConfig = TrackerConfig()
    target: TargetChoiceConfig = TargetChoiceConfig()

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.velocity_filter not in VELOCITY_FILTERS:
            raise ValueError(
                f"velocity_filter must be one of {VELOCITY_FILTERS}, got {self.velocity_filter!r}"
            )
        if self.enlargement not in ENLARGEMENTS:
            raise ValueError(f"enlargement must be one of {ENLARGEMENTS}, got {self.enlargement!r}")
        # One key per setting: the tracker's velocity filter and the target chooser's hint are
        # this config's, so the tree holds the values the stages use.
        object.__setattr__(
            self,
            "tracker",
            dataclasses.replace(self.tracker, velocity_filter=self.velocity_filter),
        )
        object.__setattr__(
            self,
            "target",
            dataclasses.replace(self.target, initial_target_hint=self.initial_target_hint),
        )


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


class Perception:
    """Perception stage with explicit state (detector warm starts, tracks, target choice)."""

    def __init__(self, config: PerceptionConfig = PerceptionConfig(), seed: int = 0):
        self.config = config
        self.seed = int(seed)
        self._tracker_cfg = config.tracker
        self._target_cfg = config.target
        self._spec = DETECTORS[config.method]
        self.detector = make_detector(config, self.seed)
        self._threads = SingleThread(config.limit_threads and self._spec.threaded)
        self.tracker = MultiTargetTracker(self._tracker_cfg)
        self.chooser = TargetChooser(self._target_cfg)

    def reset(self, initial_target_hint=None) -> None:
        """Forget all state; ``initial_target_hint`` (world xy) replaces the configured one."""
        hint = (
            initial_target_hint
            if initial_target_hint is not None
            else self.config.initial_target_hint
        )
        self.detector = make_detector(self.config, self.seed)
        self.tracker.reset()
        self.chooser.reset(hint)

    def step(
        self,
        scans: Sequence[Scan],
        robot: RobotState,
        people: Optional[PeopleDetections],
        t_s: float,
    ) -> PerceptionOutput:
        cfg = self.config
        t = float(t_s) if t_s is not None and np.isfinite(t_s) else float("nan")
        pose = robot.pose if robot is not None else np.full(3, np.nan)
        shrink = self._spec.shrink_m(cfg)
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
        walls = self.detector.walls if len(sp) else None
        if walls is not None and len(walls):  # static, untracked (emit_walls)
            raw = Obstacles.concatenate(
                [
                    raw,
                    Obstacles(center=walls.center, axes_m=walls.axes_m, angle_rad=walls.angle_rad),
                ]
            )
        enlarged = enlarge_obstacles(raw, cfg.enlargement, cfg.robot_radius_m, cfg.safety_margin_m)
        if status == "ok":
            status = {
                "ok": "ok",
                "coasting": "target_occluded",
                "target_lost": "target_lost",
                "searching": "no_target",
            }[tstatus]
        return PerceptionOutput(
            obstacles=enlarged,
            target=target,
            raw_obstacles=raw,
            points_world=sp.points,
            n_detections=len(det),
            status=status,
            detections=det,
            track_set=tracks,
            track_mask=show,
        )
