"""Multi-target tracking: Hungarian association with gating, M-hit birth, T-miss death, stable IDs, velocity filters (thesis §7.3 Alg 12 generalised, Eq 7.38–7.41)."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from pipeline.perception.common import Detections
from pipeline.perception.velocity import (
    VELOCITY_FILTERS,
    KalmanConfig,
    finite_difference,
    kalman_init_cov,
    kalman_predict,
    kalman_update,
    linear_weight_velocity,
)
from pipeline.types import Obstacles

__all__ = ["TrackerConfig", "TrackSet", "MultiTargetTracker", "associate"]

_LOG = logging.getLogger(__name__)
_BIG = 1e6


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker parameters (ours; the thesis only reorders K-means labels, Alg 12).

    A detection is associated to a track when its distance to the predicted position is below
    ``gate_m`` (+ ``gate_growth_mps`` × time since the last hit, capped at ``max_gate_m``).
    A track is confirmed after ``confirm_hits`` hits; a tentative track dies after
    ``tentative_max_misses`` misses, a confirmed one after ``max_misses`` (20 = 1 s at 20 Hz).
    Confirmed tracks are output while their misses ≤ ``output_max_misses`` (coasting through
    short occlusions).  A confirmed track predicted outside the view (the analysis radius)
    lives up to ``out_of_view_max_misses`` (2 s).  ``velocity_filter`` is "kalman" (default), "linear_weight" (thesis,
    ``t_filter`` = T_filter = 15) or "finite_difference" (Eq 7.38).
    """

    gate_m: float = field(
        default=0.6,
        metadata={
            "doc": "a detection is associated to a track within this of its predicted position (m)",
            "range": "(0, 10]",
        },
    )
    gate_growth_mps: float = field(
        default=0.5,
        metadata={
            "doc": "the gate grows by this × the time since the track's last hit (m/s)",
            "range": "[0, 10]",
        },
    )
    max_gate_m: float = field(
        default=1.0, metadata={"doc": "the gate never exceeds this (m)", "range": "(0, 100]"}
    )
    confirm_hits: int = field(
        default=3,
        metadata={"doc": "hits after which a tentative track is confirmed", "range": "[1, 1000]"},
    )
    tentative_max_misses: int = field(
        default=1,
        metadata={
            "doc": "a tentative track is deleted after this many consecutive misses",
            "range": "[0, 10000]",
        },
    )
    max_misses: int = field(
        default=20,
        metadata={
            "doc": "a confirmed track is deleted after this many consecutive misses (20 = 1 s at 20 Hz)",
            "range": "[0, 100000]",
        },
    )
    output_max_misses: int = field(
        default=10,
        metadata={
            "doc": "confirmed tracks are output while their consecutive misses are at most this (coasting through occlusions)",
            "range": "[0, 100000]",
        },
    )
    out_of_view_max_misses: int = field(
        default=40,
        metadata={
            "doc": "max_misses for a confirmed track predicted outside the analysis radius (40 = 2 s at 20 Hz)",
            "range": "[0, 100000]",
        },
    )
    view_margin_m: float = field(
        default=0.1,
        metadata={
            "doc": "a track is out of view when predicted beyond the analysis radius minus this (m)",
            "range": "[0, 10]",
        },
    )
    velocity_filter: str = field(
        default="kalman",
        metadata={
            "derived": "pipeline.perception.velocity_filter",
            "doc": "velocity estimate (set by the perception config's velocity_filter)",
        },
    )
    t_filter: int = field(
        default=15,
        metadata={
            "used_when": ("velocity_filter", ("linear_weight",)),
            "doc": "frames of the velocity filter (T_filter of Eq. 7.40-7.41: 15)",
            "range": "[1, 1000]",
        },
    )
    kalman: KalmanConfig = field(
        default=KalmanConfig(), metadata={"used_when": ("velocity_filter", ("kalman",))}
    )
    shape_smoothing: float = field(
        default=0.3,
        metadata={
            "doc": "weight of the new detection in the exponential smoothing of a track's axes (1: no smoothing)",
            "range": "[0, 1]",
        },
    )
    max_speed_mps: float = field(
        default=3.0,
        metadata={"doc": "track velocities are capped at this (m/s)", "range": "(0, 100]"},
    )
    nominal_dt_s: float = field(
        default=0.05,
        metadata={
            "doc": "time step assumed when the time stamps give none (first frame, a jump over 2 s) (s)",
            "range": "(0, 10]",
        },
    )


