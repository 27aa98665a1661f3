"""Simulated people detector: the robot's existing RGB/LIDAR people detector (thesis §3.1, §7).

The thesis: "this algorithm can work only at 10 Hz and it often produces false positives".  Model,
per detection cycle (every 1 / ``rate_hz`` s of simulated time):

- every present (non-NaN), visible (``visible_mask``, e.g. line of sight from the world's ray
  casts) pedestrian within [``min_range_m``, ``max_range_m``] of the robot and inside the field of
  view is reported with probability 1 − ``miss_rate`` (independent Bernoulli misses);
- its reported position is the true one plus isotropic Gaussian noise (σ = ``position_noise_m``);
- a Poisson(``false_positive_rate``) number of false positives is added, uniform in area over the
  sensor annulus (and field of view) around the robot;
- detections are shuffled (their order tells nothing), confidences are ``true_confidence`` /
  ``false_positive_confidence`` (both 1.0 by default: the detector does not know which are false).

Between cycles ``step`` repeats the last list with ``fresh=False`` and the cycle's ``t_s``.
Cycles fall on the grid k / rate_hz (no drift with any caller period); the first call always
produces a cycle.  ``last_truth`` holds, for the last cycle's detections, the pedestrian row each
came from (−1 for a false positive), for evaluation only — the pipeline never sees it.

The thesis gives no noise figures; the defaults (σ 0.05 m, 10 % misses, 0.3 false positives per
cycle) are our assumptions for a camera+LIDAR detector and are meant to be swept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from pipeline.types import PeopleDetections

__all__ = ["PeopleDetectorConfig", "SimulatedPeopleDetector"]


@dataclass(frozen=True)
class PeopleDetectorConfig:
    """Simulated detector parameters (see the module docstring for the model and sources)."""

    rate_hz: float = field(
        default=10.0,
        metadata={
            "doc": "detection cycles per second of simulated time (thesis: 10 Hz)",
            "range": "(0, 1000]",
        },
    )
    max_range_m: float = field(
        default=6.0,
        metadata={
            "doc": "people further than this from the robot are not reported (m)",
            "range": "(0, 100]",
        },
    )
    min_range_m: float = field(
        default=0.0,
        metadata={
            "doc": "people nearer than this to the robot are not reported (m)",
            "range": "[0, 100]",
        },
    )
    fov_rad: float = field(
        default=2.0 * math.pi,
        metadata={
            "doc": "field of view centred on the robot's heading (rad; 2π: all around)",
            "range": "(0, 6.283185307179587]",
        },
    )
    position_noise_m: float = field(
        default=0.05,
        metadata={
            "doc": "standard deviation of the isotropic Gaussian noise on a reported position (m)",
            "range": "[0, 10]",
        },
    )
    miss_rate: float = field(
        default=0.1,
        metadata={
            "doc": "probability that a visible person is not reported in a cycle",
            "range": "[0, 1]",
        },
    )
    false_positive_rate: float = field(
        default=0.3,
        metadata={
            "doc": "mean number of false detections per cycle (Poisson), uniform over the sensor's area",
            "range": "[0, 100]",
        },
    )
    true_confidence: float = field(
        default=1.0,
        metadata={"doc": "confidence reported with a true detection", "range": "[0, 1]"},
    )
    false_positive_confidence: float = field(
        default=1.0,
        metadata={"doc": "confidence reported with a false detection", "range": "[0, 1]"},
    )

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ValueError(f"PeopleDetectorConfig.rate_hz must be > 0, got {self.rate_hz}")
        if not 0.0 <= self.min_range_m < self.max_range_m:
            raise ValueError("PeopleDetectorConfig: need 0 <= min_range_m < max_range_m")
        if not 0.0 <= self.miss_rate <= 1.0:
            raise ValueError(
                f"PeopleDetectorConfig.miss_rate must be in [0, 1], got {self.miss_rate}"
            )
        if not self.false_positive_rate >= 0.0:
            raise ValueError("PeopleDetectorConfig.false_positive_rate must be >= 0")
        if not self.position_noise_m >= 0.0:
            raise ValueError("PeopleDetectorConfig.position_noise_m must be >= 0")
        if not 0.0 < self.fov_rad <= 2.0 * math.pi:
            raise ValueError("PeopleDetectorConfig.fov_rad must be in (0, 2π]")


class SimulatedPeopleDetector:
    """10 Hz people detector with noise, misses and false positives (seeded Generator)."""

    def __init__(self, config: PeopleDetectorConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self.reset()

    def reset(self, rng: Optional[np.random.Generator] = None) -> None:
        if rng is not None:
            self._rng = rng
        self._last: Optional[PeopleDetections] = None
        self._last_tick: Optional[int] = None
        self.last_truth = np.zeros(0, dtype=np.int64)
        self.n_cycles = 0

    def step(
        self,
        t_s: float,
        robot_pose: np.ndarray,
        positions: np.ndarray,
        visible_mask: Optional[np.ndarray] = None,
    ) -> PeopleDetections:
        """Detections at ``t_s`` (``fresh`` only on a new 10 Hz cycle)."""
        tick = int(math.floor(float(t_s) * self.config.rate_hz + 1e-9))
        if self._last is not None and self._last_tick is not None and tick <= self._last_tick:
            last = self._last
            return PeopleDetections(
                t_s=last.t_s, positions=last.positions, confidence=last.confidence, fresh=False
            )
        self._last_tick = tick
        self._last = self._detect(float(t_s), robot_pose, positions, visible_mask)
        self.n_cycles += 1
        return self._last

    def _in_fov(self, rel: np.ndarray, yaw: float) -> np.ndarray:
        if self.config.fov_rad >= 2.0 * math.pi:
            return np.ones(rel.shape[0], dtype=bool)
        bearing = np.arctan2(rel[:, 1], rel[:, 0]) - yaw
        bearing = (bearing + np.pi) % (2.0 * np.pi) - np.pi
        return np.abs(bearing) <= 0.5 * self.config.fov_rad

    def _detect(self, t_s, robot_pose, positions, visible_mask) -> PeopleDetections:
        cfg = self.config
        rng = self._rng
        pose = np.asarray(robot_pose, dtype=float).reshape(3)
        pos = np.asarray(positions, dtype=float).reshape(-1, 2)
        p = pos.shape[0]
        ok = np.all(np.isfinite(pos), axis=1)
        if visible_mask is not None:
            ok &= np.asarray(visible_mask, dtype=bool).reshape(p)
        rel = np.where(ok[:, None], pos - pose[:2], 0.0)
        rng_m = np.linalg.norm(rel, axis=1)
        ok &= (rng_m <= cfg.max_range_m) & (rng_m >= cfg.min_range_m) & self._in_fov(rel, pose[2])
        # Always draw the same number of variates, so one pedestrian's visibility does not shift
        # the random stream of the others.
        hit = rng.random(p) >= cfg.miss_rate
        noise = rng.normal(0.0, cfg.position_noise_m, (p, 2)) if p else np.zeros((0, 2))
        det = ok & hit
        true_xy = pos[det] + noise[det]
        truth = np.flatnonzero(det)

        n_fp = int(rng.poisson(cfg.false_positive_rate))
        # Uniform in area over the annulus (and field-of-view sector).
        r2 = rng.uniform(cfg.min_range_m**2, cfg.max_range_m**2, n_fp)
        half = 0.5 * min(cfg.fov_rad, 2.0 * math.pi)
        ang = pose[2] + rng.uniform(-half, half, n_fp)
        fp_xy = pose[:2] + np.sqrt(r2)[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])

        xy = np.vstack([true_xy, fp_xy])
        conf = np.concatenate(
            [
                np.full(truth.shape[0], cfg.true_confidence),
                np.full(n_fp, cfg.false_positive_confidence),
            ]
        )
        ids = np.concatenate([truth, np.full(n_fp, -1, dtype=np.int64)])
        order = rng.permutation(xy.shape[0])
        self.last_truth = ids[order]
        return PeopleDetections(t_s=t_s, positions=xy[order], confidence=conf[order], fresh=True)
