"""Target choice among the tracked obstacles from the 10 Hz people detections (thesis Alg 13, §8.2), robust to false positives, with re-acquisition after occlusion."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from pipeline.perception.tracking import TrackSet
from pipeline.types import PeopleDetections, Target

__all__ = ["TargetChoiceConfig", "TargetChooser", "thesis_target_choice"]

_LOG = logging.getLogger(__name__)


def thesis_target_choice(track_centers: np.ndarray, track_ids: np.ndarray,
                         people: np.ndarray) -> int:
    """Alg 13 lines 7–9: the label of the track at minimum distance from any people detection.

    Returns -1 when there is no track or no detection.
    """
    tc = np.asarray(track_centers, float).reshape(-1, 2)
    pp = np.asarray(people, float).reshape(-1, 2)
    if tc.shape[0] == 0 or pp.shape[0] == 0:
        return -1
    d = np.hypot(tc[:, None, 0] - pp[None, :, 0], tc[:, None, 1] - pp[None, :, 1])
    i = int(np.unravel_index(np.argmin(d), d.shape)[0])
    return int(track_ids[i])


@dataclass(frozen=True)
class TargetChoiceConfig:
    """Target acquisition and re-acquisition.

    With ``initial_target_hint`` (world xy) the target is the confirmed track nearest to it
    within ``hint_radius_m`` (growing by ``search_speed_mps`` while nothing is found, up to
    ``max_reacquire_radius_m``: the target may walk before it enters the analysis radius).  Without a hint we use Alg 13 (the track closest to a people
    detection) made robust to the detector's false positives: a track must be within
    ``people_match_radius_m`` of a fresh people detection in ``confirm_detections`` detector
    frames before it is chosen (``robust=False`` gives the literal Alg 13: first frame, minimum
    distance).  Once acquired the people detections are not used any more, so bursts of false
    positives cannot steal the target.  When the target's track dies (Alg 13 line 13) we do not
    reset at once: its position is predicted at constant velocity (for at most
    ``predict_horizon_s``) and the nearest confirmed track within ``reacquire_radius_m`` (+
    ``search_speed_mps`` × time lost, capped at ``max_reacquire_radius_m``) becomes the target;
    after ``lost_timeout_s`` we fall back to acquisition around the last estimate (the Target's
    ``track_id`` is then -1 again: there is no target to follow until re-acquired).
    """

    initial_target_hint: Optional[Tuple[float, float]] = None
    hint_radius_m: float = 1.0
    people_match_radius_m: float = 0.5
    confirm_detections: int = 3
    robust: bool = True
    reacquire_radius_m: float = 0.7
    search_speed_mps: float = 0.8
    max_reacquire_radius_m: float = 2.0
    predict_horizon_s: float = 1.5
    lost_timeout_s: float = 5.0
    default_radius_m: float = 0.3


class TargetChooser:
    """Stateful target selector; ``step`` is called once per perception step."""

    def __init__(self, config: TargetChoiceConfig = TargetChoiceConfig()):
        self.config = config
        self.reset(config.initial_target_hint)

    def reset(self, initial_target_hint=None) -> None:
        hint = initial_target_hint
        self._hint = None
        if hint is not None:
            h = np.asarray(hint, float).reshape(-1)
            if h.shape[0] == 2 and np.isfinite(h).all():
                self._hint = h
        self._mode = "searching"
        self._track_id = -1
        self._ever_id = -1
        self._pos = self._hint.copy() if self._hint is not None else np.zeros(2)
        self._vel = np.zeros(2)
        self._radius = self.config.default_radius_m
        self._t_seen = 0.0
        self._t_pos = 0.0
        self._t_now = 0.0
        self._support: dict = {}
        self._hint_radius = self.config.hint_radius_m
        self._t_search = None

    @property
    def mode(self) -> str:
        return self._mode

    @property
    def track_id(self) -> int:
        return self._track_id

    def _acquire(self, tracks: TrackSet, t_s: float, people: Optional[PeopleDetections]) -> int:
        cfg = self.config
        conf = np.nonzero(tracks.confirmed & (tracks.misses == 0))[0]
        if conf.size == 0:
            return -1
        pos = tracks.position[conf]
        if self._hint is not None:
            if self._t_search is None and np.isfinite(t_s):
                self._t_search = t_s
            waited = t_s - self._t_search if self._t_search is not None and np.isfinite(t_s) else 0.0
            radius = min(self._hint_radius + cfg.search_speed_mps * max(waited, 0.0),
                         max(self._hint_radius, cfg.max_reacquire_radius_m))
            d = np.hypot(pos[:, 0] - self._hint[0], pos[:, 1] - self._hint[1])
            i = int(np.argmin(d))
            return int(tracks.track_id[conf[i]]) if d[i] <= radius else -1
        if people is None or len(people) == 0 or not people.fresh:
            return -1
        pp = people.positions[np.isfinite(people.positions).all(axis=1)]
        if pp.shape[0] == 0:
            return -1
        if not cfg.robust:
            return thesis_target_choice(pos, tracks.track_id[conf], pp)
        d = np.hypot(pos[:, None, 0] - pp[None, :, 0], pos[:, None, 1] - pp[None, :, 1]).min(axis=1)
        alive = set(int(i) for i in tracks.track_id)
        self._support = {k: v for k, v in self._support.items() if k in alive}
        for tid, dist in zip(tracks.track_id[conf], d):
            if dist <= cfg.people_match_radius_m:
                s, best = self._support.get(int(tid), (0, np.inf))
                self._support[int(tid)] = (s + 1, min(best, float(dist)))
        ready = [(s, -b, tid) for tid, (s, b) in self._support.items() if s >= cfg.confirm_detections]
        if not ready:
            return -1
        return int(max(ready)[2])

    def step(self, tracks: TrackSet, people: Optional[PeopleDetections], t_s: float) -> Tuple[Target, str]:
        """Update the choice; returns the ``Target`` and a status ("ok", "coasting",
        "target_lost", "searching")."""
        if t_s is not None and np.isfinite(t_s):
            self._t_now = float(t_s)
        t = self._t_now  # a NaN clock is replaced by the last finite one
        cfg = self.config
        ids = tracks.track_id
        if self._mode == "tracking":
            idx = np.nonzero(ids == self._track_id)[0]
            if idx.size == 0:
                self._mode = "lost"
            else:
                i = int(idx[0])
                self._pos = tracks.position[i].copy()
                self._vel = tracks.velocity[i].copy()
                self._t_pos = t
                ax = tracks.axes_m[i]
                self._radius = float(np.max(ax)) if np.isfinite(ax).all() else cfg.default_radius_m
                if tracks.misses[i] == 0:
                    self._t_seen = t
                    return self._target(t, self._pos, True, 1.0), "ok"
                conf = max(0.0, 1.0 - tracks.misses[i] / 20.0)
                return self._target(t, self._pos, False, conf), "coasting"
        if self._mode == "lost":
            dt_lost = max(t - self._t_seen, 0.0)
            dt_pred = min(max(t - self._t_pos, 0.0), max(cfg.predict_horizon_s - (self._t_pos - self._t_seen), 0.0))
            pred = self._pos + self._vel * dt_pred
            if dt_lost > cfg.lost_timeout_s:
                self._mode = "searching"
                self._hint = pred
                self._hint_radius = cfg.max_reacquire_radius_m
                self._t_search = None
                self._track_id = -1
            else:
                radius = min(cfg.reacquire_radius_m + cfg.search_speed_mps * dt_lost, cfg.max_reacquire_radius_m)
                cand = np.nonzero(tracks.confirmed & (tracks.misses == 0))[0]
                if cand.size:
                    d = np.hypot(tracks.position[cand, 0] - pred[0], tracks.position[cand, 1] - pred[1])
                    j = int(np.argmin(d))
                    if d[j] <= radius:
                        self._track_id = int(ids[cand[j]])
                        self._mode = "tracking"
                        return self.step(tracks, None, t)
                conf = 0.5 * max(0.0, 1.0 - dt_lost / cfg.lost_timeout_s)
                return self._target(t, pred, False, conf), "target_lost"
        # Searching.
        tid = self._acquire(tracks, t, people)
        if tid >= 0:
            self._track_id = tid
            self._ever_id = tid
            self._mode = "tracking"
            self._support = {}
            return self.step(tracks, None, t)
        return self._target(t, self._pos, False, 0.0, moving=False), "searching"

    def _target(self, t_s: float, pos, visible: bool, conf: float, moving: bool = True) -> Target:
        pos = np.where(np.isfinite(pos), pos, 0.0)
        vel = np.where(np.isfinite(self._vel), self._vel, 0.0) if moving else np.zeros(2)
        return Target(position=pos, velocity=vel, track_id=self._track_id, confidence=conf,
                      visible=visible, radius_m=self._radius if np.isfinite(self._radius) else
                      self.config.default_radius_m, t_s=t_s)
