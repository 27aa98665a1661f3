"""Reactive and replayed crowds: social force, ORCA, ETH/UCY replay.

``build_crowd(spec, first_index, rng, data_dir)`` turns a scenario's ``[crowd]`` table
(``CrowdSpec``) into one vectorised ``MotionModel`` plus the body radii; the world calls it.
Everything here is numpy (no MuJoCo); the reactive models' per-step work runs in the numba
kernels of :mod:`sim.crowd.kernels` unless ``QOLO_KERNELS=numpy`` (the reference path).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Optional, Tuple

import numpy as np

from sim.crowd.orca import OrcaConfig, OrcaMotion
from sim.crowd.replay import ReplayMotion, dataset_path
from sim.crowd.social_force import SocialForceConfig, SocialForceMotion
from sim.crowd.spawn import (
    CROWD_LAYOUTS,
    CROWD_MODELS,
    CrowdSpec,
    corridor_walls,
    crowd_count,
    group_ids,
    spawn_crowd,
)
from sim.pedestrians import MotionModel

#: Crowd models that react to the robot (when ``robot_visible``); a replay does not.
REACTIVE_MODELS = ("social_force", "orca")

__all__ = [
    "CrowdSpec",
    "CROWD_MODELS",
    "CROWD_LAYOUTS",
    "REACTIVE_MODELS",
    "OrcaConfig",
    "OrcaMotion",
    "ReplayMotion",
    "SocialForceConfig",
    "SocialForceMotion",
    "build_crowd",
    "corridor_walls",
    "crowd_count",
    "group_ids",
    "spawn_crowd",
]


def build_crowd(
    spec: CrowdSpec,
    first_index: int,
    rng: np.random.Generator,
    data_dir: Optional[Path] = None,
    *,
    social_force: Optional[SocialForceConfig] = None,
    orca: Optional[OrcaConfig] = None,
) -> Tuple[MotionModel, np.ndarray]:
    """The crowd's motion model (pedestrian rows ``first_index …``) and its radii (P,).

    ``spec`` picks the model and the layout (spawned with ``rng``, which the model keeps for
    ``new_goal`` draws and RVO2's symmetry-breaking perturbation).  ``data_dir`` holds the replay
    files (``<spec.dataset>.txt``; default: the ETH/UCY files shipped in ``sim/crowd/data``).  ``social_force`` / ``orca`` override the model parameters;
    ``spec.preferred_speed_mps``, ``spec.on_goal`` and the ``spec.group_*`` parameters always
    win.  The robot's visibility is not part of the model: the world passes ``spec.robot_visible`` in every ``CrowdContext``.
    """
    if spec.model in ("social_force", "orca"):
        starts, goals = spawn_crowd(spec, rng)
        p = starts.shape[0]
        radii = np.full(p, spec.radius_m)
        indices = list(range(first_index, first_index + p))
        crowd: MotionModel
        if spec.model == "social_force":
            sf = replace(
                social_force or SocialForceConfig(),
                group_gaze_ps=spec.group_gaze_ps,
                group_attraction_mps2=spec.group_attraction_mps2,
                group_vision_half_angle_rad=math.radians(spec.group_vision_half_angle_deg),
                preferred_speed_mps=spec.preferred_speed_mps,
                on_goal=spec.on_goal,
            )
            groups = group_ids(spec) if spec.group_size > 1 else None
            crowd = SocialForceMotion(
                indices,
                starts,
                goals,
                sf,
                radii,
                groups=groups,
                goal_region=spec.goal_region(),
                rng=rng,
            )
        else:
            crowd = OrcaMotion(
                indices,
                starts,
                goals,
                replace(
                    orca or OrcaConfig(),
                    preferred_speed_mps=spec.preferred_speed_mps,
                    on_goal=spec.on_goal,
                ),
                radii,
                goal_region=spec.goal_region(),
                rng=rng,
            )
        return crowd, radii
    if spec.model == "replay":
        replay = ReplayMotion(
            None,
            dataset_path(spec.dataset, data_dir),
            dt_row_s=spec.dt_row_s,
            time_offset_s=spec.time_offset_s,
            crop=spec.crop,
            origin_shift=spec.origin_shift,
            replace_pedestrian=spec.replace_pedestrian,
            max_pedestrians=spec.max_pedestrians,
        )
        replay.indices = first_index + np.arange(replay.n_slots, dtype=np.int64)
        return replay, np.full(replay.n_slots, spec.radius_m)
    raise ValueError(f"crowd.model: {spec.model!r}; expected one of {CROWD_MODELS}")
