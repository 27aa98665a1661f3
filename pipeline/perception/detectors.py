"""Detector extension point: the ``Detector`` protocol and the ``{name: DetectorSpec}`` registry.

A detector turns the cropped world-frame scan points of one step into ``Detections`` (round
obstacles: centres, axes, angles).  It may keep state across steps (K-means label persistence,
GMM warm starts); ``reset()`` forgets it.  ``walls`` holds the static, untracked segments of the
last ``detect`` (walls, furniture; empty for detectors that emit none).

To add one: write a class satisfying :class:`Detector`, add its configuration dataclass as a
field of ``PerceptionConfig`` (``pipeline/perception/stage.py``) and an entry to
:data:`DETECTORS`; ``[pipeline.perception] method = "<name>"`` selects it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Dict, Optional, Protocol

from pipeline.perception.common import Detections
from pipeline.perception.dbscan import DBSCANConfig, detect_dbscan
from pipeline.perception.gmm import GMMApproachConfig, GMMConfig, GMMDetector, detect_gmm_approach
from pipeline.perception.kmeans import KMeansConfig, KMeansDetector
from pipeline.perception.scan_points import ScanPoints
from pipeline.perception.segmentation import SegmentationConfig, detect_segments
from pipeline.types import PeopleDetections

if TYPE_CHECKING:  # the stage's config holds every detector's config
    from pipeline.perception.stage import PerceptionConfig

__all__ = ["Detector", "DetectorSpec", "DETECTORS", "make_detector"]


class Detector(Protocol):
    """Scan points of one step → detections (see the module docstring)."""

    walls: Detections

    def reset(self) -> None: ...

    def detect(
        self, sp: ScanPoints, t_s: float, people: Optional[PeopleDetections]
    ) -> Detections: ...


def _no_shrink(config: PerceptionConfig) -> float:
    return 0.0


@dataclass(frozen=True)
class DetectorSpec:
    """One registered detector: its own configuration class (a ``PerceptionConfig`` field), its
    factory ``(PerceptionConfig, seed) → Detector``, how far the scan points are pulled towards
    their sensor before detection (``shrink_m``, Eq. 7.30 point shrinking) and whether it runs
    sklearn/BLAS code worth pinning to one thread (``threaded``)."""

    config: type
    factory: Callable[[PerceptionConfig, int], Detector]
    shrink_m: Callable[[PerceptionConfig], float] = _no_shrink
    threaded: bool = True


class _SegmentsDetector:
    """Ours: adjacent-beam segmentation + radius-prior circle fit (``segmentation.py``)."""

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
    """DBSCAN clusters + the segments detector's circle fit (``dbscan.py``)."""

    def __init__(self, cfg: DBSCANConfig, seg: SegmentationConfig):
        self.cfg, self.seg = cfg, seg
        self.walls = Detections.empty()

    def reset(self) -> None:
        pass

    def detect(self, sp: ScanPoints, t_s: float, people) -> Detections:
        return detect_dbscan(sp.points, sp.viewpoints, self.cfg, self.seg)


class _GMMApproachDetector:
    """Thesis §7.2.1 / §7.2.2 (GMM approaches 1 and 2): the people detections as known centroids."""

    def __init__(self, cfg: GMMApproachConfig, approach: int, seed: int):
        self.cfg, self.approach, self.seed = cfg, approach, seed
        self.walls = Detections.empty()

    def reset(self) -> None:
        pass

    def detect(self, sp: ScanPoints, t_s: float, people) -> Detections:
        if people is None or len(people) == 0:
            return Detections.empty()
        return detect_gmm_approach(sp.points, people.positions, self.approach, self.cfg, self.seed)


def _enlargement_shrink(config: PerceptionConfig) -> float:
    return config.robot_radius_m + config.safety_margin_m  # Eq. 7.30: r_robot + ε_safe


#: Detection methods by name.  "segments" (default, ours); "dbscan"; "kmeans": thesis §7.3
#: (K = 10, Alg. 11 fusion of clusters, spherical r = max distance); "gmm": thesis §7.2.3 GMM(15)
#: + Alg. 9 fusion of components; "gmm_lof": LOF outlier removal then GMM (the thesis' Python
#: path); "gmm_approach1" / "gmm_approach2": §7.2.1 / §7.2.2.
DETECTORS: Dict[str, DetectorSpec] = {
    "segments": DetectorSpec(
        SegmentationConfig, lambda c, seed: _SegmentsDetector(c.segmentation), threaded=False
    ),
    "dbscan": DetectorSpec(DBSCANConfig, lambda c, seed: _DBSCANDetector(c.dbscan, c.segmentation)),
    "kmeans": DetectorSpec(KMeansConfig, lambda c, seed: KMeansDetector(c.kmeans, seed)),
    "gmm": DetectorSpec(GMMConfig, lambda c, seed: GMMDetector(c.gmm, seed, lof=None)),
    "gmm_lof": DetectorSpec(GMMConfig, lambda c, seed: GMMDetector(c.gmm, seed, lof=c.lof)),
    "gmm_approach1": DetectorSpec(
        GMMApproachConfig,
        lambda c, seed: _GMMApproachDetector(c.gmm_approach, 1, seed),
        shrink_m=_enlargement_shrink,
    ),
    "gmm_approach2": DetectorSpec(
        GMMApproachConfig, lambda c, seed: _GMMApproachDetector(c.gmm_approach, 2, seed)
    ),
}


def make_detector(config: PerceptionConfig, seed: int = 0) -> Detector:
    """The stateful detector of ``config.method`` (validated against :data:`DETECTORS`)."""
    return DETECTORS[config.method].factory(config, seed)
