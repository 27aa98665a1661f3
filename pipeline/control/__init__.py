"""Low-level control (thesis ch. 6): from desired velocity to unicycle commands.

Public API: :class:`ControlConfig` (+ sub-configs), :class:`Controller`, :func:`make_controller`.
Plots live in :mod:`pipeline.control.figures` (imports matplotlib lazily); benchmark cases in
:mod:`pipeline.control.bench_cases`.
"""

from pipeline.control.config import (
    GAIN_SETS,
    BoundedMpcConfig,
    ControlConfig,
    FaultInjection,
    FlatnessConfig,
    NmpcPositionConfig,
    NmpcVelocityConfig,
    StabilizedFeedbackConfig,
    VelocityGains,
)
from pipeline.control.factory import Controller, make_controller
from pipeline.control.stabilized_feedback import grid_search

__all__ = [
    "ControlConfig",
    "NmpcVelocityConfig",
    "NmpcPositionConfig",
    "BoundedMpcConfig",
    "StabilizedFeedbackConfig",
    "FlatnessConfig",
    "FaultInjection",
    "VelocityGains",
    "GAIN_SETS",
    "Controller",
    "make_controller",
    "grid_search",
]
