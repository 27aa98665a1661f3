"""High-level DS planner (thesis ch. 5): modulated dynamical systems.

Public API::

    PlannerConfig, ModulationConfig          # frozen configs, thesis defaults
    DSPlanner(config).step(robot, obstacles, target, goal_xy, t_s) -> PlannerOutput
    DSPlanner.field(points, obstacles, attractor, attractor_velocity) -> (M, 2)
    modulated_velocity / modulated_field / linear_ds      (pipeline.planning.modulation)
    cluster_reference_points(centers, axes, angles)       (pipeline.planning.reference_points)
    reference_compat.velocity(x, f, ellipses, gamma, tail_effect)

Figures (matplotlib, imported lazily): ``experiments.tooling.planning_figures.plot_thesis_figures``.
"""

from pipeline.planning.attractor import LocalAttractor, side_attractor
from pipeline.planning.config import ModulationConfig, PlannerConfig
from pipeline.planning.modulation import (
    ModulationResult,
    linear_ds,
    modulated_field,
    modulated_velocity,
    saturate,
)
from pipeline.planning.planner import DSPlanner
from pipeline.planning.reference_points import cluster_reference_points, pairwise_overlap

__all__ = [
    "DSPlanner",
    "PlannerConfig",
    "ModulationConfig",
    "ModulationResult",
    "linear_ds",
    "modulated_field",
    "modulated_velocity",
    "saturate",
    "cluster_reference_points",
    "pairwise_overlap",
    "LocalAttractor",
    "side_attractor",
]