@dataclass(frozen=True)
class TrackSet:
    """Snapshot of all live tracks (arrays over tracks; N = 0 valid)."""

    track_id: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    axes_m: np.ndarray
    angle_rad: np.ndarray
    hits: np.ndarray
    misses: np.ndarray
    confirmed: np.ndarray
    updated: np.ndarray  # matched a detection at this step

    def __len__(self) -> int:
        return int(self.track_id.shape[0])

    def output_mask(self, max_misses: int) -> np.ndarray:
        return self.confirmed & (self.misses <= max_misses)

    def to_obstacles(self, mask=None) -> Obstacles:
        sel = np.ones(len(self), bool) if mask is None else mask
        fields = dict(
            center=self.position[sel],
            velocity=self.velocity[sel],
            axes_m=self.axes_m[sel],
            angle_rad=self.angle_rad[sel],
            track_id=self.track_id[sel],
        )
        if isinstance(sel, np.ndarray) and sel.dtype.kind in "bi":
            return Obstacles._owned(**fields)  # advanced indexing gave fresh arrays: no copy
        return Obstacles(**fields)


def associate(pred: np.ndarray, det: np.ndarray, gate: np.ndarray):
    """Hungarian association of ``pred[N,2]`` to ``det[K,2]`` with per-track gates ``gate[N]``.

    Returns matched (track, detection) index arrays; pairs beyond the gate are not matched.
    """
    if pred.shape[0] == 0 or det.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    d = np.hypot(pred[:, None, 0] - det[None, :, 0], pred[:, None, 1] - det[None, :, 1])
    cost = np.where(d <= gate[:, None], d, _BIG)
    from scipy.optimize import linear_sum_assignment  # a second to import; not at load

    rows, cols = linear_sum_assignment(cost)
    ok = cost[rows, cols] < _BIG
    return rows[ok].astype(np.int64), cols[ok].astype(np.int64)


