"""Wires the simulator and the pipeline: the seeded world, the policy (stack), the people detector
and the ground-truth view handed to the stack for ablations and to the evaluator for scoring.

The pipeline never reads ground truth by itself: ``GroundTruthView`` is built here, in
experiments/, and passed explicitly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numpy as np

from experiments.config import ScenarioConfig
from pipeline.types import Obstacles, RobotState, Target
from sim.config import ObstacleSpec
from sim.people_detector import SimulatedPeopleDetector
from sim.world import PedestrianTruth, World

__all__ = ["GroundTruthView", "build_detector", "build_policy", "build_world", "reference_heading"]


@dataclass(frozen=True)
class GroundTruthView:
    """Ground truth at one control step (only experiments/ builds it)."""

    peds: PedestrianTruth
    robot: RobotState
    obstacles: Sequence[ObstacleSpec] = ()

    def pedestrian_obstacles(self, exclude_target: bool = True) -> Obstacles:
        p = self.peds
        mask = p.active.copy()
        if exclude_target and p.target_index >= 0:
            mask[p.target_index] = False
        idx = np.nonzero(mask)[0]
        return Obstacles.circles(p.positions[idx], p.radii[idx], velocity=p.velocities[idx],
                                 track_id=idx)

    def static_obstacles(self) -> Obstacles:
        """Static circles and ellipses as Obstacles (boxes/walls approximated by ellipses)."""
        rows = []
        for ob in self.obstacles:
            if ob.shape == "circle":
                rows.append((*ob.center, ob.radius_m, ob.radius_m, 0.0))
            elif ob.shape == "ellipse":
                rows.append((*ob.center, *ob.semi_axes, ob.angle_rad))
            elif ob.shape == "box":
                rows.append((*ob.center, *(np.asarray(ob.half_extents) * np.sqrt(2)), ob.angle_rad))
            else:
                p0, p1 = np.asarray(ob.start), np.asarray(ob.end)
                mid = 0.5 * (p0 + p1)
                half = 0.5 * float(np.linalg.norm(p1 - p0))
                yaw = float(np.arctan2(*(p1 - p0)[::-1]))
                rows.append((*mid, half * 1.1, ob.thickness_m, yaw))
        if not rows:
            return Obstacles.empty()
        a = np.asarray(rows, float)
        return Obstacles(center=a[:, :2], axes_m=a[:, 2:4], angle_rad=a[:, 4],
                         track_id=-(np.arange(len(a)) + 2))

    def target(self) -> Optional[Target]:
        p = self.peds
        i = p.target_index
        if i < 0 or not p.active[i]:
            return None
        return Target(position=p.positions[i], velocity=p.velocities[i], track_id=int(i),
                      confidence=1.0, visible=True, radius_m=float(p.radii[i]), t_s=p.t_s)


def build_world(scenario: ScenarioConfig, seed: int) -> World:
    """The scenario's world for ``seed`` (the episode's, and its counterfactual crowd's)."""
    return World(scenario.world_spec(), np.random.default_rng(seed))


def build_detector(scenario: ScenarioConfig, rng: np.random.Generator) -> Any:
    """The simulated people detector of the scenario (thesis §3.1: 10 Hz, noisy)."""
    return SimulatedPeopleDetector(scenario.sim.people_detector, rng)


def build_policy(scenario: ScenarioConfig, seed: int) -> Any:
    """The pipeline stack configured by the scenario's ``[pipeline]`` table (its limits, period
    and deadline derived from the robot and the simulator: ``experiments.config.derive_pipeline``)."""
    from pipeline.stack import Stack

    cfg = scenario.pipeline
    goal = np.asarray(scenario.goal.position, float) if scenario.goal else None
    return StackPolicy(Stack(cfg, seed=seed, goal_xy=goal))


class StackPolicy:
    """The pipeline stack as an episode policy (``experiments.episode.Policy``): the stack's
    command and its step info as a dict (for logging and metrics)."""

    def __init__(self, stack: Any) -> None:
        self.stack = stack

    def reset(self) -> None:
        self.stack.reset()

    def describe(self) -> dict:
        return self.stack.describe()

    def make_evaluator(self) -> Optional["PerceptionScorer"]:
        if self.stack.config.perception_source != "lidar":
            return None
        return PerceptionScorer(self.stack.config.perception.analysis_rad_m)

    def step(self, obs: Any, with_field: bool = False):
        cmd, info = self.stack.step(obs.scans, obs.estimate, obs.people, obs.t_s,
                                    ground_truth=obs.ground_truth, with_field=with_field)
        out = info.as_dict()
        out["attractor"] = info.plan.attractor  # the following point the DS converges to
        out["heading_reference"] = reference_heading(self.stack.config.control, obs.estimate.pose,
                                                     info.plan)
        return cmd, out


def reference_heading(control: Any, pose: np.ndarray, plan: Any) -> float:
    """The desired heading the low-level controller is given at this step (for the figures and
    the regression tests): the velocity nMPC's heading method (Eq. 6.49 velocity, Eq. 6.50 target,
    Eq. 6.51-6.53 sigmoid), the DS direction (Eq. 6.32) for the other controllers; NaN without a
    finite pose or plan."""
    from pipeline.control.references import heading_reference

    if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(plan.xi_dot))):
        return float("nan")
    c = control.nmpc_velocity
    method = c.heading if control.controller == "nmpc_velocity" else "velocity"
    return heading_reference(method, pose, plan.xi_dot, plan.attractor_velocity, plan.attractor,
                             c.sigmoid_s, c.sigmoid_n, c.reverse_flip, c.min_speed_for_heading_mps)


class PerceptionScorer:
    """Scores the stack's tracks against ground truth every control step.

    A pedestrian counts as *visible* when a LIDAR return lies within its radius + 0.15 m of its
    centre (occluded people are not expected to be detected); precision and recall are computed
    within ``analysis_rad_m`` of the robot (``pipeline.perception.evaluation``).
    """

    def __init__(self, analysis_rad_m: float) -> None:
        from pipeline.perception import DetectionEvaluator

        self.ev = DetectionEvaluator(match_radius_m=0.5, analysis_rad_m=analysis_rad_m)

    def __call__(self, info: dict, gt: GroundTruthView) -> None:
        p = gt.peds
        pts = info.get("scan_points")
        vis = np.zeros(len(p.radii), bool)
        if pts is not None and len(pts) and len(p.radii):
            act = p.active
            if act.any():
                c = p.positions[act]
                q = np.asarray(pts, dtype=float)
                # Nearest return per person: sqrt of the smallest squared distance (sqrt is
                # monotonic, so this equals the smallest norm bit for bit) without an (A, M, 2) array.
                dx = q[None, :, 0] - c[:, 0, None]
                dy = q[None, :, 1] - c[:, 1, None]
                dx *= dx
                dy *= dy
                dx += dy
                d = np.sqrt(dx.min(axis=1))
                vis[act] = d <= p.radii[act] + 0.15
        self.ev.update(gt.robot.pose, info.get("tracks"), p.positions, np.arange(len(p.radii)),
                       vis, info.get("target"), p.target_index if p.target_index >= 0 else None,
                       gt_velocities=p.velocities)

    def summary(self) -> dict:
        return self.ev.summary()
