"""Synthetic LIDAR scenes for the perception tests (analytic ray–circle intersection with occlusion).

The generator itself lives in ``experiments.tooling.synthetic_scans`` (the bench uses it too); this
module adds the small scene helpers the tests share.
"""

from __future__ import annotations

import numpy as np

from experiments.tooling.synthetic_scans import (  # noqa: F401  (re-exported for the tests)
    FRONT_MOUNT,
    REAR_MOUNT,
    SyntheticCrowd,
    ray_ranges,
    synth_people_detections,
    synth_scans,
)
from pipeline.types import PeopleDetections, RobotState

# Four people well inside analysis_rad (3 m), well apart.
FOUR_PEOPLE = np.array([[1.8, 0.2], [-1.0, 1.6], [0.3, -2.2], [-1.9, -1.1]])


def robot_at(pose, t_s=0.0) -> RobotState:
    return RobotState(t_s=t_s, pose=np.asarray(pose, float))


def scene(centers, pose=(0.0, 0.0, 0.0), radii=0.25, walls=None, n_beams=360, noise=0.01, seed=0, t_s=0.0):
    """Scans of a static scene and the robot state."""
    rng = np.random.default_rng(seed)
    scans = synth_scans(pose, centers, radii, walls, n_beams, t_s, noise, rng)
    return scans, robot_at(pose, t_s)


def nearest_errors(found: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """For each true centre, the distance to the nearest found centre (inf if none)."""
    found = np.asarray(found, float).reshape(-1, 2)
    truth = np.asarray(truth, float).reshape(-1, 2)
    if found.shape[0] == 0:
        return np.full(truth.shape[0], np.inf)
    d = np.hypot(found[:, None, 0] - truth[None, :, 0], found[:, None, 1] - truth[None, :, 1])
    return d.min(axis=0)


def people(positions, t_s=0.0, fresh=True) -> PeopleDetections:
    return PeopleDetections(t_s=t_s, positions=np.asarray(positions, float).reshape(-1, 2), fresh=fresh)