class MultiTargetTracker:
    """Tracks of detections over time; state is explicit in arrays (vectorised over tracks)."""

    def __init__(self, config: TrackerConfig = TrackerConfig()):
        if config.velocity_filter not in VELOCITY_FILTERS:
            raise ValueError(
                f"velocity_filter must be one of {VELOCITY_FILTERS}, got {config.velocity_filter!r}"
            )
        self.config = config
        self.reset()

    def reset(self) -> None:
        self._next_id = 0
        self._t_last: Optional[float] = None
        n = 0
        self.ids = np.zeros(n, np.int64)
        self.pos = np.zeros((n, 2))
        self.vel = np.zeros((n, 2))
        self.cov = np.zeros((n, 2, 2))
        self.axes = np.zeros((n, 2))
        self.angle = np.zeros(n)
        self.hits = np.zeros(n, np.int64)
        self.misses = np.zeros(n, np.int64)
        self.since_hit = np.zeros(n)
        self.last_z = np.zeros((n, 2))
        self.hist = np.zeros((n, self.config.t_filter + 1, 2))
        self.hist_n = np.zeros(n, np.int64)
        self.updated = np.zeros(n, bool)

    def _keep(self, m) -> None:
        for name in (
            "ids",
            "pos",
            "vel",
            "cov",
            "axes",
            "angle",
            "hits",
            "misses",
            "since_hit",
            "last_z",
            "hist",
            "hist_n",
            "updated",
        ):
            setattr(self, name, getattr(self, name)[m])

    def _dt(self, t_s: float) -> float:
        cfg = self.config
        if self._t_last is None or not np.isfinite(t_s):
            dt = cfg.nominal_dt_s
        else:
            dt = t_s - self._t_last
            if not np.isfinite(dt) or dt <= 0 or dt > 2.0:
                dt = cfg.nominal_dt_s
        if np.isfinite(t_s):
            self._t_last = t_s
        return float(dt)

    def step(
        self, det: Detections, t_s: float, view_center=None, view_radius_m: float = np.inf
    ) -> TrackSet:
        """Predict, associate ``det``, update, kill and give birth; returns the new snapshot.

        With ``view_center`` (robot xy) and ``view_radius_m`` (analysis radius), a confirmed
        track predicted outside the view is not expected to be seen: it survives up to
        ``out_of_view_max_misses`` (instead of ``max_misses``), so a person stepping out of
        the analysis radius and back keeps its id.
        """
        cfg = self.config
        dt = self._dt(t_s)
        kal = cfg.velocity_filter == "kalman"
        # Predict.
        if kal:
            pred, vel_p, cov_p = kalman_predict(self.pos, self.vel, self.cov, dt, cfg.kalman)
        else:
            pred, vel_p, cov_p = self.pos + self.vel * dt, self.vel, self.cov
        self.since_hit = self.since_hit + dt
        gate = np.minimum(cfg.gate_m + cfg.gate_growth_mps * (self.since_hit - dt), cfg.max_gate_m)
        # Associate: confirmed tracks first, then tentative ones with what is left.
        zc = det.center
        k = zc.shape[0]
        conf = self.hits >= cfg.confirm_hits
        free_det = np.ones(k, bool)
        n_conf = int(conf.sum())
        if n_conf == 0 or n_conf == conf.shape[0]:  # one group: a single assignment
            rows, cols = associate(pred, zc, gate)
            free_det[cols] = False
        else:
            rows_l, cols_l = [], []
            for group in (np.nonzero(conf)[0], np.nonzero(~conf)[0]):
                fd = np.nonzero(free_det)[0]
                r, c = associate(pred[group], zc[fd], gate[group])
                rows_l.append(group[r])
                cols_l.append(fd[c])
                free_det[fd[c]] = False
            rows, cols = np.concatenate(rows_l), np.concatenate(cols_l)
        # Update.
        n = self.ids.shape[0]
        self.pos, self.vel, self.cov = pred, vel_p if kal else vel_p.copy(), cov_p
        matched = np.zeros(n, bool)
        matched[rows] = True
        if rows.size:
            z = zc[cols]
            if kal:
                p, v, c = kalman_update(
                    self.pos[rows], self.vel[rows], self.cov[rows], z, cfg.kalman
                )
                self.pos[rows], self.vel[rows], self.cov[rows] = p, v, c
            else:
                fdv = finite_difference(z, self.last_z[rows], self.since_hit[rows])
                fresh = self.hits[rows] == 0  # no previous measurement: no velocity yet
                fdv[fresh] = 0.0
                if cfg.velocity_filter == "finite_difference":
                    v = fdv
                else:
                    h = self.hist[rows]
                    h = np.roll(h, -1, axis=1)
                    h[:, -1] = fdv
                    self.hist[rows] = h
                    self.hist_n[rows] = np.where(
                        fresh, 0, np.minimum(self.hist_n[rows] + 1, h.shape[1])
                    )
                    v = linear_weight_velocity(h, self.hist_n[rows])
                self.pos[rows] = z
                self.vel[rows] = v
            a = cfg.shape_smoothing
            self.axes[rows] = (1 - a) * self.axes[rows] + a * det.axes_m[cols]
            self.angle[rows] = det.angle_rad[cols]
            self.last_z[rows] = zc[cols]
            self.hits[rows] += 1
            self.misses[rows] = 0
            self.since_hit[rows] = 0.0
        self.misses[~matched] += 1
        self.updated = matched
        # Cap speeds (a wrong association must not throw an obstacle across the room).
        if n:
            sp2 = self.vel[:, 0] ** 2 + self.vel[:, 1] ** 2
            if sp2.max() > cfg.max_speed_mps**2:
                over = sp2 > cfg.max_speed_mps**2
                self.vel[over] *= (cfg.max_speed_mps / np.sqrt(sp2[over]))[:, None]
        # Death.
        conf = self.hits >= cfg.confirm_hits
        max_m = np.where(conf, cfg.max_misses, cfg.tentative_max_misses)
        if view_center is not None and np.isfinite(view_radius_m) and n:
            vc = np.asarray(view_center, float)
            rv = view_radius_m - cfg.view_margin_m
            if np.isfinite(vc).all() and rv > 0:
                outside = conf & (
                    (self.pos[:, 0] - vc[0]) ** 2 + (self.pos[:, 1] - vc[1]) ** 2 > rv * rv
                )
                max_m = np.where(outside, max(cfg.out_of_view_max_misses, cfg.max_misses), max_m)
        alive = (self.misses <= max_m) & np.isfinite(self.pos.sum(axis=1) + self.vel.sum(axis=1))
        if not alive.all():
            self._keep(alive)
        # Birth.
        new = np.nonzero(free_det)[0]
        if new.size:
            m = new.size
            self.ids = np.concatenate([self.ids, self._next_id + np.arange(m, dtype=np.int64)])
            self._next_id += m
            self.pos = np.concatenate([self.pos, zc[new]])
            self.vel = np.concatenate([self.vel, np.zeros((m, 2))])
            self.cov = np.concatenate([self.cov, kalman_init_cov(m, cfg.kalman)])
            self.axes = np.concatenate([self.axes, det.axes_m[new]])
            self.angle = np.concatenate([self.angle, det.angle_rad[new]])
            self.hits = np.concatenate([self.hits, np.ones(m, np.int64)])
            self.misses = np.concatenate([self.misses, np.zeros(m, np.int64)])
            self.since_hit = np.concatenate([self.since_hit, np.zeros(m)])
            self.last_z = np.concatenate([self.last_z, zc[new]])
            self.hist = np.concatenate([self.hist, np.zeros((m,) + self.hist.shape[1:])])
            self.hist_n = np.concatenate([self.hist_n, np.zeros(m, np.int64)])
            self.updated = np.concatenate([self.updated, np.ones(m, bool)])
        return self.snapshot()

    def snapshot(self) -> TrackSet:
        cfg = self.config
        return TrackSet(
            track_id=self.ids.copy(),
            position=self.pos.copy(),
            velocity=self.vel.copy(),
            axes_m=self.axes.copy(),
            angle_rad=self.angle.copy(),
            hits=self.hits.copy(),
            misses=self.misses.copy(),
            confirmed=self.hits >= cfg.confirm_hits,
            updated=self.updated.copy(),
        )
