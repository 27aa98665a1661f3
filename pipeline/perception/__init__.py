"""Perception (thesis ch. 7): scans to obstacles and the target."""

from pipeline.perception.common import Detections
from pipeline.perception.detectors import DETECTORS, Detector, DetectorSpec
from pipeline.perception.evaluation import DetectionEvaluator
from pipeline.perception.stage import (
    METHODS,
    Perception,
    PerceptionConfig,
    PerceptionOutput,
    make_detector,
)

__all__ = [
    "DETECTORS",
    "Detector",
    "DetectorSpec",
    "METHODS",
    "Detections",
    "DetectionEvaluator",
    "Perception",
    "PerceptionConfig",
    "PerceptionOutput",
    "make_detector",
]
